"""The ALOHA bimanual ViperX scenes shipped by the `gym-aloha` package, loaded with plain MuJoCo.

Only gym-aloha's `assets/` folder is used (XML and meshes); its Python modules (and their
dm_control dependency) are never imported. The assets are found through the import system
without importing the package.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

PHYSICS_DT = 0.002  # the scenes' own timestep; checked at load

ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
ARMS = ("left", "right")
JOINT_NAMES = tuple(
    f"{arm}_{joint}" for arm in ARMS for joint in (*ARM_JOINTS, "gripper")
)  # the 14-D action and state layout: per arm 6 joints + normalized gripper

# gym-aloha's start pose (per arm: 6 joints, left finger, right finger).
START_ARM_POSE = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.02239, -0.02239] * 2, dtype=np.float64)
START_ACTION = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.0] * 2, dtype=np.float64)

# Gripper mapping of gym-aloha: normalized 0 (closed) .. 1 (open) <-> finger joint position.
FINGER_CLOSE = 0.01844
FINGER_OPEN = 0.05800


def gripper_to_finger(g: np.ndarray | float) -> np.ndarray | float:
    return g * (FINGER_OPEN - FINGER_CLOSE) + FINGER_CLOSE


def finger_to_gripper(x: np.ndarray | float) -> np.ndarray | float:
    return (x - FINGER_CLOSE) / (FINGER_OPEN - FINGER_CLOSE)


class SceneError(RuntimeError):
    """The gym-aloha assets are missing or not what the driver expects."""


def assets_dir() -> Path:
    spec = importlib.util.find_spec("gym_aloha")
    if spec is None or not spec.submodule_search_locations:
        raise SceneError(
            "the MuJoCo ALOHA scenes come from the PyPI package gym-aloha: pip install gym-aloha"
        )
    path = Path(next(iter(spec.submodule_search_locations))) / "assets"
    if not path.is_dir():
        raise SceneError(f"gym-aloha is installed but has no assets folder at {path}")
    return path


@dataclass(frozen=True)
class Layout:
    """Indices into qpos/ctrl for the 14-D action and state of the two arms."""

    arm_qpos: np.ndarray  # (12,) qpos addresses of the 6 arm joints per arm, left then right
    finger_qpos: np.ndarray  # (2,) qpos address of each arm's left finger
    arm_ctrl: np.ndarray  # (12,) actuator ids of the arm joints
    finger_ctrl: np.ndarray  # (2, 2) actuator ids of (left finger, right finger) per arm
    joint_low: np.ndarray  # (14,) command limits in action units
    joint_high: np.ndarray
    arm_dofs: np.ndarray  # (2, 6) dof addresses per arm (for Jacobians)
    gripper_body: tuple[int, int]  # body id of each arm's gripper_link

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> Layout:
        arm_qpos, arm_ctrl, finger_qpos, finger_ctrl, dofs = [], [], [], [], []
        low, high = [], []
        act_of_joint = {int(model.actuator_trnid[i, 0]): i for i in range(model.nu)}
        for arm in ARMS:
            arm_dofs = []
            for joint in ARM_JOINTS:
                jid = _joint_id(model, f"vx300s_{arm}/{joint}")
                arm_qpos.append(model.jnt_qposadr[jid])
                arm_ctrl.append(act_of_joint[jid])
                arm_dofs.append(model.jnt_dofadr[jid])
                low.append(model.jnt_range[jid, 0])
                high.append(model.jnt_range[jid, 1])
            jl = _joint_id(model, f"vx300s_{arm}/left_finger")
            jr = _joint_id(model, f"vx300s_{arm}/right_finger")
            finger_qpos.append(model.jnt_qposadr[jl])
            finger_ctrl.append((act_of_joint[jl], act_of_joint[jr]))
            dofs.append(arm_dofs)
            low.append(0.0)
            high.append(1.0)
        return cls(
            arm_qpos=np.array(arm_qpos),
            finger_qpos=np.array(finger_qpos),
            arm_ctrl=np.array(arm_ctrl),
            finger_ctrl=np.array(finger_ctrl),
            joint_low=np.array(low),
            joint_high=np.array(high),
            arm_dofs=np.array(dofs),
            gripper_body=(
                model.body("vx300s_left/gripper_link").id,
                model.body("vx300s_right/gripper_link").id,
            ),
        )

    def ctrl_from_action(self, action: np.ndarray, ctrl: np.ndarray) -> None:
        """Write a 14-D action into the actuator controls (fingers per gym-aloha's mapping)."""
        a = action.reshape(2, 7)
        ctrl[self.arm_ctrl] = a[:, :6].reshape(-1)
        finger = gripper_to_finger(a[:, 6])
        ctrl[self.finger_ctrl[:, 0]] = finger
        ctrl[self.finger_ctrl[:, 1]] = -finger

    def state_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """The 14-D state: arm joint angles and normalized gripper opening, per arm."""
        out = np.empty(14)
        out.reshape(2, 7)[:, :6] = qpos[self.arm_qpos].reshape(2, 6)
        out.reshape(2, 7)[:, 6] = finger_to_gripper(qpos[self.finger_qpos])
        return out


def _joint_id(model: mujoco.MjModel, name: str) -> int:
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    if jid < 0:
        raise SceneError(f"the scene has no joint {name!r}")
    return jid


def load_spec(scene_file: str) -> mujoco.MjSpec:
    path = assets_dir() / scene_file
    if not path.is_file():
        raise SceneError(f"gym-aloha has no scene {scene_file!r} in {path.parent}")
    return mujoco.MjSpec.from_file(str(path))


def compile_model(spec: mujoco.MjSpec, offscreen_samples: int = 0) -> mujoco.MjModel:
    model = spec.compile()
    if abs(model.opt.timestep - PHYSICS_DT) > 1e-12:
        raise SceneError(f"scene timestep is {model.opt.timestep}, expected {PHYSICS_DT}")
    model.vis.quality.offsamples = offscreen_samples  # multisampling costs ~3x on a CPU
    return model
