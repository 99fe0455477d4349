"""Recording episodes of the MuJoCo robot under a simple control loop, in virtual time.

`record_episode` drives the real driver (latency chain, cameras and all, as configured) at the
control rate: each tick it observes, asks a controller for the action and publishes it, and it
keeps the observed state, the commanded action and the images of every tick. It is what
`rtvla collect` records and what the expert success figures are measured with; it does not
need the agent (no chunking, no inference latency), so a demonstration is exactly the plan.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from rtvla.clock.virtual import VirtualClock
from rtvla.core.types import Observation
from rtvla.interfaces.robot import RobotContext
from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams, MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.experts import CONTROL_HZ, ExpertPlanner, expert_rng
from rtvla.robots.mujoco_aloha.modes import choose_mode
from rtvla.robots.mujoco_aloha.scene import START_ACTION

# A controller maps (episode time of the tick, observation) to a 14-D action.
Controller = Callable[[float, Observation], np.ndarray]


@dataclass
class Episode:
    episode: int
    seed: int
    condition: str
    prompt: str
    success: bool
    reward: float
    elapsed_s: float
    states: np.ndarray  # (T, 14) observed
    actions: np.ndarray  # (T, 14) commanded
    timestamps: np.ndarray  # (T,) episode time of each tick
    images: dict[str, np.ndarray] = field(default_factory=dict)  # (T, H, W, 3) per camera


class ExpertController:
    """The scripted expert for the episode the robot is in (plans on first use).

    `variants` "multimodal" draws a mode per episode from its seed (`mode` forces one);
    `self.mode` is the current episode's (None for the default expert)."""

    def __init__(
        self,
        robot: MujocoAlohaRobot,
        jitter: bool = True,
        variants: str = "default",
        mode: int | None = None,
    ) -> None:
        self.robot = robot
        self.jitter = jitter
        self.variants = variants
        self.forced_mode = mode
        choose_mode(variants, robot.task.name, 0, mode)  # bad settings fail here, not mid-run
        self._planners: dict[str, ExpertPlanner] = {}
        self.plan = None
        self.mode: int | None = None

    def start_episode(self) -> None:
        robot = self.robot
        cond = robot.condition
        if cond not in self._planners:
            self._planners[cond] = ExpertPlanner(robot.core.model, robot.task, cond)
        rng = expert_rng(robot.seed) if self.jitter else None
        self.mode = choose_mode(self.variants, robot.task.name, robot.seed, self.forced_mode)
        self.plan = self._planners[cond].plan(robot.core.object_init, rng, self.mode)

    @property
    def duration(self) -> float:
        """Length of the scripted motion of the current episode."""
        return 0.0 if self.plan is None else (len(self.plan.actions) - 1) / CONTROL_HZ

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        assert self.plan is not None, "start_episode() first"
        return self.plan.action_at(t)


def hold_still(t: float, obs: Observation) -> np.ndarray:
    """The do-nothing controller: keep the start pose."""
    return START_ACTION.copy()


async def record_episode(
    robot: MujocoAlohaRobot,
    controller: Controller,
    episode: int,
    seed: int,
    hz: float = 50.0,
    tail_s: float = 1.0,
    keep_images: bool = True,
    full_motion: bool = False,
) -> Episode:
    """Run one episode until success + `tail_s` or the time limit; returns what was recorded.

    With `full_motion`, recording goes on at least until the controller's scripted motion
    ends (its `duration`), so a demonstration shows the whole task even where the stage
    reward reaches 4 early (gym-aloha counts a touch of the left finger on a lifted cube).
    """
    clock = robot.ctx.clock
    prompt = await robot.reset(episode, seed)
    start = getattr(controller, "start_episode", None)
    if start is not None:
        start()
    min_s = float(getattr(controller, "duration", 0.0)) if full_motion else 0.0
    t0 = clock.now()
    timer = clock.timer()
    states, actions, stamps = [], [], []
    images: dict[str, list[np.ndarray]] = {name: [] for name in robot.cams.names}
    k = 0
    stop_at = None
    try:
        while True:
            now = clock.now()
            status = robot.episode_status()
            if status.success and stop_at is None:
                stop_at = max(now + tail_s, t0 + min_s)
            time_up = now - t0 >= robot.params.time_limit_s - 1e-9
            if time_up or (stop_at is not None and now >= stop_at - 1e-9):
                break
            obs = await robot.observe()
            action = np.asarray(controller(now - t0, obs), dtype=np.float64)
            robot.command(action, now)
            states.append(obs.state)
            actions.append(action)
            stamps.append(now - t0)
            if keep_images:
                for name in images:
                    images[name].append(obs.images[name])
            k += 1
            await timer.wait_until(t0 + k / hz)
    finally:
        timer.close()
    status = robot.episode_status()
    return Episode(
        episode=episode,
        seed=seed,
        condition=robot.condition,
        prompt=prompt,
        success=status.success,
        reward=status.reward,
        elapsed_s=status.elapsed_s,
        states=np.asarray(states, dtype=np.float64).reshape(-1, 14),
        actions=np.asarray(actions, dtype=np.float64).reshape(-1, 14),
        timestamps=np.asarray(stamps, dtype=np.float64),
        images={n: np.stack(v) for n, v in images.items() if v},
    )


def run_episodes(
    params: MujocoAlohaParams,
    seeds: list[int],
    controller: Callable[[MujocoAlohaRobot], Controller] | None = None,
    hz: float = 50.0,
    tail_s: float = 1.0,
    run_seed: int = 0,
    keep_images: bool = True,
) -> Iterator[Episode]:
    """Episodes for `seeds` (episode i uses condition i mod n) in virtual time, one by one.

    Each episode runs in its own short virtual-clock loop so that episodes can be consumed
    (written to disk) as they are produced.
    """
    clock = VirtualClock()
    robot = MujocoAlohaRobot(params, RobotContext(clock, run_seed))
    ctrl = controller(robot) if controller is not None else ExpertController(robot)
    try:
        for i, seed in enumerate(seeds):

            async def one(i: int = i, seed: int = seed) -> Episode:
                return await record_episode(robot, ctrl, i, seed, hz, tail_s, keep_images)

            yield clock.run(one)
    finally:
        clock.run(robot.stop)
