"""The websocket server (aiohttp): openpi's bare framing and the envelope on one port.

`GET /healthz` answers before any upgrade; `Authorization: Api-Key <key>` is checked before
the upgrade (401 otherwise). A request the server refuses is answered in the connection's
framing (openpi: a text frame; envelope: a binary error map) and the connection stays open
for the next request; an unexpected server fault sends the traceback and closes with 1011
(openpi's behaviour). A frame over `max_frame_bytes` is refused from its header, before its
payload is buffered: the client gets an error frame and close 1009.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
import traceback

import structlog
from aiohttp import WSCloseCode, WSMsgType, web

from rtvla.serve.requests import BadRequest
from rtvla.serve.service import Connection, PolicyService, error_frame
from rtvla.wire import codec, protocol

log = structlog.get_logger("rtvla.serve.ws")


class _Socket(web.WebSocketResponse):
    """Sends a readable error before aiohttp closes an oversized frame with 1009."""

    limit = 0
    framing: protocol.Framing = "openpi"

    async def close(self, *, code: int = WSCloseCode.OK, message: bytes = b"", drain: bool = True):
        if code == WSCloseCode.MESSAGE_TOO_BIG and not message and not self.closed:
            text = f"frame exceeds max_frame_bytes={self.limit}"
            with contextlib.suppress(Exception):
                await _send_error(self, self.framing, None, text)
            message = text.encode()[:120]
        return await super().close(code=code, message=message, drain=drain)


async def _send_error(ws: web.WebSocketResponse, framing: str, request_id, text: str) -> None:
    frame = error_frame(framing, request_id, text)
    await (ws.send_bytes(frame) if isinstance(frame, bytes) else ws.send_str(frame))


class WsServer:
    def __init__(
        self,
        service: PolicyService,
        host: str = "127.0.0.1",
        port: int = 8000,
        api_key: str | None = None,
        max_frame_bytes: int = 16 * 2**20,
    ) -> None:
        self.service = service
        self.host = host
        self.port = port
        self.api_key = api_key
        self.max_frame_bytes = max_frame_bytes
        self._runner: web.AppRunner | None = None
        self._sockets: set[web.WebSocketResponse] = set()
        self.url: str | None = None

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/healthz", self._healthz)
        app.router.add_get("/", self._websocket)
        return app

    async def start(self) -> str:
        self._runner = web.AppRunner(
            self.app(), access_log=None, handle_signals=False, shutdown_timeout=1.0
        )
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        sock = site._server.sockets[0]  # type: ignore[union-attr]
        self.port = sock.getsockname()[1]
        self.url = f"ws://{self.host}:{self.port}"
        return self.url

    async def stop(self) -> None:
        """Close every connection (1001 going away), then the listening socket."""
        for ws in list(self._sockets):
            with contextlib.suppress(Exception):
                await asyncio.wait_for(ws.close(code=WSCloseCode.GOING_AWAY), 1.0)
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    async def _healthz(self, request: web.Request) -> web.Response:
        return web.Response(text="OK\n")

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        auth = request.headers.get("Authorization", "")
        if self.api_key is not None and auth != f"Api-Key {self.api_key}":
            return web.Response(status=401, text="missing or wrong API key\n")
        ws = _Socket(max_msg_size=self.max_frame_bytes, compress=False, autoping=True)
        ws.limit = self.max_frame_bytes
        if not ws.can_prepare(request).ok:
            return web.Response(status=400, text="expected a websocket upgrade\n")
        await ws.prepare(request)
        conn = self.service.open("ws")
        self._sockets.add(ws)
        try:
            await ws.send_bytes(codec.packb(self.service.metadata()))
            await self._serve(ws, conn)
        finally:
            self._sockets.discard(ws)
            self.service.close(conn)
        return ws

    async def _serve(self, ws: _Socket, conn: Connection) -> None:
        while True:
            msg = await ws.receive()
            if msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSING, WSMsgType.CLOSED):
                return
            if msg.type == WSMsgType.ERROR:
                log.info("connection error", conn=conn.conn_id, error=repr(msg.data))
                return
            if msg.type != WSMsgType.BINARY:
                await _send_error(ws, ws.framing, None, "requests must be binary msgpack frames")
                continue
            received = time.time()
            start = time.perf_counter()
            try:
                ws.framing, data = await self.service.answer_frame(conn, msg.data, received, start)
                await ws.send_bytes(data)
                conn.prev_total_ms = (time.perf_counter() - start) * 1e3
            except BadRequest as exc:
                ws.framing = getattr(exc, "framing", ws.framing)
                await _send_error(ws, ws.framing, getattr(exc, "request_id", None), str(exc))
            except ConnectionError:
                return
            except Exception as exc:
                tb = traceback.format_exc()
                log.error("request failed", conn=conn.conn_id, error=tb)
                with contextlib.suppress(Exception):
                    ws.framing = getattr(exc, "framing", ws.framing)
                    await _send_error(ws, ws.framing, getattr(exc, "request_id", None), tb)
                    await ws.close(code=WSCloseCode.INTERNAL_ERROR, message=b"internal error")
                return
