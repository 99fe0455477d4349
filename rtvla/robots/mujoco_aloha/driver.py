"""The MuJoCo ALOHA bimanual robot: gym-aloha's scenes, tasks, cameras and a latency chain.

Time model. Under the virtual clock the physics advances lazily to `clock.now()` whenever
the driver is observed or asked for its episode status, so it is exactly reproducible from
the seeds. Under the real clock a physics thread keeps it at wall time and a low-priority
render subprocess draws camera frames (`render_worker`), so neither runs on the event loop.

What an observation carries (the times a real driver would report):
- `state`: 14-D joints (per arm 6 angles + gripper 0 closed .. 1 open) as the host sees them
  now, i.e. the sim state `proprio` seconds ago. Its reported time, `sensor_stamps["state"]`,
  is the host receipt time (a driver cannot know the feedback delay). `stamp` follows the
  `stamp` rule (`rtvla.robots.stamps`; default oldest_sensor: the oldest reported stamp).
- `images[cam]`: the newest frame received by now; `sensor_stamps[cam]` is the camera's
  timestamp (acquisition + offset), `sensor_stamps[cam + ".received"]` the host receipt time.
- `true_times`: the true acquisition time of the state and of each image (analysis only).
- `extras` (only with `privileged: true`): object poses at the state's true time, the initial
  object poses, the episode time of `stamp`, the episode seed and condition index.
- `safe_hold_command()`: the position setpoint in force (last command, else the start pose).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import threading
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from rtvla.core.types import Observation
from rtvla.interfaces.robot import EpisodeStatus, Robot, RobotContext, RobotSpec
from rtvla.robots.delays import DelayProcess
from rtvla.robots.mujoco_aloha.cameras import CameraRig
from rtvla.robots.mujoco_aloha.latency import LatencyChain
from rtvla.robots.mujoco_aloha.realtime import RealtimePhysics
from rtvla.robots.mujoco_aloha.render_worker import SceneKey
from rtvla.robots.mujoco_aloha.scene import JOINT_NAMES, START_ACTION
from rtvla.robots.mujoco_aloha.sim import SimCore
from rtvla.robots.mujoco_aloha.tasks import TASKS, get_task
from rtvla.robots.stamps import STAMP_HELP, StampRule, load_offsets, observation_stamp

DEFAULT_CAMERAS = ["top", "left_wrist", "right_wrist"]


class MujocoAlohaParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    task: Literal["transfer_cube", "insertion"] = "transfer_cube"
    conditions: list[str] | None = Field(
        None, description="object conditions, cycled per episode; None: all of the task's"
    )
    time_limit_s: float = Field(10.0, gt=0)
    cameras: list[str] = Field(default_factory=lambda: list(DEFAULT_CAMERAS))
    width: int = Field(224, ge=8, le=4096)
    height: int = Field(224, ge=8, le=4096)
    fps: float = Field(30.0, gt=0, le=500)
    latency: LatencyChain = Field(default_factory=LatencyChain)
    privileged: bool = Field(False, description="expose object poses and episode time in extras")
    physics: Literal["auto", "lazy", "thread"] = Field(
        "auto", description="auto: lazy under the virtual clock, a thread under the real one"
    )
    history_s: float = Field(1.0, gt=0.1, description="state history kept for delayed reads")
    offscreen_samples: int = Field(0, ge=0, le=8, description="multisampling (slow on a CPU)")
    render_worker: Literal["process", "thread"] = Field(
        "process", description="real clock: render in a low-priority subprocess or a thread"
    )
    render_processes: int = Field(
        0, ge=0, le=64, description="virtual clock: render ahead in N subprocesses (0: inline)"
    )
    stamp: StampRule = Field(
        "oldest_sensor",
        description=STAMP_HELP + ". Default oldest_sensor: the state's stamp is its receipt "
        "time, so 'received' and 'state' would date camera inputs tens of ms too fresh",
    )
    calibration: str | None = Field(
        None, description='stamp "corrected": JSON file {"offsets_ms": {"state": .., cam: ..}}'
    )

    @model_validator(mode="after")
    def _check(self) -> MujocoAlohaParams:
        task = TASKS[self.task]
        for c in self.conditions or []:
            task.condition(c)
        if self.conditions is not None and not self.conditions:
            raise ValueError("conditions: give at least one, or leave it out for all")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras: duplicate names in {self.cameras}")
        if self.stamp == "corrected" and not self.calibration:
            raise ValueError("stamp 'corrected' needs calibration: a JSON file of offsets_ms")
        return self


class MujocoAlohaRobot(Robot):
    Params = MujocoAlohaParams

    def __init__(self, params: MujocoAlohaParams, ctx: RobotContext) -> None:
        super().__init__(params, ctx)
        self.task = get_task(params.task)
        self.condition_names = list(params.conditions or self.task.conditions)
        self.spec = RobotSpec(
            action_dim=14,
            state_dim=14,
            cameras=tuple(params.cameras),
            joint_names=JOINT_NAMES,
            has_tasks=True,
            stamp_rule=params.stamp,
        )
        self._offsets = (
            load_offsets(params.calibration, ["state", *params.cameras])
            if params.stamp == "corrected" and params.calibration
            else None
        )
        self._models: dict[str, tuple[SimCore, CameraRig]] = {}
        self._lock = threading.Lock()
        self._physics: RealtimePhysics | None = None
        self._lag_stats: dict | None = None  # of the last physics thread, kept after stop
        self._run_lag: collections.deque[float] = collections.deque(maxlen=1_000_000)
        self._reported: dict[str, int] = {}
        self._threaded = params.physics == "thread" or (
            params.physics == "auto" and ctx.clock.kind == "real"
        )
        if self._threaded and ctx.clock.deterministic:
            raise ValueError(
                "robot.params.physics: 'thread' tracks wall time and would make a virtual-clock "
                "run nondeterministic; use 'auto' or 'lazy' with the virtual clock"
            )
        self.commands = 0
        self.clamped = 0
        self.episode = 0
        self.seed = ctx.seed
        self._last_effective = -np.inf
        self._select(self.condition_names[0])
        layout = self.core.layout  # the same limits for every condition's scene
        self.spec = dataclasses.replace(
            self.spec,
            position_limits=tuple(
                (float(lo), float(hi))
                for lo, hi in zip(layout.joint_low, layout.joint_high, strict=True)
            ),
        )
        self._reset_now(self.seed)

    # --- models --------------------------------------------------------------------------

    def _model_for(self, condition: str) -> tuple[SimCore, CameraRig]:
        """The condition's sim core and cameras, built on first use (not made current)."""
        if condition not in self._models:
            model = self.task.build_model(condition, self.params.offscreen_samples)
            core = SimCore(model, self.task, self.params.history_s)
            p = self.params
            cams = CameraRig(
                model,
                p.cameras,
                p.width,
                p.height,
                p.fps,
                p.latency.camera_offset,
                p.latency.camera_readout,
                core.dt,
                SceneKey(self.task.name, condition, p.offscreen_samples),
            )
            if not self._threaded:
                cams.pool_size = p.render_processes
            core.on_step = lambda step, t, core=core, cams=cams: cams.on_step(
                step, t, core.data.qpos
            )
            self._models[condition] = (core, cams)
        return self._models[condition]

    def _select(self, condition: str) -> None:
        self.core, self.cams = self._model_for(condition)
        self.condition = condition
        self.condition_index = list(self.task.conditions).index(condition)
        self.prompt = self.task.conditions[condition].prompt

    def _prepare(self, conditions: list[str]) -> None:
        """Build these conditions' scenes and start their renderers (real clock). Blocking
        (model compilation, a render subprocess's start-up): run off the event loop."""
        for condition in conditions:
            _, cams = self._model_for(condition)
            cams.start_thread(self.params.render_worker, self.ctx.clock.now)

    def _reset_now(self, seed: int) -> None:
        now = self.ctx.clock.now()
        poses = self.task.sample_poses(np.random.default_rng(seed))
        streams = np.random.SeedSequence([self.ctx.seed & 0xFFFFFFFF, seed & 0xFFFFFFFF, 0xA10A])
        s_state, s_cmd, s_cam, s_round = streams.spawn(4)
        latency = self.params.latency
        # the state feedback and the command link as delay processes: in order, and the
        # same distribution at any observation or publish rate
        self.proprio = DelayProcess(latency.proprio, np.random.default_rng(s_state), now)
        self.command_delay = DelayProcess(latency.command, np.random.default_rng(s_cmd), now)
        self._round_carry = float(np.random.default_rng(s_round).random())  # in [0, 1)
        self.core.reset(now, poses)
        self.cams.reset(now, self.core.data.qpos, np.random.default_rng(s_cam))
        self.cams.on_step(0, now, self.core.data.qpos)
        self._last_effective = -np.inf
        self._setpoint = START_ACTION.copy()  # what reset put in the actuators
        self._last_apply_step = -1
        self._last_t_state = -np.inf
        self.seed = seed

    # --- lifecycle -----------------------------------------------------------------------

    async def start(self) -> None:
        if self._threaded:
            # every condition's scene and renderer now, off the loop: a later reset to
            # another condition then only swaps models (it never waits for a renderer)
            await asyncio.to_thread(self._prepare, self.condition_names)
            self._start_physics()

    def _start_physics(self) -> None:
        self._physics = RealtimePhysics(self.core, self._lock, self.ctx.clock.now)
        self._physics.start()

    def _stop_physics(self) -> None:
        if self._physics is not None:
            self._physics.stop()
            self._run_lag.extend(self._physics.lag)
            self._lag_stats = self._physics.lag_stats()
            self._physics = None

    def _report(self) -> None:
        """Physics lag (over the run's episodes), late renders and skipped frames into the
        run summary's counters (set to their values: the counters are additive)."""
        if self.ctx.count is None:
            return
        values = {
            "robot_render_late": sum(c.render_late for _, c in self._models.values()),
            "robot_frames_skipped": sum(c.frames_skipped for _, c in self._models.values()),
        }
        if self._run_lag:
            lag_us = np.asarray(self._run_lag) * 1e6
            values["robot_physics_lag_p50_us"] = int(np.percentile(lag_us, 50))
            values["robot_physics_lag_p99_us"] = int(np.percentile(lag_us, 99))
            values["robot_physics_lag_max_us"] = int(lag_us.max())
        for name, value in values.items():
            self.ctx.count(name, value - self._reported.get(name, 0))
            self._reported[name] = value

    def _stop_threads(self) -> None:
        self._stop_physics()
        for _, cams in self._models.values():
            cams.close()

    async def reset(self, episode: int, seed: int) -> str:
        """Start an episode. Under the real clock another condition's scene is made ready
        off the event loop first (normally already by `start`), and the episode's t0 is
        set only then, so no episode time is lost to preparation."""
        condition = self.condition_names[episode % len(self.condition_names)]
        self.episode = episode
        restart = self._physics is not None and condition != self.condition
        if restart:
            ready = condition in self._models and self._models[condition][1].running
            if not ready:
                await asyncio.to_thread(self._prepare, [condition])
            self._stop_physics()  # the physics thread moves to the other model
        with self._lock:
            self._select(condition)
            self._reset_now(seed)  # t0: now, with the scene and its renderer ready
        if restart:
            self._start_physics()
        if self._physics is not None and self.cams.enabled and self.cams.running:
            # the episode's first observation has images (the render thread draws the
            # pre-episode frames in a few ms; waited for off the loop)
            await asyncio.to_thread(self.cams.wait_first_frames)
        if self._physics is not None:
            if episode > 0:  # the last episode's lag counts; start-up's does not
                self._run_lag.extend(self._physics.lag)
            self._physics.clear_lag()
        return self.prompt

    async def stop(self) -> None:
        """Hold: the last commands stay in force; stop the threads and free the renderers."""
        self._stop_threads()
        self._report()

    # --- observing -----------------------------------------------------------------------

    def _check_physics(self) -> None:
        if self._physics is not None and self._physics.error is not None:
            raise RuntimeError(f"physics thread failed: {self._physics.error!r}")

    async def observe(self) -> Observation:
        self._check_physics()
        now = self.ctx.clock.now()
        lock = self._lock if self._physics is not None else contextlib.nullcontext()
        with lock:
            core = self.core
            if self._physics is None:
                core.advance_to(now)
            t_state = min(max(now - self.proprio.at(now), self._last_t_state), core.time)
            self._last_t_state = t_state
            qpos = core.qpos_at(t_state)
            state = core.layout.state_from_qpos(qpos)
            stamps = {"state": now}
            true_times = {"state": t_state}
            images = {}
            for name in self.cams.names:
                frame = self.cams.latest(name, now)
                if frame is None:
                    continue
                images[name] = frame.image
                stamps[name] = frame.stamp
                stamps[f"{name}.received"] = frame.received
                true_times[name] = frame.t_acq
            stamp = observation_stamp(self.params.stamp, now, stamps, self._offsets)
            extras = {}
            if self.params.privileged:
                extras = {
                    "object_poses": self._poses_of(core.qpos_at_step(core.step_of(t_state))),
                    "object_init": core.object_init.copy(),
                    "episode_time": np.array([stamp - core.t0]),
                    "episode_seed": np.array([self.seed]),
                    "condition_index": np.array([self.condition_index]),
                }
        return Observation(
            stamp=stamp,
            state=state,
            images=images,
            prompt=self.prompt,
            sensor_stamps=stamps,
            true_times=true_times,
            extras=extras,
        )

    def _poses_of(self, qpos: np.ndarray) -> np.ndarray:
        m = self.core.model
        out = np.zeros((len(self.task.objects), 7))
        for i, body in enumerate(self.task.objects):
            adr = m.jnt_qposadr[m.body(body).jntadr[0]]
            out[i] = qpos[adr : adr + 7]
        return out

    # --- commanding ----------------------------------------------------------------------

    def command(self, action: np.ndarray, publish_time: float) -> None:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (14,):
            raise ValueError(f"mujoco_aloha command has shape {action.shape}, expected (14,)")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"mujoco_aloha command is not finite: {action}")
        layout = self.core.layout
        limited = np.clip(action, layout.joint_low, layout.joint_high)
        n_clamped = int(np.count_nonzero(limited != action))
        if n_clamped:
            self.clamped += n_clamped
            if self.ctx.count is not None:
                self.ctx.count("command_clamps", n_clamped)
        self._setpoint = limited
        effective = max(self._last_effective, publish_time + self.command_delay.at(publish_time))
        self._last_effective = effective
        lock = self._lock if self._physics is not None else contextlib.nullcontext()
        with lock:
            core = self.core
            # onto the physics grid by error diffusion: the rounding error carries over, so a
            # fixed 15.3 ms is 15.3 ms on average (within dt / N over N commands), not always
            # the nearest boundary's 16
            x = (effective - core.t0) / core.dt
            n = int(np.floor(x + self._round_carry))
            self._round_carry += x - n
            n = max(n, self._last_apply_step)
            self._last_apply_step = n
            core.queue(effective, limited, apply_at=core.boundary(n))
        self.commands += 1

    def safe_hold_command(self) -> np.ndarray:
        """The position setpoint the arms hold: the last command (clamped), or the start
        pose the reset put in the actuators before any command this episode."""
        return self._setpoint.copy()

    # --- episodes ------------------------------------------------------------------------

    def episode_status(self) -> EpisodeStatus:
        """Done at success (stage reward 4) or the time limit; `reward` is the highest stage
        reached so far, `elapsed_s` the completion time (or the time so far)."""
        self._check_physics()
        lock = self._lock if self._physics is not None else contextlib.nullcontext()
        with lock:
            core = self.core
            if self._physics is None:
                core.advance_to(self.ctx.clock.now())
            p = core.progress
            success = p.success_time is not None
            elapsed = p.success_time if success else core.episode_time
            done = success or core.episode_time >= self.params.time_limit_s - 1e-9
            return EpisodeStatus(
                done=done,
                success=success,
                reward=float(p.max_reward),
                elapsed_s=float(elapsed),
                info={"reward_now": p.reward, "condition": self.condition},
            )

    def describe(self) -> dict:
        out = {
            "task": self.task.name,
            "condition": self.condition,
            "commands": self.commands,
            "clamped": self.clamped,
            "render_late": sum(c.render_late for _, c in self._models.values()),
            "frames_skipped": sum(c.frames_skipped for _, c in self._models.values()),
        }
        if self._physics is not None:
            out["physics_lag"] = self._physics.lag_stats()
        elif self._lag_stats is not None:
            out["physics_lag"] = self._lag_stats
        return out
