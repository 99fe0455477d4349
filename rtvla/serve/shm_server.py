"""The same-host server for shm://name: a Unix socket for control, /dev/shm for arrays.

On connect the server creates the connection's request and reply segments and sends
`{"type": "hello", "metadata": ..., "request_shm": path, "reply_shm": path}`. Each request
frame carries the observation (envelope or bare, as on the websocket) with arrays as
descriptors into the request segment; the reply's arrays go into the reply segment. Errors
come back as `{"type": "error", ...}` and the connection stays open.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
import traceback

import structlog

from rtvla.serve.requests import BadRequest
from rtvla.serve.service import PolicyService
from rtvla.wire import codec, protocol, shm

log = structlog.get_logger("rtvla.serve.shm")

REPLY_BYTES = 1 << 20


class ShmServer:
    def __init__(self, service: PolicyService, name: str, request_bytes: int) -> None:
        self.service = service
        self.name = name
        self.request_bytes = request_bytes
        self._server: asyncio.AbstractServer | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self.url = f"shm://{name}"

    async def start(self) -> str:
        sock = shm.listening_socket(self.name)
        self._server = await asyncio.start_unix_server(self._client, sock=sock)
        return self.url

    async def stop(self) -> None:
        if self._server is not None:
            self._server.close()
            for writer in list(self._writers):
                writer.close()
            await self._server.wait_closed()
            self._server = None

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        conn = self.service.open("shm")
        req = shm.Segment.create("req", self.request_bytes)
        rep = shm.Segment.create("rep", REPLY_BYTES)
        arena = shm.ArenaWriter(rep)
        self._writers.add(writer)
        try:
            hello = {
                "type": "hello",
                "metadata": self.service.metadata(),
                "request_shm": req.path,
                "reply_shm": rep.path,
            }
            writer.write(shm.frame(codec.packb(hello)))
            await writer.drain()
            while True:
                try:
                    data = await shm.read_frame(reader)
                except (asyncio.IncompleteReadError, ConnectionError):
                    return
                received = time.time()
                start = time.perf_counter()
                try:
                    try:
                        message = shm.resolve(codec.unpackb(data), req)
                    except codec.WireError as exc:
                        raise BadRequest(str(exc)) from exc
                    unpack_s = time.perf_counter() - start
                    _, _, reply = await self.service.handle(conn, message, received, unpack_s)
                    pack_start = time.perf_counter()
                    arena.reset()
                    out = shm.frame(codec.packb(arena.replace(reply)))
                    conn.prev_pack_ms = (time.perf_counter() - pack_start) * 1e3
                except BadRequest as exc:
                    err = protocol.error_message(getattr(exc, "request_id", None), str(exc))
                    out = shm.frame(codec.packb(err))
                except Exception:
                    tb = traceback.format_exc()
                    log.error("request failed", conn=conn.conn_id, error=tb)
                    writer.write(shm.frame(codec.packb(protocol.error_message(None, tb))))
                    return
                writer.write(out)
                await writer.drain()
                conn.prev_total_ms = (time.perf_counter() - start) * 1e3
        finally:
            self._writers.discard(writer)
            self.service.close(conn)
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()
            req.close()
            rep.close()
