"""Real-time scheduling for the event loop thread, and normal scheduling for compute.

On a shared machine only the scheduler can keep compute (and everything else) from delaying a
publication: the loop thread asks for SCHED_FIFO with SCHED_RESET_ON_FORK (so processes it
spawns start normal), and executor threads drop back to SCHED_OTHER when they start.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


class SchedulingError(RuntimeError):
    """A requested scheduling setting the OS refused."""


def current_scheduling() -> tuple[int, int, set[int]]:
    """(policy, priority, cpus) of the calling thread, for `restore_scheduling`."""
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0)


def restore_scheduling(saved: tuple[int, int, set[int]]) -> None:
    policy, priority, cpus = saved
    os.sched_setscheduler(0, policy, os.sched_param(priority))
    os.sched_setaffinity(0, cpus)


def make_loop_realtime(priority: int | None, cpus: list[int] | None) -> dict:
    """Apply to the calling thread (the event loop's); returns what was applied."""
    applied: dict = {}
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except (OSError, ValueError) as exc:
            raise SchedulingError(f"realtime.cpus={cpus}: {exc}") from exc
        applied["cpus"] = sorted(cpus)
    if priority is not None:
        if not hasattr(os, "SCHED_FIFO"):
            raise SchedulingError("realtime.priority needs Linux SCHED_FIFO")
        policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except PermissionError as exc:
            raise SchedulingError(
                f"realtime.priority={priority}: SCHED_FIFO needs root or CAP_SYS_NICE ({exc})"
            ) from exc
        applied["priority"] = priority
    return applied


def make_thread_normal() -> None:
    """Run the calling thread under SCHED_OTHER (it may have inherited SCHED_FIFO)."""
    if hasattr(os, "SCHED_OTHER") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def lower_priority(nice: int) -> None:
    if nice:
        os.nice(nice)


@contextlib.contextmanager
def keep_scheduling() -> Iterator[None]:
    """Undo what a native library does to the calling thread's scheduling.

    SVT-AV1 (PyAV's libsvtav1) switches the thread that opens an encoder to SCHED_FIFO; in a
    process that also runs a control loop that is not the library's call to make.
    """
    saved = current_scheduling()
    try:
        yield
    finally:
        if current_scheduling() != saved:
            restore_scheduling(saved)
