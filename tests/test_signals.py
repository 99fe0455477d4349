"""Stop handlers: a real SIGTERM reaches the callback on the main thread's loop; off the main
thread none can be installed, and the run goes on without them, saying so."""

from __future__ import annotations

import asyncio
import os
import signal
import threading

from structlog.testing import capture_logs

from rtvla.signals import install_stop_handlers


def test_a_sigterm_reaches_the_callback_and_the_handlers_come_off():
    async def main() -> tuple[list, list]:
        loop = asyncio.get_running_loop()
        got = []
        done = asyncio.Event()
        installed = install_stop_handlers(loop, lambda sig: (got.append(sig), done.set()))
        os.kill(os.getpid(), signal.SIGTERM)
        await asyncio.wait_for(done.wait(), 5)
        for sig in installed:
            assert loop.remove_signal_handler(sig)
        return installed, got

    installed, got = asyncio.run(main())
    assert installed == [signal.SIGINT, signal.SIGTERM]
    assert got == [signal.SIGTERM]


def test_off_the_main_thread_none_is_installed_and_the_log_says_why():
    result = {}

    def in_thread() -> None:
        with capture_logs() as logs:
            result["installed"] = asyncio.run(_install())
        result["logs"] = logs

    async def _install():
        return install_stop_handlers(asyncio.get_running_loop(), lambda sig: None)

    thread = threading.Thread(target=in_thread)
    thread.start()
    thread.join(10)
    assert result["installed"] == []
    events = [e for e in result["logs"] if e["event"] == "no signal handler"]
    assert [e["signal"] for e in events] == ["SIGINT", "SIGTERM"]
    assert all("main thread" in e["reason"] for e in events), events
