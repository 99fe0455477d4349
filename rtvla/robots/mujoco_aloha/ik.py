"""Inverse kinematics for one ViperX arm: damped least squares with `mj_jac` on a scratch MjData.

The target is the pose of the arm's grasp point: a point between the finger pads, fixed in the
gripper_link frame, with the gripper_link's orientation. Joint limits are respected by clipping.
Which of the arm's IK branches a solution lands in depends on the seed: the expert seeds each
waypoint several ways and keeps the unwound solution (see experts.py).
"""

from __future__ import annotations

import mujoco
import numpy as np

from rtvla.robots.mujoco_aloha.scene import ARMS, START_ARM_POSE, Layout

GRASP_OFFSET = np.array([0.12, 0.0, 0.0])  # finger pad centre in the gripper_link frame


class ArmIK:
    def __init__(
        self,
        model: mujoco.MjModel,
        arm: str,
        damping: float = 0.02,
        rot_weight: float = 0.4,
    ) -> None:
        if arm not in ARMS:
            raise ValueError(f"arm must be one of {ARMS}, not {arm!r}")
        self.model = model
        self.data = mujoco.MjData(model)
        self.data.qpos[:16] = START_ARM_POSE
        layout = Layout.from_model(model)
        i = ARMS.index(arm)
        self.qadr = layout.arm_qpos[6 * i : 6 * i + 6]
        self.dofs = layout.arm_dofs[i]
        self.body = layout.gripper_body[i]
        jids = [model.dof_jntid[d] for d in self.dofs]
        self.low = model.jnt_range[jids, 0]
        self.high = model.jnt_range[jids, 1]
        self.damping = damping
        self.rot_weight = rot_weight
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._quat = np.zeros(4)
        self._cur = np.zeros(4)
        self._err_quat = np.zeros(4)
        self._vel = np.zeros(3)
        self._damp = (damping**2) * np.eye(6)
        self._jac = np.zeros((6, 6))
        self._err = np.zeros(6)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grasp point position and gripper rotation matrix for arm joints q (6,)."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        rot = self.data.xmat[self.body].reshape(3, 3).copy()
        return self.data.xpos[self.body] + rot @ GRASP_OFFSET, rot

    def solve(
        self,
        pos: np.ndarray,
        rot: np.ndarray,
        q_init: np.ndarray,
        iters: int = 60,
        tol: float = 1e-4,
        prior: np.ndarray | None = None,
        prior_weight: float = 0.02,
    ) -> tuple[np.ndarray, float]:
        """Joint angles (6,) reaching the grasp pose, and the final error (m + weighted rad).

        With `prior`, each step also pulls the joints weakly towards it (Levenberg-Marquardt
        with a joint-space prior): that decides the directions the task leaves nearly free,
        which near the straight-wrist singularity would otherwise spin forearm roll and wrist
        rotate against each other.
        """
        m, d = self.model, self.data
        q = np.clip(np.asarray(q_init, dtype=np.float64).copy(), self.low, self.high)
        mujoco.mju_mat2Quat(self._quat, np.asarray(rot, dtype=np.float64).reshape(-1))
        err_norm = np.inf
        for _ in range(iters):
            d.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            cur_rot = d.xmat[self.body].reshape(3, 3)
            point = d.xpos[self.body] + cur_rot @ GRASP_OFFSET
            err = self._err
            err[:3] = pos - point
            mujoco.mju_mat2Quat(self._cur, d.xmat[self.body])
            mujoco.mju_negQuat(self._err_quat, self._cur)
            mujoco.mju_mulQuat(self._err_quat, self._quat, self._err_quat)
            mujoco.mju_quat2Vel(self._vel, self._err_quat, 1.0)
            err[3:] = self._vel * self.rot_weight
            err_norm = float(np.sqrt(err @ err))
            if err_norm < tol:
                break
            mujoco.mj_jac(m, d, self._jacp, self._jacr, point, self.body)
            jac = self._jac
            jac[:3] = self._jacp[:, self.dofs]
            jac[3:] = self._jacr[:, self.dofs] * self.rot_weight
            if prior is None:
                dq = jac.T @ np.linalg.solve(jac @ jac.T + self._damp, err)
            else:
                mu2 = prior_weight**2
                lhs = jac.T @ jac + self._damp + mu2 * np.eye(6)
                dq = np.linalg.solve(lhs, jac.T @ err + mu2 * (prior - q))
            step = np.max(np.abs(dq))
            if step > 0.3:
                dq *= 0.3 / step
            q = np.minimum(np.maximum(q + dq, self.low), self.high)
        return q, err_norm
