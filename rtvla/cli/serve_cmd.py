"""`rtvla serve CONFIG`: serve a policy over openpi's websocket protocol (and shm://)."""

from __future__ import annotations

import argparse

import uvloop

from rtvla import logs
from rtvla.cli.common import ConfigError, add_config_args, fail, flag_overrides, load_model
from rtvla.interfaces.base import ParamsError
from rtvla.plugins.registry import PluginError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "serve",
        help="serve a policy to remote robots (openpi-compatible websocket)",
        description="Serve the config's policy backend on ws://HOST:PORT (openpi's protocol "
        "and the report client's envelope, GET /healthz) and, with `shm: NAME`, on shm://NAME.",
    )
    add_config_args(p, "serve config (see configs/serve_aloha.yaml)", "batching.window_ms=5")
    p.add_argument("--host", help="override host (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="override port (0: any free port)")
    p.add_argument("--shm", metavar="NAME", help="also serve shm://NAME")
    p.add_argument("--log-format", choices=["console", "json"], default="console")
    p.set_defaults(handler=handle)


FLAGS = {"host": "host", "port": "port", "shm": "shm"}


def handle(args: argparse.Namespace) -> int:
    from rtvla.model.checkpoint import CheckpointError
    from rtvla.serve.app import PolicyServer
    from rtvla.serve.config import ServeConfig

    logs.configure(args.log_format)
    try:
        config = load_model(args, ServeConfig, flag_overrides(args, FLAGS))
        server = PolicyServer(config)
    except (ConfigError, CheckpointError, PluginError, ParamsError, ValueError, OSError) as exc:
        return fail(str(exc))

    def ready(urls: list[str]) -> None:
        for url in urls:
            print(f"serving {config.policy.name} on {url}", flush=True)

    try:
        uvloop.run(server.serve_forever(ready))
    except OSError as exc:  # e.g. the port is taken
        return fail(str(exc))
    except KeyboardInterrupt:
        pass
    return 0
