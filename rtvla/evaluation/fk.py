"""Forward kinematics of the two ALOHA ViperX arms from 14-D joint vectors (the report's App. D).

A 14-D vector (per arm: 6 joint angles, gripper in [0, 1]) is written into a scratch MjData
the way the MuJoCo driver maps an action to joints: clipped to the command limits, arm angles
into the arm joints, the gripper through gym-aloha's finger mapping into both finger slides
(left +x, right -x). `mj_kinematics` then gives every body frame. Per arm the TCP position is
the midpoint of the two finger links' origins and its orientation is the frame of the link the
sixth joint (wrist_rotate) turns, `gripper_link`, as in the report's URDF-based evaluation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

# mujoco picks its GL backend when first imported; the driver's cameras render headless with
# EGL, so a process that imports this module first must not pin another backend.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from rtvla.robots.mujoco_aloha.scene import (
    ARMS,
    START_ARM_POSE,
    Layout,
    gripper_to_finger,
    load_spec,
)

DEFAULT_SCENE = "bimanual_viperx_transfer_cube.xml"


@dataclass(frozen=True)
class TcpPoses:
    """TCP poses of both arms for N joint vectors: positions in metres, rotation matrices."""

    position: np.ndarray  # (N, 2, 3), arm order left, right
    rotation: np.ndarray  # (N, 2, 3, 3)


class AlohaFK:
    """TCP poses of both arms, computed on a scratch MjData (the model is never stepped)."""

    def __init__(self, model: mujoco.MjModel | None = None, scene: str = DEFAULT_SCENE) -> None:
        self.model = model if model is not None else load_spec(scene).compile()
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:16] = START_ARM_POSE
        self.layout = Layout.from_model(self.model)
        m = self.model
        self.right_finger_qpos = np.array(
            [m.jnt_qposadr[m.joint(f"vx300s_{arm}/right_finger").id] for arm in ARMS]
        )
        self.finger_bodies = np.array(
            [
                [m.body(f"vx300s_{arm}/left_finger_link").id for arm in ARMS],
                [m.body(f"vx300s_{arm}/right_finger_link").id for arm in ARMS],
            ]
        )  # (2 fingers, 2 arms)
        self.end_link = np.array(self.layout.gripper_body)

    def set_joints(self, joints: np.ndarray) -> None:
        """Write one 14-D vector into qpos as the driver commands it (limits, finger map)."""
        q = np.clip(
            np.asarray(joints, dtype=np.float64), self.layout.joint_low, self.layout.joint_high
        )
        a = q.reshape(2, 7)
        qpos = self.data.qpos
        qpos[self.layout.arm_qpos] = a[:, :6].reshape(-1)
        finger = gripper_to_finger(a[:, 6])
        qpos[self.layout.finger_qpos] = finger
        qpos[self.right_finger_qpos] = -finger

    def poses(self, joints: np.ndarray) -> TcpPoses:
        """TCP poses for joint vectors of shape (14,) or (N, 14)."""
        q = np.asarray(joints, dtype=np.float64)
        if q.ndim == 1:
            q = q[None]
        if q.ndim != 2 or q.shape[1] != 14:
            raise ValueError(f"ALOHA joint vectors must be (N, 14), got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("ALOHA joint vectors contain NaN or inf")
        n = q.shape[0]
        pos = np.empty((n, 2, 3))
        rot = np.empty((n, 2, 3, 3))
        d = self.data
        for i in range(n):
            self.set_joints(q[i])
            mujoco.mj_kinematics(self.model, d)
            pos[i] = 0.5 * (d.xpos[self.finger_bodies[0]] + d.xpos[self.finger_bodies[1]])
            rot[i] = d.xmat[self.end_link].reshape(2, 3, 3)
        return TcpPoses(pos, rot)


def rotation_error_deg(r_ref: np.ndarray, r_pred: np.ndarray) -> np.ndarray:
    """SO(3) geodesic angle of R = R_ref^T R_pred in degrees.

    The report writes arccos(clip((tr R - 1) / 2, -1, 1)); this evaluates the same angle as
    atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2), which stays exact near 0 where arccos loses
    half the digits (identical rotations give 0, not 1e-6 deg).
    """
    rel = np.einsum("...ji,...jk->...ik", r_ref, r_pred)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = rel - np.swapaxes(rel, -1, -2)
    sin = 0.5 * np.linalg.norm(
        np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], -1), axis=-1
    )
    return np.degrees(np.arctan2(sin, np.clip(cos, -1.0, 1.0)))


def tcp_errors(ref: TcpPoses, pred: TcpPoses) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame, per-arm translation error (mm) and rotation error (deg): (N, 2) each."""
    trans_mm = 1000.0 * np.linalg.norm(pred.position - ref.position, axis=-1)
    return trans_mm, rotation_error_deg(ref.rotation, pred.rotation)
