"""SIGINT / SIGTERM handlers on an asyncio loop, where the loop can take them.

`loop.add_signal_handler` works only for a running loop in the main thread on a platform with
signal support: it raises NotImplementedError without signal support (Windows' proactor loop),
ValueError outside the main thread (e.g. a run started from a test's or a host application's
thread), RuntimeError on a closed loop. There the run or server goes on without handlers (the
host owns the signals), and the log says so instead of failing the start.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable

import structlog

log = structlog.get_logger("rtvla.signals")

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def install_stop_handlers(
    loop: asyncio.AbstractEventLoop, on_signal: Callable[[signal.Signals], None]
) -> list[signal.Signals]:
    """Call `on_signal(sig)` on the loop for SIGINT and SIGTERM; returns those installed, for
    `loop.remove_signal_handler`."""
    installed = []
    for sig in STOP_SIGNALS:
        try:
            loop.add_signal_handler(sig, on_signal, sig)
        except (NotImplementedError, RuntimeError, ValueError) as exc:
            log.info("no signal handler", signal=sig.name, reason=str(exc) or type(exc).__name__)
            continue
        installed.append(sig)
    return installed
