"""Offscreen rendering of one MuJoCo model, shared by the camera rig and the render worker."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; set before the renderer loads

import mujoco
import numpy as np


class FrameRenderer:
    """Renders frames of one model; owns a GL context, so use it from one thread only."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        try:
            self.renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as exc:  # missing EGL/OSMesa libraries, too large a framebuffer
            raise RuntimeError(
                f"cannot create a {width}x{height} MuJoCo renderer with MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL')!r} ({exc}); install libegl1 libgl1-mesa-dri "
                "libegl-mesa0, or run with cameras: [] (state only)"
            ) from exc
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # shadows and reflections cost ~10x on a CPU
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    def render(self, qpos: np.ndarray, camera: str) -> np.ndarray:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self.renderer.update_scene(self.data, camera=camera)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()
