"""An aiohttp server on the agent's own loop: reading status never blocks publication."""

from __future__ import annotations

import hmac
from collections.abc import Callable

from aiohttp import web

from rtvla.status.metrics import prometheus_text

StatusSource = Callable[[], dict]
StopControl = Callable[[str], None]


class StatusServer:
    """Serves whatever `document()` returns; it knows nothing of the agent that provides it.

    Reading is open (on 127.0.0.1 by default). The one control, `POST /stop`, changes state,
    so it needs `Authorization: Bearer <token>` with the configured token; without a token
    configured it is refused (403), never open.
    """

    def __init__(
        self,
        document: StatusSource,
        host: str,
        port: int,
        stop: StopControl | None = None,
        token: str | None = None,
    ) -> None:
        self.document = document
        self.host = host
        self.port = port
        self.stop_control = stop
        self.token = token
        self._runner: web.AppRunner | None = None

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/healthz", self._healthz)
        app.router.add_get("/status", self._status)
        app.router.add_get("/metrics", self._metrics)
        app.router.add_post("/stop", self._stop)
        return app

    async def _stop(self, request: web.Request) -> web.Response:
        if self.token is None or self.stop_control is None:
            return web.json_response(
                {"error": "control is off: set status.token to allow POST /stop"}, status=403
            )
        given = request.headers.get("Authorization", "")
        if not hmac.compare_digest(given.encode(), f"Bearer {self.token}".encode()):
            return web.json_response({"error": "a valid bearer token is required"}, status=401)
        self.stop_control("http_stop")
        return web.json_response({"stopping": True})

    async def _healthz(self, request: web.Request) -> web.Response:
        return web.Response(text="ok\n")

    async def _status(self, request: web.Request) -> web.Response:
        return web.json_response(self.document())

    async def _metrics(self, request: web.Request) -> web.Response:
        text = prometheus_text(self.document())
        return web.Response(text=text, content_type="text/plain", charset="utf-8")

    async def start(self) -> str:
        self._runner = web.AppRunner(self.app(), access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        sockets = site._server.sockets if site._server is not None else []  # actual port
        port = sockets[0].getsockname()[1] if sockets else self.port
        return f"http://{self.host}:{port}"

    async def stop(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
