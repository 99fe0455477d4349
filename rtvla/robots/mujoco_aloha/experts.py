"""Scripted experts: end-effector waypoints per task, turned into joint targets by IK.

As in ACT's scripted policies, each arm follows timed waypoints (grasp-point position,
gripper orientation, gripper opening) planned once from the initial object poses; between
waypoints position and opening are linear and orientation is slerped. Every 50 Hz step is
solved by damped-least-squares IK on the scene's own model, warm-started from the previous
step. A seeded generator jitters waypoint times and positions slightly so demonstrations
differ even for the same object pose.

An optional mode (see modes.py) picks one of two multimodal variants of a task's plan; with
no mode the plan is today's unimodal expert, draw for draw.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mujoco
import numpy as np

from rtvla.robots.mujoco_aloha.ik import ArmIK
from rtvla.robots.mujoco_aloha.scene import START_ARM_POSE
from rtvla.robots.mujoco_aloha.tasks import TaskDef

CONTROL_HZ = 50.0
# Transfer-cube handover height (meeting point z): the default, and the two modes' heights.
HANDOVER_Z = 0.25
HANDOVER_Z_MODES = (0.20, 0.32)
# Insertion: how long the second arm waits at its start pose in the "which arm first" modes.
INSERTION_LAG_S = 1.0
LEFT_BASE = np.array([-0.469, 0.5])  # the arms' bases in the world (xy)
RIGHT_BASE = np.array([0.469, 0.5])


def _heading(base: np.ndarray, target: np.ndarray) -> float:
    """The yaw that points a gripper from an arm's base towards a target (xy)."""
    return float(np.arctan2(target[1] - base[1], target[0] - base[0]))


def rot_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll); pitch > 0 tilts the gripper's x (approach) axis down."""
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cx, sx = np.cos(roll), np.sin(roll)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def _v(x: float, y: float, z: float) -> np.ndarray:
    return np.array([x, y, z], dtype=np.float64)


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(rot, dtype=np.float64).reshape(-1))
    return q


def _slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - u) * theta) * q0 + np.sin(u * theta) * q1) / np.sin(theta)


@dataclass(frozen=True)
class Waypoint:
    t: float
    pos: np.ndarray  # grasp point, world frame
    rot: np.ndarray  # gripper_link orientation (3, 3)
    gripper: float  # 0 closed .. 1 open


class ArmPath:
    """Timed waypoints of one arm, evaluated at any time (held after the last)."""

    def __init__(self, waypoints: list[Waypoint]) -> None:
        if any(b.t <= a.t for a, b in itertools.pairwise(waypoints)):
            raise ValueError("waypoint times must increase")
        self.wps = waypoints
        self._quats = [_quat(w.rot) for w in waypoints]

    @property
    def duration(self) -> float:
        return self.wps[-1].t

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        wps = self.wps
        if t <= wps[0].t:
            return wps[0].pos, wps[0].rot, wps[0].gripper
        for i in range(len(wps) - 1):
            a, b = wps[i], wps[i + 1]
            if t <= b.t:
                u = (t - a.t) / (b.t - a.t)
                pos = a.pos + u * (b.pos - a.pos)
                q = _slerp(self._quats[i], self._quats[i + 1], u)
                rot = np.zeros(9)
                mujoco.mju_quat2Mat(rot, q)
                return pos, rot.reshape(3, 3), a.gripper + u * (b.gripper - a.gripper)
        last = wps[-1]
        return last.pos, last.rot, last.gripper


@dataclass
class ExpertPlan:
    """A planned demonstration: joint actions at 50 Hz from the episode start."""

    actions: np.ndarray  # (T, 14)
    ik_error: float  # worst IK residual along the plan
    paths: tuple[ArmPath, ArmPath]

    def action_at(self, t: float) -> np.ndarray:
        """The action for episode time t (held after the end of the plan)."""
        k = int(np.clip(np.floor(t * CONTROL_HZ + 1e-6), 0, len(self.actions) - 1))
        return self.actions[k]


class ExpertPlanner:
    """Plans expert demonstrations for one scene model (one task condition)."""

    def __init__(self, model: mujoco.MjModel, task: TaskDef, condition: str) -> None:
        self.model = model
        self.task = task
        self.condition = task.condition(condition)
        self.ik = (ArmIK(model, "left"), ArmIK(model, "right"))
        self.start = [ik.forward(START_ARM_POSE[8 * i : 8 * i + 6]) for i, ik in enumerate(self.ik)]

    def plan(
        self, object_init: np.ndarray, rng: np.random.Generator | None, mode: int | None = None
    ) -> ExpertPlan:
        """The plan for these object poses; `mode` picks a multimodal variant (None: default)."""
        jitter = _Jitter(rng)
        if self.task.name == "transfer_cube":
            left, right = self._transfer_cube(object_init, jitter, mode)
        elif self.task.name == "insertion":
            left, right = self._insertion(object_init, jitter, mode)
        else:
            raise ValueError(f"no scripted expert for task {self.task.name!r}")
        return self._solve(ArmPath(left), ArmPath(right))

    # --- waypoints -----------------------------------------------------------------------

    def _start_wp(self, arm: int) -> Waypoint:
        pos, rot = self.start[arm]
        return Waypoint(0.0, pos, rot, 0.0)

    def _transfer_cube(
        self, objects: np.ndarray, j: _Jitter, mode: int | None = None
    ) -> tuple[list, list]:
        half = (self.condition.half_size or (0.02, 0.02, 0.02))[2]
        cube = np.array([objects[0, 0], objects[0, 1], half])
        pick_pitch = np.deg2rad(60)
        # The gripper heads where the waist points it (a cube's yaw does not matter).
        pick = rot_zyx(_heading(RIGHT_BASE, cube), pick_pitch, 0.0)
        # Grasp point height: fingertips (0.034 m beyond it) ~6 mm above the table.
        gp_z = max(half, 0.006 + 0.034 * np.sin(pick_pitch))
        grasp = np.array([cube[0], cube[1], gp_z]) + j.vec(0.002, 0.002, 0.0)
        meet_z = HANDOVER_Z if mode is None else HANDOVER_Z_MODES[mode]
        meet = np.array([0.0, 0.5, meet_z]) + j.vec(0.01, 0.01, 0.01)
        held = np.array([0.0, 0.0, half - gp_z])  # cube centre relative to the grasp point
        handover = rot_zyx(0.0, 0.0, np.pi / 2)
        t = j.times([1.8, 2.6, 3.4, 4.0, 4.4, 5.2, 6.2, 7.2, 8.0], 0.05)
        carry = rot_zyx(_heading(RIGHT_BASE, meet), pick_pitch, 0.0)
        right = [
            self._start_wp(1),
            Waypoint(t[0], grasp + _v(0, 0, 0.08), pick, 1.0),
            Waypoint(t[1], grasp, pick, 1.0),
            Waypoint(t[2], grasp, pick, 0.0),
            Waypoint(t[3], meet + _v(0.05, 0, 0), carry, 0.0),
            Waypoint(t[4], meet, carry, 0.0),
            Waypoint(t[6], meet, carry, 0.0),
            Waypoint(t[6] + 0.4, meet, carry, 1.0),
            Waypoint(t[7], meet + _v(0.1, 0, 0), carry, 1.0),
            Waypoint(t[8], meet + _v(0.1, 0, 0), carry, 1.0),
        ]
        cube_at_meet = meet + held
        left_grasp = cube_at_meet + np.array([-0.012, 0.0, 0.0])
        left = [
            self._start_wp(0),
            Waypoint(t[1] - 0.6, cube_at_meet + _v(-0.12, 0, 0), handover, 1.0),
            Waypoint(t[5], left_grasp, handover, 1.0),
            Waypoint(t[6] - 0.4, left_grasp, handover, 1.0),
            Waypoint(t[6], left_grasp, handover, 0.0),
            Waypoint(t[7], left_grasp + _v(-0.1, 0, 0), handover, 0.0),
            Waypoint(t[8], left_grasp + _v(-0.1, 0, 0), handover, 0.0),
        ]
        return left, right

    def _insertion(
        self, objects: np.ndarray, j: _Jitter, mode: int | None = None
    ) -> tuple[list, list]:
        peg_z, socket_z = 0.01, 0.022  # rest heights of the object centres
        pitch = np.deg2rad(60)
        pick_r = rot_zyx(np.pi, pitch, 0.0)
        pick_l = rot_zyx(0.0, pitch, 0.0)
        gp_z = 0.006 + 0.034 * np.sin(pitch)
        peg = np.array([objects[0, 0], objects[0, 1], gp_z]) + j.vec(0.002, 0.002, 0.0)
        socket = np.array([objects[1, 0], objects[1, 1], gp_z]) + j.vec(0.002, 0.002, 0.0)
        meet = np.array([0.0, 0.5, 0.15]) + j.vec(0.01, 0.01, 0.01)
        # Fixed headings along x keep the long objects aligned with each other (the wrist
        # rolls to compensate the waist's yaw). Put the object centres on one line: each
        # grasp point sits above its object centre.
        right_meet = meet + np.array([0.0, 0.0, gp_z - peg_z])
        left_meet = meet + np.array([0.0, 0.0, gp_z - socket_z])
        t = j.times([2.4, 3.4, 4.4, 5.7, 6.8, 8.0], 0.05)
        right = [
            self._start_wp(1),
            Waypoint(t[0], peg + _v(0, 0, 0.08), pick_r, 1.0),
            Waypoint(t[1], peg, pick_r, 1.0),
            Waypoint(t[2] - 0.3, peg, pick_r, 0.0),
            Waypoint(t[2], peg, pick_r, 0.0),
            Waypoint(t[3], right_meet + _v(0.14, 0, 0), pick_r, 0.0),
            Waypoint(t[4], right_meet + _v(0.045, 0, 0), pick_r, 0.0),
            Waypoint(t[5], right_meet + _v(0.045, 0, 0), pick_r, 0.0),
        ]
        left = [
            self._start_wp(0),
            Waypoint(t[0], socket + _v(0, 0, 0.08), pick_l, 1.0),
            Waypoint(t[1], socket, pick_l, 1.0),
            Waypoint(t[2] - 0.3, socket, pick_l, 0.0),
            Waypoint(t[2], socket, pick_l, 0.0),
            Waypoint(t[3], left_meet + _v(-0.14, 0, 0), pick_l, 0.0),
            Waypoint(t[4], left_meet + _v(-0.045, 0, 0), pick_l, 0.0),
            Waypoint(t[5], left_meet + _v(-0.045, 0, 0), pick_l, 0.0),
        ]
        if mode is None:
            return left, right
        # Mode 0: the left arm moves first; mode 1: the right arm does. The leader waits at
        # its approach point (index 5, time t[3]) until the follower gets there.
        if mode == 0:
            return _lead(left, 5, INSERTION_LAG_S), _follow(right, INSERTION_LAG_S)
        return _follow(left, INSERTION_LAG_S), _lead(right, 5, INSERTION_LAG_S)

    # --- IK ------------------------------------------------------------------------------

    def _solve(self, left: ArmPath, right: ArmPath) -> ExpertPlan:
        duration = max(left.duration, right.duration)
        steps = round(duration * CONTROL_HZ) + 1
        actions = np.zeros((steps, 14))
        worst = 0.0
        for arm, path in enumerate((left, right)):
            ik = self.ik[arm]
            keys = self._waypoint_solutions(ik, path, START_ARM_POSE[8 * arm : 8 * arm + 6])
            times = [w.t for w in path.wps]

            def key_at(t: float, keys=keys, times=times) -> np.ndarray:
                i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))
                if i + 1 >= len(times):
                    return keys[i]
                u = (t - times[i]) / (times[i + 1] - times[i])
                return keys[i] + u * (keys[i + 1] - keys[i])

            q_prev = keys[0]
            for k in range(steps):
                t = k / CONTROL_HZ
                pos, rot, grip = path.at(t)
                # Continuity from the previous step, with the joint-space line between the
                # waypoint solutions as a weak prior: it keeps the waypoints' IK branch.
                q, err = ik.solve(pos, rot, q_prev, iters=30, prior=key_at(t))
                q_prev = q
                worst = max(worst, err)
                actions[k, 7 * arm : 7 * arm + 6] = q
                actions[k, 7 * arm + 6] = grip
        return ExpertPlan(actions, worst, (left, right))

    @staticmethod
    def _waypoint_solutions(ik: ArmIK, path: ArmPath, q_start: np.ndarray) -> list[np.ndarray]:
        """IK at every waypoint from several seeds, preferring an unwound wrist.

        Warm-starting from the previous pose alone lets the solver swing forearm roll and
        wrist rotate by ~pi to avoid crossing the straight-wrist singularity; seeds with the
        wrist already bent choose the branch a human operator would.
        """
        sols = [q_start.copy()]
        for wp in path.wps[1:]:
            prev = sols[-1]
            seeds = [prev]
            for bend in (0.6, -0.6):
                s = prev.copy()
                s[3], s[4], s[5] = 0.0, bend, 0.0
                seeds.append(s)
            best, best_cost = prev, np.inf
            for seed in seeds:
                q, err = ik.solve(wp.pos, wp.rot, seed, iters=100)
                flipped = abs(q[3]) > np.pi / 2  # forearm rolled over: the wrist is upside down
                cost = err * 1e3 + 10.0 * flipped + 0.5 * float(np.abs(q - prev).sum())
                if cost < best_cost:
                    best, best_cost = q, cost
            sols.append(best)
        return sols


def _follow(wps: list[Waypoint], delay: float) -> list[Waypoint]:
    """The arm that moves second: it holds its start pose for `delay`, then runs its plan."""
    start = wps[0]
    hold = Waypoint(delay, start.pos, start.rot, start.gripper)
    return [start, hold] + [Waypoint(w.t + delay, w.pos, w.rot, w.gripper) for w in wps[1:]]


def _lead(wps: list[Waypoint], wait_at: int, delay: float) -> list[Waypoint]:
    """The arm that moves first: its plan up to waypoint `wait_at`, held there for `delay`,
    then the rest shifted by `delay`."""
    w = wps[wait_at]
    head = [*wps[: wait_at + 1], Waypoint(w.t + delay, w.pos, w.rot, w.gripper)]
    return head + [Waypoint(x.t + delay, x.pos, x.rot, x.gripper) for x in wps[wait_at + 1 :]]


def expert_rng(seed: int) -> np.random.Generator:
    """The expert's own randomization stream for an episode seed."""
    return np.random.default_rng([seed & 0xFFFFFFFF, 0xE4])


class _Jitter:
    """Small seeded perturbations; none without a generator."""

    def __init__(self, rng: np.random.Generator | None) -> None:
        self.rng = rng

    def vec(self, sx: float, sy: float, sz: float) -> np.ndarray:
        if self.rng is None:
            return np.zeros(3)
        return self.rng.uniform(-1, 1, 3) * np.array([sx, sy, sz])

    def times(self, base: list[float], s: float) -> list[float]:
        if self.rng is None:
            return list(base)
        return [b + float(self.rng.uniform(-s, s)) for b in base]
