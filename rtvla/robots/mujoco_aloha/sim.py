"""The simulation core: physics stepped to a target time, delayed commands, state history.

Time is the driver clock's own axis: physics step n of an episode ends at `t0 + n * dt`.
`advance_to(t)` steps until the sim reaches t, applying each queued command at the step
boundary nearest its effective time, recording every step's qpos in a ring buffer (for
delayed proprioception and for rendering camera frames acquired in the past) and evaluating
the stage reward every `reward_every` steps (gym-aloha evaluates it once per 50 Hz control
step). The core is not thread-safe; the real-time runner serializes access with a lock.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from rtvla.robots.mujoco_aloha.scene import START_ACTION, START_ARM_POSE, Layout
from rtvla.robots.mujoco_aloha.tasks import ContactReward, TaskDef

EPS = 1e-9


@dataclass
class EpisodeProgress:
    max_reward: int = 0
    reward: int = 0
    success_time: float | None = None  # episode time of the first reward 4


class SimCore:
    def __init__(
        self,
        model: mujoco.MjModel,
        task: TaskDef,
        history_s: float = 1.0,
        reward_every: int = 10,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.task = task
        self.layout = Layout.from_model(model)
        self.dt = float(model.opt.timestep)
        self.reward_fn = ContactReward(model, task)
        self.reward_every = reward_every
        # Contacts in `data` after mj_step are those of the step's start (one substep stale);
        # gym-aloha (dm_control) reads them after a fresh forward pass. Scoring runs that
        # pass on a scratch copy, so the simulation itself is untouched (bit-exact).
        self._score_data = mujoco.MjData(model)
        self.capacity = max(8, round(history_s / self.dt) + 2)
        self._hist_q = np.zeros((self.capacity, model.nq))
        self.on_step: Callable[[int, float], None] | None = None  # called after each step
        self.t0 = 0.0
        self.steps = 0
        self._pending: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        # (effective time asked, time applied), newest last
        self.applied: collections.deque[tuple[float, float]] = collections.deque(maxlen=100_000)
        self.progress = EpisodeProgress()
        self.object_init = np.zeros((len(task.objects), 7))
        self._q0 = self.data.qpos.copy()

    # --- episodes ------------------------------------------------------------------------

    def reset(self, t0: float, object_poses: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:16] = START_ARM_POSE
        self.layout.ctrl_from_action(START_ACTION, d.ctrl)
        for i, body in enumerate(self.task.objects):
            jid = m.body(body).jntadr[0]
            adr = m.jnt_qposadr[jid]
            d.qpos[adr : adr + 7] = object_poses[i]
        mujoco.mj_forward(m, d)
        self.object_init = np.array(object_poses, dtype=np.float64)
        self.t0 = float(t0)
        self.steps = 0
        self._pending.clear()
        self.applied.clear()
        self.progress = EpisodeProgress()
        self._q0 = d.qpos.copy()  # the robot stood still in its start pose before t0
        self._hist_q[:] = d.qpos

    @property
    def time(self) -> float:
        return self.t0 + self.steps * self.dt

    @property
    def episode_time(self) -> float:
        return self.steps * self.dt

    # --- commands ------------------------------------------------------------------------

    def queue(self, effective: float, action: np.ndarray, apply_at: float | None = None) -> None:
        """Apply `action` (14-D, already clamped) at the step boundary nearest `apply_at`
        (default: `effective`; never one already simulated). `applied` records `effective`
        beside the time it took effect. Times must be non-decreasing."""
        self._pending.append((effective if apply_at is None else apply_at, effective, action))

    def boundary(self, n: int) -> float:
        """The time of physics step boundary n of this episode."""
        return self.t0 + n * self.dt

    # --- stepping ------------------------------------------------------------------------

    def advance_to(self, t: float, max_steps: int | None = None) -> int:
        """Step until the sim time reaches t (at most `max_steps`); returns steps taken."""
        m, d = self.model, self.data
        n_target = int(np.floor((t - self.t0) / self.dt + EPS))
        todo = n_target - self.steps
        if max_steps is not None:
            todo = min(todo, max_steps)
        for _ in range(max(0, todo)):
            start = self.time
            # Nearest step boundary: quantization adds no bias to the command delay.
            while self._pending and self._pending[0][0] <= start + 0.5 * self.dt + EPS:
                _, effective, action = self._pending.popleft()
                self.layout.ctrl_from_action(action, d.ctrl)
                self.applied.append((effective, start))
            mujoco.mj_step(m, d)
            self.steps += 1
            self._hist_q[self.steps % self.capacity] = d.qpos
            if self.steps % self.reward_every == 0:
                self._score()
            if self.on_step is not None:
                self.on_step(self.steps, self.time)
        return max(0, todo)

    def fresh_contacts(self) -> mujoco.MjData:
        """A scratch MjData at the current state with its contacts computed afresh."""
        d, scratch = self.data, self._score_data
        scratch.time = d.time
        scratch.qpos[:] = d.qpos
        scratch.qvel[:] = d.qvel
        if self.model.nmocap:
            scratch.mocap_pos[:] = d.mocap_pos
            scratch.mocap_quat[:] = d.mocap_quat
        mujoco.mj_fwdPosition(self.model, scratch)
        return scratch

    def _score(self) -> None:
        r = self.reward_fn(self.fresh_contacts())
        p = self.progress
        p.reward = r
        p.max_reward = max(p.max_reward, r)
        if r >= 4 and p.success_time is None:
            p.success_time = self.episode_time

    # --- history -------------------------------------------------------------------------

    def qpos_at_step(self, n: int) -> np.ndarray:
        """qpos after step n (n <= 0: the start pose); must be within the history."""
        if n <= 0:
            return self._q0.copy()
        n = min(n, self.steps)
        if self.steps - n >= self.capacity:
            raise ValueError(
                f"state {self.steps - n} steps old is beyond the {self.capacity}-step history "
                "(raise history_s)"
            )
        return self._hist_q[n % self.capacity].copy()

    def qpos_at(self, t: float) -> np.ndarray:
        """qpos at time t, linearly interpolated between steps (arm joints and fingers only
        are meaningful in between; use step times for object poses)."""
        x = (t - self.t0) / self.dt
        n = int(np.floor(x + EPS))
        frac = min(1.0, max(0.0, x - n))
        if n < 0:
            return self.qpos_at_step(0)
        if n >= self.steps:
            return self.qpos_at_step(self.steps)
        a = self.qpos_at_step(n)
        if frac <= EPS:
            return a
        b = self.qpos_at_step(n + 1)
        return a + (b - a) * frac

    def step_of(self, t: float) -> int:
        return round((t - self.t0) / self.dt)

    def object_poses(self) -> np.ndarray:
        m, d = self.model, self.data
        out = np.zeros((len(self.task.objects), 7))
        for i, body in enumerate(self.task.objects):
            adr = m.jnt_qposadr[m.body(body).jntadr[0]]
            out[i] = d.qpos[adr : adr + 7]
        return out
