"""The calibration scene: a time-code display per camera and an end-effector marker.

The report's sec. 3.1 calibration films a display that shows the time and a marker on the end
effector. In the sim an image depends on joint positions only and the scene has no mocap body,
so the display is made of joints: per camera a black plate facing it, in front of it at the
start pose, with `BITS` white cells, each on a slide joint that moves the cell in front of the
plate (bit 1) or behind it (bit 0). After every physics step the cells are set to the binary
code of the step's time, `round(t / dt) mod 2**BITS`, so a frame shows the time it was
acquired at the physics step's resolution (2 ms). The cells are emissive (their colour does
not depend on lighting) and collide with nothing; their bodies hang off the world body after
everything else, so the robot's joints keep their qpos addresses. The marker is a green
emissive sphere on the left gripper (no mass, no contacts), seen by the top camera.

`CalibrationAlohaRobot` is the MuJoCo ALOHA driver with this scene (virtual clock, inline
rendering: a render subprocess would rebuild the plain scene). What the estimation may use
from here is the display's geometry (where its cells are in each image), never the simulator's
state: the estimation reads only images and the driver's stamps.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rtvla.robots.mujoco_aloha.driver import MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.scene import (
    START_ACTION,
    START_ARM_POSE,
    Layout,
    compile_model,
    load_spec,
)

BITS = 12  # 4096 steps of 2 ms: the code repeats every 8.192 s
MARKER_RGBA = (0.0, 1.0, 0.0, 1.0)
MARKER_BODY = "vx300s_left/gripper_link"
CELL_SHOW = 0.0  # slide position of a cell showing 1 (in front of the plate)
CELL_HIDE = 1.0  # how far (in cell depths) a 0 cell moves behind the plate


@dataclass(frozen=True)
class DisplayGeometry:
    """Where a camera's display cells appear in its image (pixel row, col of each bit)."""

    camera: str
    cells_px: np.ndarray  # (BITS, 2) row, col; bit 0 first
    cell_px: float  # a cell's size in pixels (the decoder samples within half of it)
    width: int
    height: int


def settled_qpos(model: mujoco.MjModel, seconds: float = 1.0) -> np.ndarray:
    """The robot's pose after holding the start command for `seconds`: the arms sag a little
    under gravity, which moves a narrow wrist camera's view by many pixels."""
    data = mujoco.MjData(model)
    data.qpos[:16] = START_ARM_POSE
    Layout.from_model(model).ctrl_from_action(START_ACTION, data.ctrl)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return data.qpos.copy()


def _camera_frame(
    model: mujoco.MjModel, camera: str, qpos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation (columns: x right, y up, z backwards) at pose `qpos`."""
    data = mujoco.MjData(model)
    data.qpos[: qpos.shape[0]] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    cid = model.camera(camera).id
    return data.cam_xpos[cid].copy(), data.cam_xmat[cid].reshape(3, 3).copy()


def _display_layout(
    model: mujoco.MjModel, camera: str, width: int, height: int, qpos: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Display centre, camera rotation, cell half-size and depth step for one camera.

    The plate sits just beyond the near clipping plane, in the image's top band (the top
    camera: centred, 60% of the width; a narrow wrist camera: its top-left corner, which sees
    only the sky beside the gripper), so the arms and the marker stay in view.
    """
    pos, rot = _camera_frame(model, camera, qpos)
    fovy = np.deg2rad(model.camera(camera).fovy[0])
    dist = 1.4 * model.vis.map.znear * model.stat.extent
    half_h = dist * np.tan(fovy / 2)  # half the view's height at that distance
    half_w = half_h * width / height
    narrow = fovy < np.deg2rad(40)
    span, x_at, y_at = (0.32, -0.62, 0.6) if narrow else (0.6, 0.0, 0.8)
    cell = span * 2 * half_w / (2 * BITS)  # cells with a gap of one cell between them
    centre = pos - dist * rot[:, 2] + y_at * half_h * rot[:, 1] + x_at * half_w * rot[:, 0]
    return centre, rot, cell / 2, cell


def add_display(
    spec: mujoco.MjSpec, model: mujoco.MjModel, camera: str, w: int, h: int, qpos: np.ndarray
) -> None:
    """A plate facing `camera` (at pose `qpos`) with BITS cells on slide joints (bit 0 on
    the image's right)."""
    centre, rot, half, depth = _display_layout(model, camera, w, h, qpos)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    plate = spec.worldbody.add_body(name=f"calib_{camera}", pos=list(centre), quat=list(quat))
    n, pitch = BITS, 4 * half  # cells of 2*half with a gap of one cell
    plate.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[pitch * n / 2, half * 3, depth / 4],
        material="calib_black",
        contype=0,
        conaffinity=0,
        mass=0,
    )
    for i in range(n):
        x = pitch * ((n - 1) / 2 - i)
        cell = plate.add_body(
            name=f"calib_{camera}_bit{i}",
            pos=[x, 0, depth / 2],
            mass=1e-3,
            inertia=[1e-7, 1e-7, 1e-7],
            explicitinertial=True,
        )
        cell.add_joint(
            name=f"calib_{camera}_bit{i}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, 0, -1],
            range=[CELL_SHOW, CELL_HIDE * 2 * depth],
            armature=1e-6,
        )
        cell.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[half * 0.9, half * 0.9, depth / 8],
            material="calib_white",
            contype=0,
            conaffinity=0,
            mass=0,
        )


def build_calibration_model(
    scene_file: str, cameras: list[str], width: int, height: int, offscreen_samples: int = 0
) -> mujoco.MjModel:
    """The task scene with a display in front of each camera and the gripper marker."""
    base = compile_model(load_spec(scene_file))
    rest = settled_qpos(base)
    spec = load_spec(scene_file)
    for name, rgba, emit in (
        ("calib_black", [0, 0, 0, 1], 0.0),
        ("calib_white", [1, 1, 1, 1], 1.0),
        ("calib_green", list(MARKER_RGBA), 1.0),
    ):
        spec.add_material(name=name, rgba=rgba, emission=emit)
    for cam in cameras:
        add_display(spec, base, cam, width, height, rest)
    gripper = spec.body(MARKER_BODY)
    gripper.add_geom(
        name="calib_marker",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.015, 0, 0],
        pos=[0.0, 0.0, 0.06],
        material="calib_green",
        contype=0,
        conaffinity=0,
        mass=0,
    )
    return compile_model(spec, offscreen_samples)


class TimeCodeDriver:
    """Sets the display cells to the code of each physics step's time."""

    def __init__(self, model: mujoco.MjModel, cameras: list[str], dt: float) -> None:
        self.dt = dt
        adrs, depth = [], []
        for cam in cameras:
            for i in range(BITS):
                j = model.joint(f"calib_{cam}_bit{i}")
                adrs.append(int(j.qposadr[0]))
                depth.append(float(j.range[1]))
        self.adr = np.array(adrs, dtype=np.int64).reshape(len(cameras), BITS)
        self.hide = np.array(depth).reshape(len(cameras), BITS)
        self.dof = np.array(
            [int(model.joint(f"calib_{c}_bit{i}").dofadr[0]) for c in cameras for i in range(BITS)]
        )
        self.weights = 1 << np.arange(BITS)

    def code(self, t: float) -> int:
        return round(t / self.dt) % (1 << BITS)

    def apply(self, data: mujoco.MjData, t: float) -> None:
        bits = (self.code(t) & self.weights) > 0
        data.qpos[self.adr] = np.where(bits, CELL_SHOW, self.hide)
        data.qvel[self.dof] = 0.0


def project(
    model: mujoco.MjModel, camera: str, points: np.ndarray, w: int, h: int, qpos: np.ndarray
) -> np.ndarray:
    """Pixel (row, col) of world points in `camera` at pose `qpos` (pinhole, fovy)."""
    pos, rot = _camera_frame(model, camera, qpos)
    rel = (points - pos) @ rot  # camera coordinates: x right, y up, z backwards
    fovy = np.deg2rad(model.camera(camera).fovy[0])
    f = (h / 2) / np.tan(fovy / 2)
    col = w / 2 + f * rel[:, 0] / -rel[:, 2]
    row = h / 2 - f * rel[:, 1] / -rel[:, 2]
    return np.stack([row, col], axis=1)


def display_geometry(model: mujoco.MjModel, camera: str, w: int, h: int) -> DisplayGeometry:
    """Where the cells of `camera`'s display appear in its image, the robot at rest (from the
    scene's geometry, like knowing where a real display was mounted)."""
    qpos = settled_qpos(model)
    for i in range(BITS):  # cells where they show a 1 (the settling let them fall)
        qpos[model.joint(f"calib_{camera}_bit{i}").qposadr[0]] = CELL_SHOW
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    pts = np.array([data.xpos[model.body(f"calib_{camera}_bit{i}").id] for i in range(BITS)])
    px = project(model, camera, pts, w, h, qpos)
    spacing = float(np.median(np.linalg.norm(np.diff(px, axis=0), axis=1)))
    return DisplayGeometry(camera, px, spacing / 2, w, h)


class CalibrationAlohaRobot(MujocoAlohaRobot):
    """The MuJoCo ALOHA driver on the calibration scene (virtual clock, inline rendering)."""

    def __init__(self, params, ctx) -> None:
        if ctx.clock.kind != "virtual":
            raise ValueError("the calibration scene runs under the virtual clock only")
        params = params.model_copy(update={"render_processes": 0})
        self.time_code: TimeCodeDriver | None = None
        super().__init__(params, ctx)

    def _select(self, condition: str) -> None:
        fresh = condition not in self._models
        if fresh:
            p = self.params
            model = build_calibration_model(
                self.task.scene, list(p.cameras), p.width, p.height, p.offscreen_samples
            )
            real_task = self.task
            self.task = _TaskWithModel(real_task, model)
            try:
                super()._select(condition)
            finally:
                self.task = real_task
            core, _cams = self._models[condition]
            tc = TimeCodeDriver(model, list(p.cameras), core.dt)
            inner = core.on_step

            def on_step(step: int, t: float, core=core, tc=tc, inner=inner) -> None:
                tc.apply(core.data, t)
                inner(step, t)

            core.on_step = on_step
            self.time_code = tc
        else:
            super()._select(condition)

    def display_geometry(self, camera: str) -> DisplayGeometry:
        p = self.params
        return display_geometry(self.core.model, camera, p.width, p.height)


class _TaskWithModel:
    """The task with `build_model` returning the calibration model (everything else: the task)."""

    def __init__(self, task, model: mujoco.MjModel) -> None:
        self._task = task
        self._model = model

    def build_model(self, condition: str, offscreen_samples: int = 0) -> mujoco.MjModel:
        return self._model

    def __getattr__(self, name: str):
        return getattr(self._task, name)
