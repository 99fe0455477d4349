"""Action-error metrics of the report's Appendix D, from predicted and recorded actions.

Joint metrics cover the 12 rotational arm joints of the 14-D ALOHA vector (indices 0-5 left,
7-12 right), in rad, pooled over all evaluated frames and joints: MAE, RMSE, the 95th
percentile and the maximum of |error|. The two grippers (indices 6 and 13) are reported
separately as MAE in dataset command units. TCP errors (mm, deg) are means over frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rtvla.evaluation.fk import AlohaFK, tcp_errors


@dataclass(frozen=True)
class ActionLayout:
    """Which action dimensions are arm joints (rad) and which are gripper commands."""

    arm_joints: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12)
    grippers: dict[str, int] = field(default_factory=lambda: {"left": 6, "right": 13})

    def check(self, action_dim: int) -> None:
        bad = [i for i in (*self.arm_joints, *self.grippers.values()) if not 0 <= i < action_dim]
        if bad:
            raise ValueError(
                f"action layout indices {bad} are outside the {action_dim}-D action vector"
            )
        if not self.arm_joints:
            raise ValueError("action layout needs at least one arm joint")


ALOHA = ActionLayout()


def joint_metrics(pred: np.ndarray, ref: np.ndarray, layout: ActionLayout = ALOHA) -> dict:
    """MAE, RMSE, P95, max |error| over all arm joints and frames, and MAE per joint."""
    pred, ref = _pair(pred, ref)
    layout.check(pred.shape[1])
    err = np.abs(pred[:, list(layout.arm_joints)] - ref[:, list(layout.arm_joints)])
    return {
        "joint_mae": float(err.mean()),
        "joint_rmse": float(np.sqrt((err**2).mean())),
        "joint_p95": float(np.percentile(err, 95)),
        "joint_max": float(err.max()),
        "joint_mae_per_joint": [float(x) for x in err.mean(0)],
    }


def gripper_metrics(pred: np.ndarray, ref: np.ndarray, layout: ActionLayout = ALOHA) -> dict:
    """Gripper MAE per arm, in the dataset's command units."""
    pred, ref = _pair(pred, ref)
    layout.check(pred.shape[1])
    return {
        f"gripper_mae_{arm}": float(np.abs(pred[:, i] - ref[:, i]).mean())
        for arm, i in layout.grippers.items()
    }


def tcp_metrics(fk: AlohaFK, pred: np.ndarray, ref: np.ndarray) -> dict:
    """Mean TCP translation (mm) and rotation (deg) error per arm, by forward kinematics."""
    pred, ref = _pair(pred, ref)
    trans, rot = tcp_errors(fk.poses(ref), fk.poses(pred))
    out = {}
    for a, arm in enumerate(("left", "right")):
        out[f"tcp_trans_mm_{arm}"] = float(trans[:, a].mean())
        out[f"tcp_rot_deg_{arm}"] = float(rot[:, a].mean())
    return out


def _pair(pred: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if pred.ndim != 2 or pred.shape != ref.shape:
        raise ValueError(
            f"predicted and recorded actions must both be (frames, dim); got {pred.shape} "
            f"and {ref.shape}"
        )
    if pred.shape[0] == 0:
        raise ValueError("no frames to evaluate")
    return pred, ref
