"""The MuJoCo ALOHA driver: determinism, latency chain, command delay, clamps, cameras, clocks."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from rtvla.clock import RealClock, VirtualClock
from rtvla.interfaces.base import ParamsError, validate_params
from rtvla.interfaces.robot import RobotContext
from rtvla.robots.delays import fixed, normal, off
from rtvla.robots.mujoco_aloha import MujocoAlohaParams, MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.latency import LatencyChain
from rtvla.robots.mujoco_aloha.scene import START_ACTION, assets_dir
from rtvla.robots.mujoco_aloha.tasks import TASKS


def make(clock, seed: int = 0, **params) -> tuple[MujocoAlohaRobot, dict]:
    counts: dict[str, int] = {}

    def count(name: str, n: int = 1) -> None:
        counts[name] = counts.get(name, 0) + n

    params.setdefault("cameras", [])
    robot = MujocoAlohaRobot(MujocoAlohaParams(**params), RobotContext(clock, seed, count))
    return robot, counts


def wave(t: float) -> np.ndarray:
    """A smooth command that moves every joint (and the grippers)."""
    a = START_ACTION.copy()
    a[[0, 7]] += 0.3 * np.sin(2 * np.pi * 0.5 * t)
    a[[1, 8]] += 0.2 * np.sin(2 * np.pi * 0.7 * t)
    a[[6, 13]] = 0.5 + 0.5 * np.sin(2 * np.pi * 0.3 * t)
    return a


async def drive(robot, clock, seconds: float, hz: float = 50.0, obs_every: int = 2) -> list:
    """Publish `wave` at `hz` and observe every `obs_every` ticks; returns the observations."""
    await robot.reset(0, 7)
    timer = clock.timer()
    t0 = clock.now()
    observations = []
    try:
        for k in range(int(seconds * hz)):
            await timer.wait_until(t0 + k / hz)
            if k % obs_every == 0:
                observations.append(await robot.observe())
            robot.command(wave(clock.now() - t0), clock.now())
    finally:
        timer.close()
        await robot.stop()
    return observations


def run_virtual(seed: int = 0, seconds: float = 2.0, **params) -> tuple[list, MujocoAlohaRobot]:
    clock = VirtualClock()
    robot, _ = make(clock, seed, **params)
    obs = clock.run(lambda: drive(robot, clock, seconds))
    return obs, robot


def test_assets_come_from_gym_aloha_package():
    path = assets_dir()
    assert (path / "bimanual_viperx_transfer_cube.xml").is_file()
    assert "gym_aloha" in str(path)


def test_same_seed_same_trajectory_and_different_seed_differs():
    a, _ = run_virtual(seed=3)
    b, _ = run_virtual(seed=3)
    c, _ = run_virtual(seed=4)
    sa = np.stack([o.state for o in a])
    sb = np.stack([o.state for o in b])
    sc = np.stack([o.state for o in c])
    np.testing.assert_array_equal(sa, sb)
    assert [o.true_times for o in a] == [o.true_times for o in b]
    assert not np.array_equal(sa, sc)  # the latency chain draws differ with the run seed
    assert np.abs(sa[-1] - sa[0]).max() > 0.05  # the robot really moved
    # Images too: rendering is a pure function of the recorded joint configuration.
    ia, _ = run_virtual(seed=3, seconds=0.5, cameras=["top"], width=32, height=32)
    ib, _ = run_virtual(seed=3, seconds=0.5, cameras=["top"], width=32, height=32)
    np.testing.assert_array_equal(ia[-1].images["top"], ib[-1].images["top"])


def test_latency_components_match_their_configuration():
    chain = LatencyChain(
        camera_offset=normal(17.7, 1.8),
        camera_readout=normal(32.8, 3.3),
        proprio=normal(26.4, 6.2),
        command=normal(15.3, 5.4),
    )
    clock = VirtualClock()
    robot, _ = make(clock, 1, cameras=["top"], width=32, height=32, latency=chain)
    observations = clock.run(lambda: drive(robot, clock, 12.0, obs_every=1))
    proprio = [o.sensor_stamps["state"] - o.true_times["state"] for o in observations]
    frames = {}
    for o in observations:
        frames[o.true_times["top"]] = (o.sensor_stamps["top"], o.sensor_stamps["top.received"])
    offset = [s - t for t, (s, _) in frames.items()]
    readout = [r - s for s, r in frames.values()]
    # Command-to-motion: when the sim's actuators took each command, minus its publication.
    publish = [k / 50.0 for k in range(600)]
    applied = [at for _, at in robot.core.applied]
    assert len(applied) >= len(publish) - 2  # the last ones may not have reached the sim yet
    command = np.array(applied) - (np.array(publish[: len(applied)]) + robot.core.t0)
    assert len(frames) > 300 and len(proprio) == 600
    for values, spec in (
        (offset, chain.camera_offset),
        (readout, chain.camera_readout),
        (proprio, chain.proprio),
        (command, chain.command),
    ):
        values = np.asarray(values) * 1000.0
        assert abs(values.mean() - spec.mean_ms) < 1.0, (spec, values.mean())
        assert abs(values.std() - spec.std_ms) < 1.5, (spec, values.std())
    # Frames are received in order, after their stamp, on a ~30 fps acquisition grid.
    acq = np.array(sorted(frames))
    assert np.allclose(np.diff(acq).mean(), 1 / 30, atol=1e-3)


@pytest.mark.parametrize("delay_ms", [0.0, 15.3, 40.0])
def test_command_takes_effect_after_the_configured_delay(delay_ms):
    chain = LatencyChain.all_off()
    chain.command = fixed(delay_ms) if delay_ms else off()
    clock = VirtualClock()
    robot, _ = make(clock, 0, latency=chain)
    t_cmd = 0.5
    target = START_ACTION.copy()
    target[0] += 0.3  # left waist

    async def main():
        await robot.reset(0, 0)
        await clock.sleep_until(t_cmd)
        robot.command(START_ACTION, clock.now() - 0.02)  # steady before
        robot.command(target, clock.now())
        await clock.sleep_until(t_cmd + 0.3)
        robot.episode_status()  # advances the lazy physics

    clock.run(main)
    core = robot.core
    waist = core.layout.arm_qpos[0]
    n_cmd = core.step_of(t_cmd)
    _, at = core.applied[-1]
    # stochastic rounding: one of the two step boundaries around the effective time
    assert abs(at - (t_cmd + delay_ms / 1000.0)) < core.dt + 1e-9
    n_eff = core.step_of(at)
    before = [core.qpos_at_step(n)[waist] for n in range(n_cmd - 5, n_eff + 1)]
    after = core.qpos_at_step(n_eff + 15)[waist]
    assert np.ptp(before) < 1e-4  # nothing moves until the command reaches the actuators
    assert after - before[-1] > 0.01  # then it does


def test_commands_outside_limits_are_clamped_and_counted():
    clock = VirtualClock()
    robot, counts = make(clock)
    bad = START_ACTION.copy()
    bad[6] = 1.7  # gripper above fully open
    bad[1] = -5.0  # shoulder below its limit
    robot.command(bad, 0.0)
    assert counts == {"command_clamps": 2}
    assert robot.clamped == 2
    _, _, action = robot.core._pending[-1]
    assert action[6] == 1.0 and action[1] == pytest.approx(robot.core.layout.joint_low[1])
    with pytest.raises(ValueError, match="shape"):
        robot.command(np.zeros(13), 0.0)
    with pytest.raises(ValueError, match="finite"):
        robot.command(np.full(14, np.nan), 0.0)


def test_cameras_render_the_scene_and_state_only_has_none():
    obs, _ = run_virtual(seconds=0.5, cameras=["top", "left_wrist", "right_wrist"])
    last = obs[-1]
    assert set(last.images) == {"top", "left_wrist", "right_wrist"}
    for img in last.images.values():
        assert img.shape == (224, 224, 3) and img.dtype == np.uint8
        assert img.std() > 5  # not a blank frame
    assert not np.array_equal(last.images["top"], last.images["left_wrist"])
    # Every observation has images (frames from before the episode cover the start).
    assert all(len(o.images) == 3 for o in obs)
    assert last.sensor_stamps["top.received"] <= last.sensor_stamps["state"]  # received by now
    cams = ("top", "left_wrist", "right_wrist")
    assert last.stamp == min(last.sensor_stamps[c] for c in cams)  # oldest_sensor
    state_only, _ = run_virtual(seconds=0.2)
    assert state_only[-1].images == {}


def test_conditions_change_the_object_and_the_prompt():
    clock = VirtualClock()
    robot, _ = make(clock, privileged=True)

    async def main():
        prompts = [await robot.reset(i, i) for i in range(3)]
        obs = await robot.observe()
        return prompts, obs

    prompts, obs = clock.run(main)
    assert len(set(prompts)) == 3 and "small purple" in prompts[0]
    sizes = {
        c: m.geom("red_box").size[0] for c, (core, _) in robot._models.items() for m in [core.model]
    }
    assert sizes == {"small_purple": 0.015, "large_pink": 0.024, "medium_red": 0.02}
    assert obs.extras["object_init"].shape == (1, 7)
    lo, hi = 0.0, 0.2
    assert lo <= obs.extras["object_init"][0, 0] <= hi


def test_bad_params_are_clear_errors():
    with pytest.raises(ParamsError, match="no condition 'huge'"):
        validate_params(MujocoAlohaRobot, {"conditions": ["huge"]}, "robot.params")
    with pytest.raises(ParamsError, match=r"robot\.params\.task"):
        validate_params(MujocoAlohaRobot, {"task": "folding"}, "robot.params")
    with pytest.raises(ValueError, match="no camera 'front'"):
        make(VirtualClock(), cameras=["front"])
    with pytest.raises(ValueError, match="nondeterministic"):
        make(VirtualClock(), physics="thread")
    assert set(TASKS) == {"transfer_cube", "insertion"}


def test_real_clock_physics_tracks_wall_time_off_the_loop():
    clock = RealClock(use_uvloop=False)
    robot, _ = make(clock, 0, cameras=["top"], width=64, height=64)

    async def main():
        await robot.start()
        await robot.reset(0, 0)
        t0 = time.monotonic()
        gaps, lags = [], []
        last = time.monotonic()
        while time.monotonic() - t0 < 1.5:
            await asyncio.sleep(0.005)
            now = time.monotonic()
            gaps.append(now - last)
            last = now
            obs = await robot.observe()
            robot.command(START_ACTION, clock.now())
            lags.append(clock.now() - robot.core.time)
        first_sim_s = robot.core.steps * robot.core.dt
        # Another condition (another model): physics moves over, images keep coming.
        await robot.reset(1, 1)
        t1 = time.monotonic()
        while time.monotonic() - t1 < 0.5:
            await asyncio.sleep(0.01)
            after = await robot.observe()
        assert robot.condition == "large_pink" and "top" in after.images
        assert robot.core.episode_time > 0.3
        await robot.stop()
        return gaps, lags, obs, first_sim_s

    gaps, lags, obs, first_sim_s = asyncio.run(main())
    assert first_sim_s > 1.3  # physics kept up with 1.5 s of wall time
    assert np.median(lags) < 0.01
    assert np.median(gaps) < 0.012  # the loop was never starved by physics or rendering
    assert "top" in obs.images
    lag = robot.describe()["physics_lag"]
    assert lag["p50_ms"] is not None and lag["p50_ms"] < 10


def test_render_subprocess_draws_the_same_image_as_inline():
    from rtvla.robots.mujoco_aloha.render_worker import ProcessRenderer, SceneKey
    from rtvla.robots.mujoco_aloha.renderer import FrameRenderer

    robot, _ = make(VirtualClock(), cameras=["top"], width=64, height=48)
    model, qpos = robot.core.model, robot.core.data.qpos.copy()
    qpos[0] += 0.4  # not the start pose
    inline = FrameRenderer(model, 64, 48)
    remote = ProcessRenderer(SceneKey("transfer_cube", robot.condition), 64, 48)
    try:
        for cam in ("top", "left_wrist"):
            np.testing.assert_array_equal(inline.render(qpos, cam), remote.render(qpos, cam))
    finally:
        inline.close()
        remote.close()
    assert not remote.proc.is_alive()


def test_render_ahead_pool_gives_the_same_observations():
    kw = {"seconds": 0.4, "cameras": ["top", "right_wrist"], "width": 32, "height": 32}
    inline, _ = run_virtual(seed=2, **kw)
    pooled, robot = run_virtual(seed=2, render_processes=2, **kw)
    assert len(inline) == len(pooled)
    for a, b in zip(inline, pooled, strict=True):
        assert a.sensor_stamps == b.sensor_stamps
        for cam in ("top", "right_wrist"):
            np.testing.assert_array_equal(a.images[cam], b.images[cam])
    assert robot.cams._pool == []  # stop() shut the pool down
