"""The observation stamp rule every robot driver offers (`robot.params.stamp`).

`Observation.stamp` is the time the runtime counts k0 and the delay d from, so it should be
the time the policy's inputs represent. A driver reports a stamp per sensor
(`sensor_stamps`: "state", each camera; "<cam>.received" entries are receipt times, not
sensor stamps) and the host time it received the state. The rules:

- `received`: the host receipt time of the state (what a naive driver reports);
- `state`: the state sensor's reported stamp;
- `oldest_sensor`: the oldest reported stamp of the inputs the policy sees;
- `corrected`: each reported stamp minus its sensor's calibrated offset (reported minus
  true acquisition time), the oldest of those. The offsets come from a JSON file
  `{"offsets_ms": {"state": 26.4, "top": 17.7, ...}}` (`robot.params.calibration`), which
  the latency calibration writes; every sensor the robot reports needs one.

The driver records its rule in `RobotSpec.stamp_rule`, which the runtime traces.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Literal

StampRule = Literal["received", "state", "oldest_sensor", "corrected"]
RULES: tuple[str, ...] = ("received", "state", "oldest_sensor", "corrected")
STAMP_HELP = (
    "how Observation.stamp is chosen: received (host receipt of the state), state (the "
    "state's reported stamp), oldest_sensor (the oldest reported stamp among the inputs), "
    "corrected (reported stamps minus the calibration file's per-sensor offsets, the oldest)"
)


def load_offsets(path: str | Path, sensors: Iterable[str]) -> dict[str, float]:
    """Per-sensor offsets in seconds from a calibration file; every sensor must have one."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"robot.params.calibration: no calibration file at {p}")
    try:
        raw = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"robot.params.calibration: {p} is not valid JSON ({exc})") from exc
    offsets = raw.get("offsets_ms") if isinstance(raw, dict) else None
    if not isinstance(offsets, dict):
        raise ValueError(f'{p}: expected {{"offsets_ms": {{"state": ms, "<camera>": ms, ...}}}}')
    bad = {
        k: v for k, v in offsets.items() if not isinstance(v, int | float) or not math.isfinite(v)
    }
    if bad:
        raise ValueError(f"{p}: offsets_ms must be finite numbers of ms, got {bad}")
    missing = [s for s in sensors if s not in offsets]
    if missing:
        raise ValueError(f"{p}: offsets_ms lacks the sensors {missing} (has {sorted(offsets)})")
    return {k: float(v) / 1000.0 for k, v in offsets.items()}


def sensor_stamps_only(stamps: Mapping[str, float]) -> dict[str, float]:
    return {k: v for k, v in stamps.items() if not k.endswith(".received")}


def observation_stamp(
    rule: str,
    received: float,
    sensor_stamps: Mapping[str, float],
    offsets: Mapping[str, float] | None = None,
) -> float:
    """`Observation.stamp` under `rule` (see the module docstring)."""
    sensors = sensor_stamps_only(sensor_stamps)
    if rule == "received":
        return received
    if rule == "state":
        return sensors.get("state", received)
    if rule == "oldest_sensor":
        return min(sensors.values(), default=received)
    if rule == "corrected":
        if offsets is None:
            raise ValueError("the corrected stamp rule needs calibration offsets")
        return min((v - offsets[k] for k, v in sensors.items()), default=received)
    raise ValueError(f"unknown stamp rule {rule!r} (one of {', '.join(RULES)})")
