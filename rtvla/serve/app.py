"""Run a serve config: build the backend once, start the websocket (and shm) servers."""

from __future__ import annotations

import asyncio

import structlog

from rtvla.interfaces.policy import PolicyBackend
from rtvla.serve.config import ServeConfig
from rtvla.serve.service import PolicyService
from rtvla.serve.shm_server import ShmServer
from rtvla.serve.ws_server import WsServer
from rtvla.signals import install_stop_handlers

log = structlog.get_logger("rtvla.serve")


def _websockets_server() -> type:
    try:
        from rtvla.serve.wsk_server import WebsocketsServer
    except ImportError as exc:  # pragma: no cover - websockets is a dependency
        raise RuntimeError(
            "websocket_server: websockets needs the `websockets` package "
            "(pip install websockets, or set websocket_server: aiohttp)"
        ) from exc
    return WebsocketsServer


class PolicyServer:
    """One model behind every transport the config names."""

    def __init__(
        self, config: ServeConfig, backend: PolicyBackend | None = None, inline: bool = False
    ) -> None:
        self.config = config
        self.service = PolicyService(config, backend)
        self.inline = inline
        server_cls = WsServer if config.websocket_server == "aiohttp" else _websockets_server()
        self.ws = server_cls(
            self.service, config.host, config.port, config.api_key, config.max_frame_bytes
        )
        self.shm = (
            ShmServer(self.service, config.shm, config.max_frame_bytes) if config.shm else None
        )
        self.urls: list[str] = []

    async def start(self) -> list[str]:
        await self.service.start(inline=self.inline)
        self.urls = [await self.ws.start()]
        if self.shm is not None:
            self.urls.append(await self.shm.start())
        return self.urls

    async def stop(self) -> None:
        if self.shm is not None:
            await self.shm.stop()
        await self.ws.stop()
        await self.service.stop()

    async def serve_forever(self, ready=None) -> None:
        urls = await self.start()
        log.info("serving", urls=urls, policy=self.config.policy.name)
        if ready is not None:
            ready(urls)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        install_stop_handlers(loop, lambda _sig: stop.set())
        try:
            await stop.wait()
        finally:
            await self.stop()
