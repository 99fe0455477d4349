"""A kinematic test robot: joints track commands with first-order dynamics after a delay.

No physics engine: the joint trajectory is piecewise exponential between command changes and
is evaluated exactly at any time, so the robot is deterministic under the virtual clock and
costs nothing on the event loop.
"""

from __future__ import annotations

import bisect
import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from rtvla.core.types import Observation
from rtvla.interfaces.robot import Robot, RobotContext, RobotSpec
from rtvla.robots.delays import DelayProcess, DelaySpec, fixed, off
from rtvla.robots.stamps import STAMP_HELP, load_offsets, observation_stamp


class KinematicParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    dof: int = Field(14, ge=1)
    tau_s: float = Field(0.05, gt=0, description="first-order time constant")
    command_delay: DelaySpec = Field(default_factory=lambda: fixed(15.3))
    feedback_delay: DelaySpec = Field(default_factory=off)
    initial: list[float] | None = None
    limit: float = Field(math.pi, gt=0, description="commands are clamped to +-limit")
    history_s: float = Field(2.0, gt=0)
    stamp: Literal["received", "state", "oldest_sensor", "corrected", "true"] = Field(
        "state",
        description=STAMP_HELP + ". The state sensor stamps its true acquisition time "
        "(sensor_stamps['state']; 'state.received' is the host receipt), so state, "
        "oldest_sensor and 'true' (the old name of state) agree",
    )
    calibration: str | None = Field(
        None, description='stamp "corrected": JSON file {"offsets_ms": {"state": ..}}'
    )

    @model_validator(mode="after")
    def _check(self) -> KinematicParams:
        if self.stamp == "corrected" and not self.calibration:
            raise ValueError("stamp 'corrected' needs calibration: a JSON file of offsets_ms")
        return self


class KinematicRobot(Robot):
    Params = KinematicParams

    def __init__(self, params: KinematicParams, ctx: RobotContext) -> None:
        super().__init__(params, ctx)
        self.spec = RobotSpec(
            action_dim=params.dof,
            state_dim=params.dof,
            joint_names=tuple(f"joint_{i}" for i in range(params.dof)),
            position_limits=((-params.limit, params.limit),) * params.dof,
            stamp_rule="state" if params.stamp == "true" else params.stamp,
        )
        self._offsets = (
            load_offsets(params.calibration, ["state"]) if params.stamp == "corrected" else None
        )
        self.rng = np.random.default_rng([ctx.seed, 0x6B696E])
        self._reset_state(ctx.clock.now())

    def _initial(self) -> np.ndarray:
        p = self.params
        if p.initial is None:
            return np.zeros(p.dof)
        if len(p.initial) != p.dof:
            raise ValueError(f"robot.params.initial has {len(p.initial)} values, dof is {p.dof}")
        return np.asarray(p.initial, dtype=np.float64)

    def _reset_state(self, t: float) -> None:
        q0 = self._initial()
        # Segments: (start time, joint positions at start, target held from then on).
        self._starts: list[float] = [t]
        self._q: list[np.ndarray] = [q0]
        self._u: list[np.ndarray] = [q0.copy()]
        self._pending: list[tuple[float, np.ndarray]] = []
        self._last_effective = t
        # feedback and command link as delay processes: in order, rate-independent
        rng_fb, rng_cmd = self.rng.spawn(2)
        self._feedback = DelayProcess(self.params.feedback_delay, rng_fb, t)
        self._command_delay = DelayProcess(self.params.command_delay, rng_cmd, t)
        self._last_t_true = -math.inf
        self.commands = 0
        self.clamped = 0

    async def reset(self, episode: int, seed: int) -> str:
        self._reset_state(self.ctx.clock.now())
        return ""

    def _segment_state(self, i: int, t: float) -> np.ndarray:
        dt = max(0.0, t - self._starts[i])
        decay = math.exp(-dt / self.params.tau_s)
        return self._u[i] + (self._q[i] - self._u[i]) * decay

    def _materialize(self, until: float) -> None:
        while self._pending and self._pending[0][0] <= until:
            te, u = self._pending.pop(0)
            q = self._segment_state(len(self._starts) - 1, te)
            self._starts.append(te)
            self._q.append(q)
            self._u.append(u)
        horizon = until - self.params.history_s
        while len(self._starts) > 2 and self._starts[1] < horizon:
            del self._starts[0], self._q[0], self._u[0]

    def state_at(self, t: float) -> np.ndarray:
        """The true joint positions at time t (t within the retained history)."""
        self._materialize(t)
        i = max(0, bisect.bisect_right(self._starts, t) - 1)
        return self._segment_state(i, t)

    async def observe(self) -> Observation:
        now = self.ctx.clock.now()
        t_true = max(now - self._feedback.at(now), self._last_t_true)
        self._last_t_true = t_true
        state = self.state_at(t_true)
        stamps = {"state": t_true, "state.received": now}
        rule = "state" if self.params.stamp == "true" else self.params.stamp
        return Observation(
            stamp=observation_stamp(rule, now, stamps, self._offsets),
            state=state,
            sensor_stamps=stamps,
            true_times={"state": t_true},
        )

    def command(self, action: np.ndarray, publish_time: float) -> None:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.params.dof,):
            raise ValueError(f"command shape {action.shape} != ({self.params.dof},)")
        limited = np.clip(action, -self.params.limit, self.params.limit)
        n_clamped = int(np.count_nonzero(limited != action))
        if n_clamped:
            self.clamped += n_clamped
            if self.ctx.count is not None:
                self.ctx.count("command_clamps", n_clamped)
        effective = max(self._last_effective, publish_time + self._command_delay.at(publish_time))
        self._last_effective = effective
        self._pending.append((effective, limited))
        self.commands += 1

    def safe_hold_command(self) -> np.ndarray:
        """The current setpoint: the last command (clamped), else the initial position."""
        if self._pending:
            return self._pending[-1][1].copy()
        return self._u[-1].copy()

    async def stop(self) -> None:
        """Hold: the last commands stay in force; nothing else to release."""

    def describe(self) -> dict:
        return {"commands": self.commands, "clamped": self.clamped}
