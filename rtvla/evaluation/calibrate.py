"""Latency calibration (the report's sec. 3.1) from images and reported timestamps only.

The robot holds still for `static_s`, then moves one joint sinusoidally at several
frequencies while the session commands it at `command_hz`, reads its state and keeps, of each
new camera frame, the time code its display shows and (top camera) where the end-effector
marker is. Estimated, each with mean and std:

- camera timestamp offset = camera stamp - acquisition time read from the time code;
- image readout = host receipt - camera stamp (both the driver's stamps);
- proprioceptive delay: the reported state's lag behind the marker's motion (the true motion),
  per sample by inverting the marker's fitted sinusoid, and as a phase at each frequency;
- command-to-motion: the marker's phase lag behind the published command at each frequency,
  i.e. transport delay plus the joint servo's own response (a phase lag that depends on the
  frequency) plus half a command period for the zero-order hold. It is reported as measured
  and net of the hold.

The simulator's state is never read: the MuJoCo scene (calibration_scene.py) only adds the
display and the marker, and the geometry that says where the display's cells are in the image.
The result file `{"offsets_ms": {"state": .., "<camera>": ..}, "components": {...}}` is what a
driver's `stamp: corrected` rule reads: a reported stamp minus its offset is the true time.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

MARKER_MIN_PIXELS = 4


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RobotRef(Strict):
    name: str = "mujoco_aloha"
    params: dict[str, Any] = Field(default_factory=dict)


class CalibrateConfig(Strict):
    name: str = "calibrate"
    robot: RobotRef = Field(default_factory=RobotRef)
    joint: str = Field("left_waist", description="the joint moved (a name of the robot's spec)")
    amplitude_rad: float = Field(0.15, gt=0, le=0.5)
    frequencies_hz: list[float] = Field(default_factory=lambda: [0.5, 1.0, 2.0], min_length=1)
    seconds_per_frequency: float = Field(4.0, gt=0)
    settle_s: float = Field(1.0, ge=0, description="left out at the start of each frequency")
    rest_s: float = Field(1.0, ge=0, description="hold still first, unused: the arms settle")
    static_s: float = Field(1.5, ge=0.3, description="then still: camera offsets, readout")
    command_hz: float = Field(50.0, gt=0)
    observation_hz: float = Field(50.0, gt=0)
    marker_camera: str = "top"
    max_latency_s: float = Field(0.5, gt=0, description="frames older than this: misread")
    seed: int = 0
    out_dir: str = "runs/calibrate"

    @model_validator(mode="after")
    def _check(self) -> CalibrateConfig:
        if any(f <= 0 or f > self.command_hz / 4 for f in self.frequencies_hz):
            raise ValueError(
                f"frequencies_hz: each must be in (0, command_hz / 4 = {self.command_hz / 4}]"
            )
        if self.settle_s >= self.seconds_per_frequency:
            raise ValueError("settle_s must be shorter than seconds_per_frequency")
        return self


@dataclass
class FrameRecord:
    camera: str
    stamp: float
    received: float
    code: int | None  # None: the time code could not be read
    marker: tuple[float, float] | None  # (row, col) centroid, marker camera only


@dataclass
class Recording:
    """What the session saw: only driver-reported values and what the images show."""

    dt_code: float
    code_bits: int
    t0: float  # the recording starts here (after the rest)
    segments: list[tuple[float, float, float]]  # (frequency, start, end)
    commands: list[tuple[float, float]] = field(default_factory=list)  # (publish t, value)
    feedback: list[tuple[float, float]] = field(default_factory=list)  # (reported stamp, value)
    frames: list[FrameRecord] = field(default_factory=list)
    truth: list[tuple[float, float]] = field(default_factory=list)  # validation only


# --- reading images -----------------------------------------------------------------------


def read_code(image: np.ndarray, cells_px: np.ndarray, cell_px: float) -> int | None:
    """The binary number the display's cells show (bit 0 first), None if any cell is unclear."""
    gray = image.mean(axis=2) if image.ndim == 3 else image
    r = max(1, int(cell_px * 0.5))
    code = 0
    for i, (row, col) in enumerate(cells_px):
        y, x = round(row), round(col)
        if not (r <= y < gray.shape[0] - r and r <= x < gray.shape[1] - r):
            return None
        v = float(gray[y - r + 1 : y + r, x - r + 1 : x + r].mean())
        if 70 < v < 185:
            return None  # half covered: the display moved out of place in the image
        if v >= 185:
            code |= 1 << i
    return code


def marker_centroid(image: np.ndarray) -> tuple[float, float] | None:
    """Centroid (row, col) of the pure-green marker pixels."""
    img = image.astype(np.int16)
    mask = (img[..., 1] > 180) & (img[..., 0] < 90) & (img[..., 2] < 90)
    n = int(mask.sum())
    if n < MARKER_MIN_PIXELS:
        return None
    rows, cols = np.nonzero(mask)
    return float(rows.mean()), float(cols.mean())


# --- the session --------------------------------------------------------------------------


async def record(
    robot,
    clock,
    cfg: CalibrateConfig,
    joint: int,
    geometry: dict,
    code_dt: float,
    code_bits: int,
    truth: Callable[[float], float] | None = None,
) -> Recording:
    """Hold still, then sweep the frequencies; commands on the tick grid of `command_hz`."""
    await robot.reset(0, cfg.seed)
    t0 = clock.now()
    first = await robot.observe()
    base = np.asarray(first.state, dtype=np.float64).copy()
    segments, t = [], t0 + cfg.rest_s + cfg.static_s
    for f in cfg.frequencies_hz:
        segments.append((f, t, t + cfg.seconds_per_frequency))
        t += cfg.seconds_per_frequency
    end = t
    rec = Recording(code_dt, code_bits, t0 + cfg.rest_s, segments)
    h = 1.0 / cfg.command_hz
    obs_every = max(1, round(cfg.command_hz / cfg.observation_hz))
    seen: dict[str, float] = {}
    n = 0
    while True:
        tick = t0 + n * h
        if tick > end:
            break
        await clock.sleep_until(tick)
        value = base[joint]
        for f, s, e in segments:
            if s <= tick < e:
                value = base[joint] + cfg.amplitude_rad * math.sin(2 * math.pi * f * (tick - s))
        cmd = base.copy()
        cmd[joint] = value
        robot.command(cmd, tick)
        rec.commands.append((tick, value))
        if n % obs_every == 0:
            obs = await robot.observe()
            rec.feedback.append(
                (float(obs.sensor_stamps.get("state", obs.stamp)), obs.state[joint])
            )
            if truth is not None:
                rec.truth.append((tick, truth(tick)))
            for cam, img in obs.images.items():
                stamp = float(obs.sensor_stamps[cam])
                if seen.get(cam) == stamp:
                    continue
                seen[cam] = stamp
                g = geometry.get(cam)
                code = None if g is None else read_code(img, g.cells_px, g.cell_px)
                marker = marker_centroid(img) if cam == cfg.marker_camera else None
                received = float(obs.sensor_stamps.get(f"{cam}.received", obs.stamp))
                rec.frames.append(FrameRecord(cam, stamp, received, code, marker))
        n += 1
    return rec


# --- estimation ---------------------------------------------------------------------------


def acquisition_time(code: int, received: float, dt: float, bits: int) -> float:
    """The time a code shows: the latest time with that code not after the frame's receipt."""
    period = dt * (1 << bits)
    base = code * dt
    m = math.floor((received - base) / period + 1e-9)
    return base + m * period


def fit_phasor(t: np.ndarray, y: np.ndarray, f: float) -> complex:
    """Least-squares y = c + Re(P exp(i w t)); returns P."""
    w = 2 * math.pi * f
    a = np.stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)], axis=1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return complex(coef[1], -coef[2])


def lag_s(later: complex, earlier: complex, f: float) -> float:
    """How long the signal with phasor `later` lags `earlier` (in (-T/2, T/2])."""
    phase = -np.angle(later / earlier)
    phase = (phase + math.pi) % (2 * math.pi) - math.pi
    return float(phase / (2 * math.pi * f))


def stats_ms(values: list[float] | np.ndarray) -> dict[str, float] | None:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return None
    return {"mean": float(v.mean() * 1e3), "std": float(v.std() * 1e3), "n": int(v.size)}


def _plausible(fr: FrameRecord, t_acq: float, max_age: float) -> bool:
    """A decoded time no later than the frame's receipt and not absurdly older (a misread
    code of a display that moved in the image lands anywhere in the code's 8 s period)."""
    return 0.0 <= fr.received - t_acq <= max_age


def estimate(rec: Recording, cfg: CalibrateConfig) -> dict[str, Any]:
    """The four components from a recording (images and reported stamps only)."""
    still_end = min(s for _, s, _ in rec.segments) if rec.segments else math.inf
    cams = sorted({fr.camera for fr in rec.frames})
    offsets, readouts, acq, read = {}, {}, {}, {}
    for cam in cams:
        mine = [fr for fr in rec.frames if fr.camera == cam and fr.stamp >= rec.t0]
        timed = []
        for fr in mine:
            if fr.code is None:
                continue
            ta = acquisition_time(fr.code, fr.received, rec.dt_code, rec.code_bits)
            if _plausible(fr, ta, cfg.max_latency_s):
                timed.append((fr, ta))
        acq[cam] = timed
        read[cam] = len(timed)
        # offsets from the still phase: a moving wrist camera may misread its display
        offsets[cam] = stats_ms([fr.stamp - ta for fr, ta in timed if ta < still_end])
        readouts[cam] = stats_ms([fr.received - fr.stamp for fr in mine])
    h = 1.0 / cfg.command_hz
    per_f = []
    proprio_samples: list[float] = []
    sign = None
    cmd = np.array(rec.commands)
    fb = np.array(rec.feedback)
    marks = [(ta, fr.marker) for fr, ta in acq.get(cfg.marker_camera, []) if fr.marker is not None]
    for f, s, e in sorted(rec.segments):
        lo = s + cfg.settle_s
        sel_c = (cmd[:, 0] >= lo) & (cmd[:, 0] < e)
        sel_f = (fb[:, 0] >= lo) & (fb[:, 0] < e)
        mk = sorted((ta, m) for ta, m in marks if lo - 0.2 <= ta < e)
        if sel_c.sum() < 8 or sel_f.sum() < 8 or len(mk) < 8:
            per_f.append({"frequency_hz": f, "error": "too few samples"})
            continue
        tm = np.array([ta for ta, _ in mk])
        inside = tm >= lo
        pc = fit_phasor(cmd[sel_c, 0], cmd[sel_c, 1], f)
        series = {
            "row": np.array([m[0] for _, m in mk]),
            "col": np.array([m[1] for _, m in mk]),
        }
        fits = {k: fit_phasor(tm[inside], v[inside], f) for k, v in series.items()}
        axis = max(fits, key=lambda k: abs(fits[k]))
        pm = fits[axis]
        if sign is None:  # lowest frequency: the marker's direction against the joint's
            sign = 1.0 if abs(lag_s(pm, pc, f)) < 0.25 / f else -1.0
        pm = pm * sign
        pf = fit_phasor(fb[sel_f, 0], fb[sel_f, 1], f)
        c2m = lag_s(pm, pc, f)
        proprio = lag_s(pf, pm, f)
        per_f.append(
            {
                "frequency_hz": f,
                "command_to_motion_ms": c2m * 1e3,
                "command_to_motion_net_of_hold_ms": (c2m - h / 2) * 1e3,
                "proprio_phase_ms": proprio * 1e3,
                "marker_amplitude_px": float(abs(pm)),
                "frames": int(inside.sum()),
            }
        )
        # Per sample: where along the marker's own trajectory (scaled to the joint) each
        # state reading sits, one linearized step from the phase estimate.
        w = 2 * math.pi * f
        m_ser = series[axis] * sign
        gain = abs(pf) / abs(pm)
        m0, c0 = float(np.mean(m_ser[inside])), float(np.mean(fb[sel_f, 1]))
        for ti, yi in fb[sel_f]:
            slope = (1j * w * pf * np.exp(1j * w * ti)).real
            if abs(slope) < 0.5 * w * abs(pf):
                continue  # near a turning point the reading says little about time
            q = c0 + (np.interp(ti - proprio, tm, m_ser) - m0) * gain
            proprio_samples.append(proprio + (q - yi) / slope)
    good = [p for p in per_f if "error" not in p]
    c2m_vals = [p["command_to_motion_ms"] / 1e3 for p in good]
    phase_mean = float(np.mean([p["proprio_phase_ms"] for p in good])) if good else None
    per_sample = stats_ms(proprio_samples)
    proprio_est = None
    if phase_mean is not None:
        proprio_est = {
            "mean": phase_mean,
            "std": per_sample["std"] if per_sample else None,
            "n": per_sample["n"] if per_sample else 0,
            "mean_per_sample": per_sample["mean"] if per_sample else None,
        }
    spread = stats_ms(c2m_vals)
    return {
        "offsets_ms": {
            "state": phase_mean,
            **{cam: (o["mean"] if o else None) for cam, o in offsets.items()},
        },
        "components": {
            "camera_offset": offsets,
            "camera_readout": readouts,
            "proprio": proprio_est,
            "command_to_motion": spread,
            "command_to_motion_net_of_hold": stats_ms([v - h / 2 for v in c2m_vals]),
            "per_frequency": per_f,
        },
        "notes": [
            "proprio mean: phase of the reported state behind the marker, averaged over the "
            "frequencies; std: per state reading against the marker's trajectory (includes the "
            "marker's pixel noise, so an upper bound)",
            "command_to_motion: the marker's phase lag behind the published commands per "
            "frequency (transport + servo response + half a command period of hold); its std "
            "is the spread over frequencies, since a servo's lag depends on frequency",
        ],
        "frames_timed": read,
        "frames_unreadable": {
            cam: len([fr for fr in rec.frames if fr.camera == cam and fr.code is None])
            for cam in cams
        },
        "joint": cfg.joint,
        "command_hz": cfg.command_hz,
        "time_code_resolution_ms": rec.dt_code * 1e3,
    }


# --- running it ---------------------------------------------------------------------------


def build_robot(cfg: CalibrateConfig, clock):
    """The robot on its calibration scene (the MuJoCo ALOHA driver is the one that has one)."""
    from rtvla.interfaces.robot import RobotContext

    if cfg.robot.name != "mujoco_aloha":
        raise ValueError(
            f"robot.name {cfg.robot.name!r}: only mujoco_aloha has a calibration scene (a real "
            "robot needs a physical display and marker; the estimation here is the same)"
        )
    from rtvla.robots.mujoco_aloha.calibration_scene import CalibrationAlohaRobot
    from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams

    params = {"cameras": ["top", "left_wrist", "right_wrist"], **cfg.robot.params}
    p = MujocoAlohaParams.model_validate(params)
    if cfg.marker_camera not in p.cameras:
        raise ValueError(f"marker_camera {cfg.marker_camera!r} is not one of {p.cameras}")
    return CalibrationAlohaRobot(p, RobotContext(clock, cfg.seed))


def calibrate(cfg: CalibrateConfig, truth: bool = False) -> tuple[dict, Recording]:
    """Run the session in virtual time and estimate. `truth` also records the moved joint's
    true angle per tick (for validating the method; the estimate never reads it)."""
    from rtvla.clock import make_clock

    clock = make_clock("virtual")
    robot = build_robot(cfg, clock)
    names = list(robot.spec.joint_names or [])
    if cfg.joint not in names:
        raise ValueError(f"joint {cfg.joint!r} is not one of {names}")
    j = names.index(cfg.joint)
    geometry = {cam: robot.display_geometry(cam) for cam in robot.params.cameras}
    probe = None
    if truth:

        def probe(t: float) -> float:
            core = robot.core
            core.advance_to(t)
            return float(core.layout.state_from_qpos(core.qpos_at(t))[j])

    async def main() -> Recording:
        await robot.start()
        try:
            tc = robot.time_code
            return await record(robot, clock, cfg, j, geometry, tc.dt, _bits(), probe)
        finally:
            await robot.stop()

    rec = clock.run(main)
    return estimate(rec, cfg), rec


def _bits() -> int:
    from rtvla.robots.mujoco_aloha.calibration_scene import BITS

    return BITS


def truth_lag_ms(rec: Recording, cfg: CalibrateConfig) -> list[float]:
    """Per frequency, the true joint angle's phase lag behind the command (validation)."""
    cmd, tr = np.array(rec.commands), np.array(rec.truth)
    out = []
    for f, s, e in sorted(rec.segments):
        lo = s + cfg.settle_s
        sc = (cmd[:, 0] >= lo) & (cmd[:, 0] < e)
        st = (tr[:, 0] >= lo) & (tr[:, 0] < e)
        out.append(
            lag_s(fit_phasor(tr[st, 0], tr[st, 1], f), fit_phasor(cmd[sc, 0], cmd[sc, 1], f), f)
            * 1e3
        )
    return out


def write_result(result: dict, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "calibration.json"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(path)
    return path


# --- the closing table: estimates beside what was injected ---------------------------------


def injected_means(cfg: CalibrateConfig) -> dict[str, float]:
    """The configured latency chain's means (ms): what the sim injected."""
    from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams

    lat = MujocoAlohaParams.model_validate(cfg.robot.params).latency
    return {
        "camera_offset": lat.camera_offset.mean_s * 1e3,
        "camera_readout": lat.camera_readout.mean_s * 1e3,
        "proprio": lat.proprio.mean_s * 1e3,
        "command": lat.command.mean_s * 1e3,
    }


def servo_reference(cfg: CalibrateConfig) -> list[float]:
    """The joint's own response per frequency (ms): the same motion with the transport delay
    off, the true joint angle against the command (the project's servo measurement; used for
    the 'injected' column only, never by the estimate)."""
    params = dict(cfg.robot.params)
    latency = dict(params.get("latency") or {})
    latency["command"] = {"kind": "off"}
    params["latency"] = latency
    ref = cfg.model_copy(update={"robot": RobotRef(name=cfg.robot.name, params=params)})
    ref = ref.model_copy(update={"marker_camera": cfg.marker_camera})
    _, rec = calibrate(ref, truth=True)
    return truth_lag_ms(rec, ref)


def comparison(
    result: dict,
    cfg: CalibrateConfig,
    servo_off_ms: list[float] | None = None,
    joint_lag_ms: list[float] | None = None,
) -> list[dict]:
    """Rows: component, estimated mean/std, injected mean, error.

    Injected: the configured mean for the camera and feedback delays; for command-to-motion,
    the transport delay plus the joint servo's response as the project measures it in the
    same session (the simulator's joint angle against the command, `joint_lag_ms`; never
    used by the estimate). `servo_off_ms` is the servo's response with the transport delay
    off: a jittered transport shifts the servo's phase, so transport mean + servo_off is not
    the same thing, and both are shown.
    """
    inj = injected_means(cfg)
    comp = result["components"]
    rows = []
    for cam, o in comp["camera_offset"].items():
        if o:
            rows.append({"component": "camera timestamp offset " + cam, "est": o,
                         "injected": inj["camera_offset"]})  # fmt: skip
    for cam, o in comp["camera_readout"].items():
        if o:
            rows.append({"component": "image readout " + cam, "est": o,
                         "injected": inj["camera_readout"]})  # fmt: skip
    if comp["proprio"]:
        rows.append({"component": "proprioceptive feedback", "est": comp["proprio"],
                     "injected": inj["proprio"]})  # fmt: skip
    good = [p for p in comp["per_frequency"] if "error" not in p]
    for i, p in enumerate(good):
        lag = joint_lag_ms[i] if joint_lag_ms is not None and i < len(joint_lag_ms) else None
        off = servo_off_ms[i] if servo_off_ms is not None and i < len(servo_off_ms) else None
        rows.append(
            {
                "component": f"command-to-motion at {p['frequency_hz']:g} Hz",
                "est": {"mean": p["command_to_motion_ms"], "std": None},
                "injected": lag,
                "servo": None if lag is None else lag - inj["command"],
                "servo_off": off,
                "transport": None if off is None else p["command_to_motion_ms"] - off,
            }
        )
    out = []
    for r in rows:
        est, injected = r["est"], r["injected"]
        out.append(
            {
                "component": r["component"],
                "estimated_mean_ms": est["mean"],
                "estimated_std_ms": est.get("std"),
                "injected_mean_ms": injected,
                "servo_response_ms": r.get("servo"),
                "servo_response_transport_off_ms": r.get("servo_off"),
                "transport_estimate_ms": r.get("transport"),
                "error_ms": None if injected is None else est["mean"] - injected,
            }
        )
    return out


def render_table(rows: list[dict]) -> str:
    lines = [
        "| component | estimated mean ms | std ms | injected mean ms | servo response ms | "
        "servo, transport off ms | transport estimate ms | error ms |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    for r in rows:
        lines.append(
            f"| {r['component']} | {f(r['estimated_mean_ms'])} | {f(r['estimated_std_ms'])} | "
            f"{f(r['injected_mean_ms'])} | {f(r['servo_response_ms'])} | "
            f"{f(r['servo_response_transport_off_ms'])} | {f(r['transport_estimate_ms'])} | "
            f"{f(r['error_ms'])} |"
        )
    return "\n".join(lines)
