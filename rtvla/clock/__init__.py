"""Clocks: the real (uvloop, monotonic) clock and a deterministic virtual clock."""

from rtvla.clock.base import Clock, Timer
from rtvla.clock.real import RealClock
from rtvla.clock.virtual import VirtualClock, VirtualEventLoop

__all__ = ["Clock", "RealClock", "Timer", "VirtualClock", "VirtualEventLoop", "make_clock"]


def make_clock(kind: str) -> Clock:
    if kind == "real":
        return RealClock()
    if kind == "virtual":
        return VirtualClock()
    raise ValueError(f"unknown clock {kind!r}: expected 'real' or 'virtual'")
