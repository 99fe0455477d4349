"""The observation stamp rule and the safe hold command of the robot drivers (issue 8)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rtvla.clock import VirtualClock
from rtvla.interfaces.base import ParamsError, validate_params
from rtvla.interfaces.robot import RobotContext
from rtvla.robots.kinematic import KinematicParams, KinematicRobot
from rtvla.robots.mujoco_aloha import MujocoAlohaParams, MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.scene import START_ACTION


def mujoco(clock, **params) -> MujocoAlohaRobot:
    params.setdefault("cameras", ["top"])
    params.setdefault("width", 32)
    params.setdefault("height", 32)
    return MujocoAlohaRobot(MujocoAlohaParams(**params), RobotContext(clock, 0))


def observe_after(robot, clock, seconds: float):
    async def go():
        await robot.reset(0, 1)
        await clock.sleep_until(clock.now() + seconds)
        obs = await robot.observe()
        await robot.stop()
        return obs

    return clock.run(go)


def calibration(tmp_path, **offsets) -> str:
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"offsets_ms": offsets}))
    return str(path)


def test_mujoco_stamp_rules(tmp_path):
    """With the report's latency chain: `received`/`state` date the inputs at the receipt of
    the state; oldest_sensor at the camera's stamp; corrected at about the true acquisition
    of the oldest input."""
    stamps = {}
    for rule in ("received", "state", "oldest_sensor", "corrected"):
        clock = VirtualClock()
        extra = {"calibration": calibration(tmp_path, state=26.4, top=17.7)}
        robot = mujoco(clock, stamp=rule, privileged=True, **(extra if rule == "corrected" else {}))
        assert robot.spec.stamp_rule == rule
        obs = observe_after(robot, clock, 1.0)
        stamps[rule] = obs
        assert obs.extras["episode_time"][0] == pytest.approx(obs.stamp - robot.core.t0)
    now = stamps["received"].sensor_stamps["state"]
    assert stamps["received"].stamp == now and stamps["state"].stamp == now
    o = stamps["oldest_sensor"]
    assert o.stamp == min(o.sensor_stamps["state"], o.sensor_stamps["top"]) < now - 0.03
    c = stamps["corrected"]
    oldest_true = min(c.true_times.values())
    assert abs(c.stamp - oldest_true) < 0.01, (c.stamp, c.true_times)
    assert MujocoAlohaParams().stamp == "oldest_sensor"


def test_corrected_needs_a_calibration_covering_every_sensor(tmp_path):
    with pytest.raises(ParamsError, match="needs calibration"):
        validate_params(MujocoAlohaRobot, {"stamp": "corrected"}, "robot.params")
    with pytest.raises(ValueError, match=r"lacks the sensors \['top'\]"):
        mujoco(VirtualClock(), stamp="corrected", calibration=calibration(tmp_path, state=26.4))
    bad = tmp_path / "bad.json"
    bad.write_text('{"offsets": {}}')
    with pytest.raises(ValueError, match="offsets_ms"):
        mujoco(VirtualClock(), stamp="corrected", calibration=str(bad))


def kinematic(clock, **params) -> KinematicRobot:
    params.setdefault("feedback_delay", {"kind": "fixed", "mean_ms": 40.0})
    return KinematicRobot(KinematicParams(**params), RobotContext(clock, 0))


def test_kinematic_stamp_rules(tmp_path):
    got = {}
    for rule in ("received", "state", "oldest_sensor", "corrected", "true"):
        clock = VirtualClock()
        extra = {"calibration": calibration(tmp_path, state=10.0)} if rule == "corrected" else {}
        robot = kinematic(clock, stamp=rule, **extra)
        assert robot.spec.stamp_rule == ("state" if rule == "true" else rule)
        got[rule] = observe_after(robot, clock, 0.5)
    now, true = 0.5, 0.5 - 0.04
    assert got["received"].stamp == pytest.approx(now)
    for rule in ("state", "oldest_sensor", "true"):
        assert got[rule].stamp == pytest.approx(true)
    assert got["corrected"].stamp == pytest.approx(true - 0.01)
    assert got["state"].sensor_stamps == {"state": pytest.approx(true), "state.received": now}


def test_safe_hold_command_is_the_setpoint_in_force():
    clock = VirtualClock()
    robot = mujoco(clock, cameras=[])
    target = START_ACTION.copy()
    target[0] += 0.2
    target[1] = -9.0  # beyond the shoulder's limit: the hold is the clamped setpoint

    async def go():
        await robot.reset(0, 1)
        hold0 = robot.safe_hold_command()
        robot.command(target, clock.now())
        hold1 = robot.safe_hold_command()
        hold1[0] = 99.0  # a copy: the caller cannot change the driver's setpoint
        await clock.sleep_until(clock.now() + 0.5)
        hold2 = robot.safe_hold_command()
        await robot.reset(1, 2)
        return hold0, hold2, robot.safe_hold_command()

    hold0, hold2, hold3 = clock.run(go)
    np.testing.assert_array_equal(hold0, START_ACTION)
    expect = np.clip(target, robot.core.layout.joint_low, robot.core.layout.joint_high)
    np.testing.assert_array_equal(hold2, expect)
    np.testing.assert_array_equal(hold3, START_ACTION)  # a new episode starts from the start pose

    clock = VirtualClock()
    kin = kinematic(clock, initial=[0.1] * 14, limit=1.0)

    async def go_kin():
        first = kin.safe_hold_command()
        kin.command(np.full(14, 3.0), clock.now())
        pending = kin.safe_hold_command()
        await clock.sleep_until(clock.now() + 0.5)
        kin.state_at(clock.now())
        return first, pending, kin.safe_hold_command()

    first, pending, later = clock.run(go_kin)
    np.testing.assert_array_equal(first, np.full(14, 0.1))
    np.testing.assert_array_equal(pending, np.full(14, 1.0))
    np.testing.assert_array_equal(later, np.full(14, 1.0))
