"""The transport-independent part of the server: metadata, one request in, one reply out.

The websocket and shared-memory servers both hand decoded messages to `PolicyService.handle`
and send back what it returns, so the two transports have the same semantics and timing.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.model.checkpoint import load_checkpoint
from rtvla.plugins.factory import build_policy
from rtvla.plugins.registry import discover
from rtvla.policies.flow import EXTRAS_OF_FEATURE, FlowPolicy
from rtvla.serve.batcher import Batcher
from rtvla.serve.config import ServeConfig
from rtvla.serve.engine import Engine
from rtvla.serve.requests import BadRequest, InputSpec, parse_observation
from rtvla.wire import codec, protocol
from rtvla.wire.protocol import RTVLA_KEY


@dataclass
class Connection:
    """Per-connection state: its id, transport, and openpi's previous total time."""

    conn_id: int
    transport: str
    prev_total_ms: float | None = None
    prev_pack_ms: float | None = None
    requests: int = 0


def _policy_cameras(config: ServeConfig) -> tuple[str, ...]:
    named = tuple(dict.fromkeys(config.cameras.values()))
    if named or config.policy.name != "flow":
        return named
    return tuple(load_checkpoint(config.policy.params["checkpoint"]).model_config.cameras)


def build_backend(config: ServeConfig) -> PolicyBackend:
    spec = PolicySpec(
        action_dim=config.robot.action_dim,
        state_dim=config.robot.state_dim,
        control_period=config.robot.control_period,
        cameras=_policy_cameras(config),
    )
    sampler = config.sampler
    return build_policy(
        config.policy.name,
        config.policy.params,
        sampler.name if sampler else None,
        sampler.params if sampler else None,
        spec,
    )


def input_spec(config: ServeConfig, backend: PolicyBackend) -> InputSpec:
    """What requests must carry for this backend, in the request's own names."""
    cameras = tuple(backend.spec.cameras)
    extras = dict(config.extras)
    if isinstance(backend, FlowPolicy):
        cameras = tuple(backend.config.cameras)
        needed = [EXTRAS_OF_FEATURE[f] for f in backend.state_features if f in EXTRAS_OF_FEATURE]
        for key in needed:
            if key not in extras.values():
                extras[key] = key  # sent under its own name unless the config maps it
    return InputSpec(
        state_dim=backend.spec.state_dim,
        cameras=cameras,
        camera_map=dict(config.cameras),
        extras=extras,
        image_layout=config.image_layout,
        horizon=backend.horizon,
        action_dim=backend.spec.action_dim,
    )


class PolicyService:
    def __init__(self, config: ServeConfig, backend: PolicyBackend | None = None) -> None:
        self.config = config
        self.backend = backend or build_backend(config)
        self.spec = input_spec(config, self.backend)
        self.engine = Engine(self.backend)
        self.connections: dict[int, Connection] = {}
        self._conn_ids = itertools.count(1)
        self._server_ids = itertools.count()
        self.batcher: Batcher | None = None
        self.log = structlog.get_logger("rtvla.serve")

    async def start(self, inline: bool = False) -> None:
        b = self.config.batching
        self.batcher = Batcher(
            self.engine,
            window_s=b.window_ms / 1000.0,
            max_batch=b.max_batch,
            clients=lambda: max(1, len(self.connections)),
            inline=inline,
            inline_below_s=b.inline_below_ms / 1000.0,
        )
        self.batcher.start()

    async def stop(self) -> None:
        if self.batcher is not None:
            await self.batcher.stop()
        self.backend.close()

    def open(self, transport: str) -> Connection:
        conn = Connection(next(self._conn_ids), transport)
        self.connections[conn.conn_id] = conn
        return conn

    def close(self, conn: Connection) -> None:
        self.connections.pop(conn.conn_id, None)
        if self.batcher is not None:
            self.batcher.drop(conn.conn_id)

    # --- metadata -----------------------------------------------------------------------

    def required_inputs(self) -> list[str]:
        s = self.spec
        out = ["state"]
        out += [f"image:{cam}" for cam in s.cameras]
        out += [f"extra:{key}" for key in s.extras.values()]
        return out

    def metadata(self) -> dict:
        s = self.spec
        b = self.backend
        accepted = {
            cam: sorted({k for k, v in s.camera_map.items() if v == cam} | {cam})
            for cam in s.cameras
        }
        rtvla = {
            "protocol": protocol.PROTOCOL_VERSION,
            "server": "rtvla",
            "name": self.config.name,
            "model": b.metadata(),
            "horizon": b.horizon,
            "action_dim": b.spec.action_dim,
            "state_dim": s.state_dim,
            "action_period": getattr(b, "action_period", None),
            "required_inputs": self.required_inputs(),
            "cameras": accepted,
            "extras": {k: v for k, v in s.extras.items()},
            "sampler": b.sampler.describe() if b.sampler else None,
            "samplers": sorted(i.name for i in discover("samplers") if not i.error),
            "features": sorted(b.features),
            "framings": list(protocol.FRAMINGS),
            "max_frame_bytes": self.config.max_frame_bytes,
            "batching": self.config.batching.model_dump(),
            "shm": self.config.shm,
        }
        return {**self.config.metadata, RTVLA_KEY: rtvla}

    # --- one request --------------------------------------------------------------------

    async def handle(
        self, conn: Connection, message: Any, received: float, unpack_s: float
    ) -> tuple[protocol.Framing, Any, dict]:
        """(framing, client request id, reply message) for one decoded request.

        Raises `BadRequest` for a request the server refuses; whatever it raises carries the
        request's framing and id (`exc.framing`, `exc.request_id`) for the error reply.
        """
        framing, client_id, obs = protocol.split_request(message)
        try:
            return await self._reply(conn, framing, client_id, obs, received, unpack_s)
        except Exception as exc:  # the transport answers in the request's own framing
            exc.framing, exc.request_id = framing, client_id  # type: ignore[attr-defined]
            raise

    async def _reply(
        self,
        conn: Connection,
        framing: protocol.Framing,
        client_id: Any,
        obs: Any,
        received: float,
        unpack_s: float,
    ) -> tuple[protocol.Framing, Any, dict]:
        server_id = next(self._server_ids)
        start = time.perf_counter()
        parsed = parse_observation(obs, self.spec, server_id, seed=server_id)
        assert self.batcher is not None
        outcome, queue_s = await self.batcher.submit(conn.conn_id, parsed)
        if outcome.error is not None:
            raise BadRequest(outcome.error)
        t = outcome.timing
        infer_s = sum(t.values())
        validate_s = time.perf_counter() - start - queue_s - infer_s
        ext = {
            "server_request_id": server_id,
            "noise_seed": parsed.request.noise_seed,
            "received": received,
            "sent": time.time(),
            "nfe": outcome.nfe,
            "batch_size": outcome.batch_size,
            "timing_ms": {
                "unpack": unpack_s * 1e3,
                "validate": max(0.0, validate_s) * 1e3,
                "queue": queue_s * 1e3,
                "preprocess": t.get("preprocess_s", 0.0) * 1e3,
                "condition": t.get("condition_s", 0.0) * 1e3,
                "sampling": t.get("sampling_s", 0.0) * 1e3,
                "postprocess": t.get("postprocess_s", 0.0) * 1e3,
                "prev_pack": conn.prev_pack_ms,
            },
        }
        if outcome.model_actions is not None:
            ext["model_actions"] = np.asarray(outcome.model_actions, dtype=np.float32)
        server_timing = {"infer_ms": infer_s * 1e3}
        if conn.prev_total_ms is not None:
            server_timing["prev_total_ms"] = conn.prev_total_ms
        reply = {
            "actions": outcome.actions,
            "server_timing": server_timing,
            "policy_timing": {"infer_ms": infer_s * 1e3},
            RTVLA_KEY: ext,
        }
        conn.requests += 1
        return framing, client_id, protocol.wrap_reply(framing, client_id, server_id, reply)

    async def answer_frame(
        self, conn: Connection, data: bytes, received: float, start: float
    ) -> tuple[protocol.Framing, bytes]:
        """One websocket frame in, the reply frame out: decode, handle, encode (the time spent
        packing is reported with the next reply, as openpi does). `start` is the
        `perf_counter()` at receipt. Raises `BadRequest` like `handle`."""
        try:
            message = codec.unpackb(data)
        except codec.WireError as exc:
            raise BadRequest(str(exc)) from exc
        unpack_s = time.perf_counter() - start
        framing, _, reply = await self.handle(conn, message, received, unpack_s)
        pack_start = time.perf_counter()
        frame = codec.packb(reply)
        conn.prev_pack_ms = (time.perf_counter() - pack_start) * 1e3
        return framing, frame


def error_frame(framing: str, request_id: Any, text: str) -> bytes | str:
    """An error as the client's framing expects it: the envelope's binary error message, or
    openpi's text frame."""
    if framing == "envelope":
        return codec.packb(protocol.error_message(request_id, text))
    return f"error: {text}"
