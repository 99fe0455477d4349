"""Message shapes of the two framings served on one port, and rtvla's own keys.

- openpi (bare): the observation dict is the whole request, the reply dict the whole reply;
  an error is a text frame with the message, then close 1011.
- envelope (the report's client): `{"type": "infer", "request_id": n, "payload": obs}`,
  answered `{"type": "result", "request_id": n, "server_request_id": m, "payload": reply}`;
  an error is a binary `{"type": "error", "request_id": n, "error": ..., "traceback": ...}`.

rtvla's extensions ride under `RTVLA_KEY` in the observation (strategy conditioning, noise
seed, client timestamps) and in the reply (model-space actions, timing breakdown, server
timestamps), so an openpi peer ignores them and a plain openpi request gets plain sampling.
"""

from __future__ import annotations

from typing import Any, Literal

RTVLA_KEY = "rtvla"
PROTOCOL_VERSION = 1

Framing = Literal["openpi", "envelope"]
FRAMINGS: tuple[str, ...] = ("openpi", "envelope")


def split_request(message: Any) -> tuple[Framing, Any, Any]:
    """(framing, request_id or None, observation) of a decoded request."""
    if isinstance(message, dict) and message.get("type") == "infer" and "payload" in message:
        return "envelope", message.get("request_id"), message["payload"]
    return "openpi", None, message


def wrap_request(framing: Framing, request_id: int, observation: dict) -> dict:
    if framing == "envelope":
        return {"type": "infer", "request_id": request_id, "payload": observation}
    return observation


def wrap_reply(framing: Framing, request_id: Any, server_request_id: int, reply: dict) -> dict:
    if framing == "envelope":
        return {
            "type": "result",
            "request_id": request_id,
            "server_request_id": server_request_id,
            "payload": reply,
        }
    return reply


def error_message(request_id: Any, error: str, tb: str = "") -> dict:
    """The envelope framing's error frame (binary msgpack)."""
    return {"type": "error", "request_id": request_id, "error": error, "traceback": tb or error}


def split_reply(message: Any) -> tuple[Framing, Any, dict]:
    """(framing, request_id or None, reply) of a decoded reply; an error frame raises."""
    if isinstance(message, dict) and message.get("type") == "error":
        raise RemoteError(str(message.get("error") or message.get("traceback")))
    if isinstance(message, dict) and message.get("type") == "result" and "payload" in message:
        return "envelope", message.get("request_id"), message["payload"]
    if not isinstance(message, dict):
        raise RemoteError(f"reply is a {type(message).__name__}, not a map")
    return "openpi", None, message


class RemoteError(RuntimeError):
    """The server answered a request with an error."""
