"""The websocket server on the `websockets` library (the default: it served openpi's ALOHA
payload in 0.65 ms where aiohttp took 0.96 ms on asyncio and 1.28 ms on uvloop, same client,
same run; see README "Serving and remote inference").

Same behaviour as the aiohttp server (`ws_server.py`): `GET /healthz` and the API-key check
(401) answer in the opening handshake; a refused request is answered in the connection's
framing and the connection stays open; an unexpected fault sends the traceback and closes with
1011. A frame over `max_frame_bytes` is refused from its header, before its payload is read:
the library closes with 1009 and a reason naming the limit.
"""

from __future__ import annotations

import contextlib
import http
import time
import traceback

import structlog
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode

from rtvla.serve.requests import BadRequest
from rtvla.serve.service import Connection, PolicyService, error_frame
from rtvla.wire import codec, protocol

log = structlog.get_logger("rtvla.serve.ws")


async def _send_error(ws: ServerConnection, framing: str, request_id, text: str) -> None:
    await ws.send(error_frame(framing, request_id, text))


class WebsocketsServer:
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
        self._server: Server | None = None
        self.url: str | None = None

    async def start(self) -> str:
        self._server = await serve(
            self._handler,
            self.host,
            self.port,
            compression=None,
            max_size=self.max_frame_bytes,
            process_request=self._process_request,
            ping_interval=None,
            close_timeout=1.0,
        )
        self.port = next(iter(self._server.sockets)).getsockname()[1]
        self.url = f"ws://{self.host}:{self.port}"
        return self.url

    async def stop(self) -> None:
        """Close every connection (1001 going away), then the listening socket."""
        if self._server is not None:
            self._server.close(close_connections=True)
            with contextlib.suppress(Exception):
                await self._server.wait_closed()
            self._server = None

    def _process_request(self, connection: ServerConnection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        auth = request.headers.get("Authorization", "")
        if self.api_key is not None and auth != f"Api-Key {self.api_key}":
            return connection.respond(http.HTTPStatus.UNAUTHORIZED, "missing or wrong API key\n")
        return None

    async def _handler(self, ws: ServerConnection) -> None:
        conn = self.service.open("ws")
        try:
            await ws.send(codec.packb(self.service.metadata()))
            await self._serve(ws, conn)
        except ConnectionClosed:
            pass
        finally:
            self.service.close(conn)

    async def _serve(self, ws: ServerConnection, conn: Connection) -> None:
        framing: protocol.Framing = "openpi"
        async for frame in ws:
            received = time.time()
            start = time.perf_counter()
            if isinstance(frame, str):
                await _send_error(ws, framing, None, "requests must be binary msgpack frames")
                continue
            try:
                framing, data = await self.service.answer_frame(conn, frame, received, start)
                await ws.send(data)
                conn.prev_total_ms = (time.perf_counter() - start) * 1e3
            except BadRequest as exc:
                framing = getattr(exc, "framing", framing)
                await _send_error(ws, framing, getattr(exc, "request_id", None), str(exc))
            except ConnectionClosed:
                return
            except ConnectionError:
                return
            except Exception as exc:
                tb = traceback.format_exc()
                log.error("request failed", conn=conn.conn_id, error=tb)
                with contextlib.suppress(Exception):
                    framing = getattr(exc, "framing", framing)
                    await _send_error(ws, framing, getattr(exc, "request_id", None), tb)
                    await ws.close(CloseCode.INTERNAL_ERROR, "internal error")
                return
