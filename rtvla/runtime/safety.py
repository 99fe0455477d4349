"""The safety envelope: what may reach the robot, applied to every command by the publisher.

Whatever a strategy or a policy wrote, a command is finite, inside the driver's position
limits, and moves no joint faster than `max_velocity` or accelerates it more than
`max_acceleration` from one tick to the next (both per action dimension). The same limits make
the return from a hold or an outage a ramp, not a jump.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rtvla.config.models import SafetyConfig


def _per_joint(value: float | Sequence[float | None] | None, dim: int, name: str) -> np.ndarray:
    """A limit as a (dim,) array, +inf where there is none."""
    if value is None:
        return np.full(dim, np.inf)
    if isinstance(value, int | float):
        return np.full(dim, float(value))
    if len(value) != dim:
        raise ValueError(f"safety.{name} has {len(value)} values for a {dim}-D action")
    return np.array([np.inf if v is None else float(v) for v in value])


@dataclass(frozen=True)
class Verdict:
    """What the envelope made of a command: the value to send and why it was changed."""

    value: np.ndarray | None  # None: nothing safe to send (non-finite and no last command)
    reasons: tuple[str, ...] = ()
    hold: bool = False  # True: the envelope replaced the command by the last one


class SafetyEnvelope:
    def __init__(
        self,
        config: SafetyConfig,
        action_dim: int,
        position_limits: Sequence[tuple[float, float]],
        period: float,
    ) -> None:
        self.config = config
        self.dim = action_dim
        if position_limits and len(position_limits) != action_dim:
            raise ValueError(
                f"the robot states {len(position_limits)} position limits for {action_dim} dims"
            )
        limits = np.array(position_limits, dtype=float) if position_limits else None
        self.low = limits[:, 0] if limits is not None else np.full(action_dim, -np.inf)
        self.high = limits[:, 1] if limits is not None else np.full(action_dim, np.inf)
        self.max_step = _per_joint(config.max_velocity, action_dim, "max_velocity") * period
        self.max_accel_step = (
            _per_joint(config.max_acceleration, action_dim, "max_acceleration") * period**2
        )
        self.safe_pose = None
        if config.safe_pose is not None:
            if len(config.safe_pose) != action_dim:
                raise ValueError(
                    f"safety.safe_pose has {len(config.safe_pose)} values for {action_dim} dims"
                )
            pose = np.asarray(config.safe_pose, dtype=float)
            outside = np.nonzero((pose < self.low) | (pose > self.high))[0]
            if len(outside):
                raise ValueError(f"safety.safe_pose is outside the position limits at {outside}")
            self.safe_pose = pose
        self._prev: np.ndarray | None = None  # last command sent
        self._prev_step: np.ndarray | None = None  # last command minus the one before

    def reset(self) -> None:
        """A new episode: the robot was reset, so no previous motion to limit against."""
        self._prev = None
        self._prev_step = None

    def hold_target(self, last: np.ndarray) -> np.ndarray:
        """What a hold asks for: the last command, or the safe pose (reached at the limits)."""
        if self.config.hold == "safe_pose" and self.safe_pose is not None:
            return self.safe_pose
        return last

    def apply(self, command: np.ndarray) -> Verdict:
        """Limit `command`; remember what was sent for the next tick's velocity and acceleration."""
        if not self.config.enabled:
            self._remember(command)
            return Verdict(command)
        value = np.asarray(command, dtype=np.float64)
        if not np.all(np.isfinite(value)):
            if self._prev is None:
                return Verdict(None, ("non_finite",))
            return self._sent(self._prev.copy(), ("non_finite",), hold=True)
        reasons = []
        limited = np.clip(value, self.low, self.high)
        if not np.array_equal(limited, value):
            reasons.append("position")
        if self._prev is not None:
            step = limited - self._prev
            lo, hi = -self.max_step, self.max_step
            if self._prev_step is not None:
                lo = np.maximum(lo, self._prev_step - self.max_accel_step)
                hi = np.minimum(hi, self._prev_step + self.max_accel_step)
                hi = np.maximum(hi, lo)  # infeasible pair: the velocity bound wins below
            clipped = np.clip(step, lo, hi)
            clipped = np.clip(clipped, -self.max_step, self.max_step)
            moved = ~np.isclose(clipped, step, rtol=0.0, atol=1e-12)
            if moved.any():
                over_v = np.abs(step) > self.max_step + 1e-12
                if over_v.any():
                    reasons.append("velocity")
                if (moved & ~over_v).any() or (
                    self._prev_step is not None
                    and (np.abs(step - self._prev_step) > self.max_accel_step + 1e-12).any()
                ):
                    reasons.append("acceleration")
                limited = np.clip(self._prev + clipped, self.low, self.high)
        if reasons and self.config.on_violation == "hold" and self._prev is not None:
            return self._sent(self._prev.copy(), tuple(reasons), hold=True)
        return self._sent(limited, tuple(reasons))

    def _sent(self, value: np.ndarray, reasons: tuple[str, ...], hold: bool = False) -> Verdict:
        self._remember(value)
        return Verdict(value, reasons, hold)

    def _remember(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=np.float64)
        self._prev_step = None if self._prev is None else value - self._prev
        self._prev = value.copy()
