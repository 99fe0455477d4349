"""Client transports: one request out, one reply back, over a websocket or shared memory.

`connect()` returns the server's metadata (the first frame; on shm the hello's metadata);
`request(observation)` returns the reply dict (the envelope's payload when the transport
speaks the envelope framing). A lost connection raises `ConnectionError`; an error answer
raises `protocol.RemoteError`.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import itertools
from typing import Any

import aiohttp
import numpy as np

from rtvla.wire import codec, protocol, shm


class Transport(abc.ABC):
    url: str

    @abc.abstractmethod
    async def connect(self) -> dict: ...

    @abc.abstractmethod
    async def request(self, observation: dict) -> dict: ...

    @abc.abstractmethod
    async def aclose(self) -> None: ...

    @abc.abstractmethod
    def close_now(self) -> None:
        """Drop the connection without awaiting (from synchronous code)."""


class WsTransport(Transport):
    def __init__(
        self,
        url: str,
        framing: protocol.Framing = "openpi",
        api_key: str | None = None,
        max_frame_bytes: int = 64 * 2**20,
    ) -> None:
        if framing not in protocol.FRAMINGS:
            raise ValueError(f"framing must be one of {protocol.FRAMINGS}, got {framing!r}")
        self.url = url
        self.framing = framing
        self.api_key = api_key
        self.max_frame_bytes = max_frame_bytes
        self._session: aiohttp.ClientSession | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._ids = itertools.count()

    async def connect(self) -> dict:
        await self.aclose()
        headers = {"Authorization": f"Api-Key {self.api_key}"} if self.api_key else None
        self._session = aiohttp.ClientSession()
        try:
            self._ws = await self._session.ws_connect(
                self.url,
                headers=headers,
                compress=0,
                max_msg_size=self.max_frame_bytes,
                autoping=True,
            )
            msg = await self._ws.receive()
        except aiohttp.WSServerHandshakeError as exc:
            await self.aclose()
            if exc.status == 401:
                raise PermissionError(f"{self.url} refused the API key (401)") from exc
            raise ConnectionError(f"{self.url}: handshake failed ({exc.status})") from exc
        except (aiohttp.ClientError, OSError) as exc:
            await self.aclose()
            raise ConnectionError(f"cannot connect to {self.url}: {exc}") from exc
        if msg.type != aiohttp.WSMsgType.BINARY:
            await self.aclose()
            raise ConnectionError(f"{self.url} sent no metadata frame (got {msg.type.name})")
        return codec.unpackb(msg.data)

    async def request(self, observation: dict) -> dict:
        ws = self._ws
        if ws is None or ws.closed:
            raise ConnectionError(f"not connected to {self.url}")
        request_id = next(self._ids)
        data = codec.packb(protocol.wrap_request(self.framing, request_id, observation))
        try:
            await ws.send_bytes(data)
            msg = await ws.receive()
        except (aiohttp.ClientError, OSError, RuntimeError) as exc:
            raise ConnectionError(f"lost {self.url}: {exc}") from exc
        if msg.type == aiohttp.WSMsgType.TEXT:  # openpi's error: the traceback as text
            raise protocol.RemoteError(msg.data)
        if msg.type != aiohttp.WSMsgType.BINARY:
            code = ws.close_code
            raise ConnectionError(f"{self.url} closed the connection ({msg.type.name}, {code})")
        _, reply_id, reply = protocol.split_reply(codec.unpackb(msg.data))
        if self.framing == "envelope" and reply_id != request_id:
            raise protocol.RemoteError(f"reply to request {reply_id}, expected {request_id}")
        return reply

    async def aclose(self) -> None:
        ws, session = self._ws, self._session
        self._ws = self._session = None
        if ws is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(ws.close(), 1.0)
        if session is not None:
            with contextlib.suppress(Exception):
                await session.close()

    def close_now(self) -> None:
        session = self._session
        self._ws = self._session = None
        if session is None or session.closed:
            return
        connector = session.connector
        close_sync = getattr(connector, "_close", None)  # aiohttp's synchronous part of close()
        if close_sync is not None:
            with contextlib.suppress(Exception):
                close_sync()
            session.detach()
            return
        with contextlib.suppress(RuntimeError):  # no running loop: nothing left to close on
            asyncio.get_running_loop().create_task(session.close())


class ShmTransport(Transport):
    def __init__(self, name: str) -> None:
        self.name = name
        self.url = f"shm://{name}"
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._req: shm.Segment | None = None
        self._rep: shm.Segment | None = None
        self._arena: shm.ArenaWriter | None = None

    async def connect(self) -> dict:
        await self.aclose()
        try:
            sock = shm.connected_socket(self.name)
            self._reader, self._writer = await asyncio.open_unix_connection(sock=sock)
            hello = codec.unpackb(await shm.read_frame(self._reader))
        except (OSError, asyncio.IncompleteReadError) as exc:
            await self.aclose()
            raise ConnectionError(f"cannot connect to {self.url}: {exc}") from exc
        if not isinstance(hello, dict) or hello.get("type") != "hello":
            await self.aclose()
            raise ConnectionError(f"{self.url} sent no hello")
        self._req = shm.Segment(hello["request_shm"])
        self._rep = shm.Segment(hello["reply_shm"])
        self._arena = shm.ArenaWriter(self._req)
        return hello["metadata"]

    async def request(self, observation: dict) -> dict:
        if self._writer is None or self._arena is None or self._rep is None:
            raise ConnectionError(f"not connected to {self.url}")
        assert self._reader is not None
        self._arena.reset()
        data = codec.packb(self._arena.replace(observation))
        try:
            self._writer.write(shm.frame(data))
            await self._writer.drain()
            raw = await shm.read_frame(self._reader)
        except (OSError, asyncio.IncompleteReadError) as exc:
            raise ConnectionError(f"lost {self.url}: {exc}") from exc
        _, _, reply = protocol.split_reply(codec.unpackb(raw))
        return _copy_arrays(shm.resolve(reply, self._rep))  # the segment is reused next call

    async def aclose(self) -> None:
        writer = self._writer
        self.close_now()
        if writer is not None:
            with contextlib.suppress(Exception):
                await writer.wait_closed()

    def close_now(self) -> None:
        if self._writer is not None:
            self._writer.close()
        self._reader = self._writer = self._arena = None
        for seg in (self._req, self._rep):
            if seg is not None:
                seg.close()
        self._req = self._rep = None


def _copy_arrays(reply: Any) -> Any:
    """Copies of the views into the reply segment (overwritten by the next reply)."""
    if type(reply) is not dict:
        return reply
    out = {}
    for key, value in reply.items():
        if type(value) is np.ndarray:
            value = value.copy()
        elif type(value) is dict:
            value = {k: v.copy() if type(v) is np.ndarray else v for k, v in value.items()}
        out[key] = value
    return out


def make_transport(
    url: str, framing: protocol.Framing = "openpi", api_key: str | None = None
) -> Transport:
    """ws://host:port[/path] or shm://name."""
    if url.startswith(("ws://", "wss://")):
        return WsTransport(url, framing, api_key)
    if url.startswith("shm://"):
        return ShmTransport(url.removeprefix("shm://"))
    raise ValueError(f"url must start with ws://, wss:// or shm://, got {url!r}")
