"""The sim tasks: scenes, object conditions, pose randomization, stage reward and success.

Rewards follow gym-aloha's definitions (contacts between named geoms, 0-4 stages); success is
reward 4. Contact pairs are matched without regard to order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from rtvla.robots.mujoco_aloha.scene import compile_model, load_spec

LEFT_FINGER = "vx300s_left/10_left_gripper_finger"
RIGHT_FINGER = "vx300s_right/10_right_gripper_finger"
SOCKET_GEOMS = ("socket-1", "socket-2", "socket-3", "socket-4")


@dataclass(frozen=True)
class Condition:
    """One object condition of a task (like the report's three garments)."""

    name: str
    prompt: str
    half_size: tuple[float, float, float] | None = None  # the main object's box half-extents
    rgba: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class TaskDef:
    name: str
    scene: str
    objects: tuple[str, ...]  # free-joint object bodies, in qpos order
    main_geom: str  # the geom a condition resizes / recolours
    ranges: tuple[tuple[tuple[float, float], ...], ...]  # per object: x, y, z ranges
    conditions: dict[str, Condition]
    reward: Callable[[set[frozenset[str]]], int]

    def condition(self, name: str) -> Condition:
        if name not in self.conditions:
            raise ValueError(
                f"task {self.name!r} has no condition {name!r}; "
                f"choose from {sorted(self.conditions)}"
            )
        return self.conditions[name]

    def sample_poses(self, rng: np.random.Generator) -> np.ndarray:
        """Object poses (n, 7): position uniform in gym-aloha's ranges, upright."""
        poses = np.zeros((len(self.objects), 7))
        for i, rng_xyz in enumerate(self.ranges):
            low = np.array([r[0] for r in rng_xyz])
            high = np.array([r[1] for r in rng_xyz])
            poses[i, :3] = rng.uniform(low, high)
            poses[i, 3] = 1.0
        return poses

    def build_model(self, condition: str, offscreen_samples: int = 0) -> mujoco.MjModel:
        cond = self.condition(condition)
        spec = load_spec(self.scene)
        if cond.half_size is not None or cond.rgba is not None:
            geom = spec.geom(self.main_geom)
            if cond.half_size is not None:
                old = np.array(geom.size[:3], dtype=float)
                geom.size = list(cond.half_size)
                body = spec.body(self.objects[0])
                scale = float(np.prod(np.array(cond.half_size) / old))
                body.mass = body.mass * scale  # same density as gym-aloha's cube
                body.inertia = [v * scale ** (5 / 3) for v in body.inertia]
            if cond.rgba is not None:
                geom.rgba = list(cond.rgba)
        return compile_model(spec, offscreen_samples)


def transfer_cube_reward(pairs: set[frozenset[str]]) -> int:
    touch_left = frozenset(("red_box", LEFT_FINGER)) in pairs
    touch_right = frozenset(("red_box", RIGHT_FINGER)) in pairs
    touch_table = frozenset(("red_box", "table")) in pairs
    reward = 0
    if touch_right:
        reward = 1
    if touch_right and not touch_table:  # lifted
        reward = 2
    if touch_left:  # attempted transfer
        reward = 3
    if touch_left and not touch_table:  # successful transfer
        reward = 4
    return reward


def insertion_reward(pairs: set[frozenset[str]]) -> int:
    touch_right = frozenset(("red_peg", RIGHT_FINGER)) in pairs
    touch_left = any(frozenset((s, LEFT_FINGER)) in pairs for s in SOCKET_GEOMS)
    peg_table = frozenset(("red_peg", "table")) in pairs
    socket_table = any(frozenset((s, "table")) in pairs for s in SOCKET_GEOMS)
    peg_socket = any(frozenset(("red_peg", s)) in pairs for s in SOCKET_GEOMS)
    pin = frozenset(("red_peg", "pin")) in pairs
    reward = 0
    if touch_left and touch_right:  # touch both
        reward = 1
    if touch_left and touch_right and not peg_table and not socket_table:  # grasp both
        reward = 2
    if peg_socket and not peg_table and not socket_table:  # peg and socket touching
        reward = 3
    if pin:  # successful insertion
        reward = 4
    return reward


_CUBE_PROMPT = "pick up the {} cube with the right arm, hand it over to the left arm and lift it"

TASKS: dict[str, TaskDef] = {
    "transfer_cube": TaskDef(
        name="transfer_cube",
        scene="bimanual_viperx_transfer_cube.xml",
        objects=("box",),
        main_geom="red_box",
        ranges=(((0.0, 0.2), (0.4, 0.6), (0.05, 0.05)),),
        conditions={
            "small_purple": Condition(
                "small_purple",
                _CUBE_PROMPT.format("small purple"),
                (0.015, 0.015, 0.015),
                (0.55, 0.2, 0.8, 1.0),
            ),
            "large_pink": Condition(
                "large_pink",
                _CUBE_PROMPT.format("large pink"),
                (0.024, 0.024, 0.024),
                (1.0, 0.5, 0.75, 1.0),
            ),
            "medium_red": Condition(
                "medium_red",
                _CUBE_PROMPT.format("red"),
                (0.02, 0.02, 0.02),
                (1.0, 0.0, 0.0, 1.0),
            ),
        },
        reward=transfer_cube_reward,
    ),
    "insertion": TaskDef(
        name="insertion",
        scene="bimanual_viperx_insertion.xml",
        objects=("peg", "socket"),
        main_geom="red_peg",
        ranges=(
            ((0.1, 0.2), (0.4, 0.6), (0.05, 0.05)),
            ((-0.2, -0.1), (0.4, 0.6), (0.05, 0.05)),
        ),
        conditions={
            "default": Condition(
                "default",
                "pick up the red peg with the right arm and the blue socket with the left arm, "
                "and insert the peg into the socket",
            ),
        },
        reward=insertion_reward,
    ),
}


def get_task(name: str) -> TaskDef:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose from {sorted(TASKS)}")
    return TASKS[name]


class ContactReward:
    """Evaluates a task's stage reward from the current contacts of an MjData."""

    def __init__(self, model: mujoco.MjModel, task: TaskDef) -> None:
        self.task = task
        self._names = {i: model.geom(i).name for i in range(model.ngeom)}

    def pairs(self, data: mujoco.MjData) -> set[frozenset[str]]:
        n = data.ncon
        if n == 0:
            return set()
        geoms = data.contact.geom[:n]
        return {frozenset((self._names[int(a)], self._names[int(b)])) for a, b in geoms}

    def __call__(self, data: mujoco.MjData) -> int:
        return self.task.reward(self.pairs(data))
