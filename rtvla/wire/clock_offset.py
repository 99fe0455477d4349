"""Clock offset between two hosts from request/reply timestamps, NTP-style.

Per exchange: t0 client send, t1 server receipt, t2 server send, t3 client receipt (each on
its own host's clock). offset = ((t1 - t0) + (t2 - t3)) / 2 (server minus client), round-trip
delay = (t3 - t0) - (t2 - t1). Over the last N samples the one with the smallest delay gives
the offset (NTP's clock filter: the least-queued exchange is the least asymmetric). With the
offset, the uplink is t1 - offset - t0 and the downlink t3 - (t2 - offset).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Sample:
    offset: float
    delay: float


class ClockOffset:
    def __init__(self, samples: int = 8) -> None:
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        self._samples: deque[Sample] = deque(maxlen=samples)

    def add(self, t0: float, t1: float, t2: float, t3: float) -> Sample:
        sample = Sample(((t1 - t0) + (t2 - t3)) / 2.0, max(0.0, (t3 - t0) - (t2 - t1)))
        self._samples.append(sample)
        return sample

    @property
    def count(self) -> int:
        return len(self._samples)

    @property
    def offset(self) -> float | None:
        if not self._samples:
            return None
        return min(self._samples, key=lambda s: s.delay).offset

    def split(self, t0: float, t1: float, t2: float, t3: float) -> tuple[float, float]:
        """(uplink, downlink) seconds of one exchange with the current offset estimate."""
        off = self.offset
        if off is None:
            raise ValueError("no samples yet")
        return max(0.0, t1 - off - t0), max(0.0, t3 - (t2 - off))

    def reset(self) -> None:
        self._samples.clear()
