"""The MuJoCo robot's reward contacts, resets, sensor streams and delays (issue 9)."""

from __future__ import annotations

import copy
import itertools

import numpy as np

from rtvla.clock import VirtualClock
from rtvla.interfaces.robot import RobotContext
from rtvla.robots.mujoco_aloha import MujocoAlohaParams, MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.latency import LatencyChain
from rtvla.robots.mujoco_aloha.rollout import ExpertController


def robot_of(clock, seed=0, **params) -> MujocoAlohaRobot:
    params.setdefault("cameras", [])
    return MujocoAlohaRobot(MujocoAlohaParams(**params), RobotContext(clock, seed))


def test_stage_reward_reads_contacts_of_a_fresh_forward_pass():
    """gym-aloha scores the state after the step with its own contacts: every 50 Hz reward
    must equal the reward of that state's contacts computed afresh."""
    import mujoco  # here, after rtvla's MuJoCo robot chose its GL backend (MUJOCO_GL=egl)

    clock = VirtualClock()
    robot = robot_of(clock, conditions=["medium_red"], latency=LatencyChain.all_off())
    expert = ExpertController(robot, jitter=False)
    checked, differ, rewards = 0, 0, []

    async def episode():
        nonlocal checked, differ
        await robot.reset(0, 11)
        expert.start_episode()
        timer = clock.timer()
        t0 = clock.now()
        for k in range(int(7.0 * 50)):
            await timer.wait_until(t0 + k / 50)
            obs = await robot.observe()  # physics now at t0 + k / 50: just scored
            core = robot.core
            if k and core.steps % core.reward_every == 0:
                fresh = copy.copy(core.data)
                mujoco.mj_forward(core.model, fresh)
                want = core.reward_fn(fresh)
                checked += 1
                differ += core.progress.reward != want
                rewards.append(want)
            robot.command(expert(clock.now() - t0, obs), clock.now())
        timer.close()
        await robot.stop()

    clock.run(episode)
    assert checked > 300 and max(rewards) == 4  # the episode reached every stage
    assert differ == 0, f"{differ} of {checked} rewards read stale contacts"


async def publish(robot, clock, hz: float, seconds: float, observe_hz: float = 0.0) -> list:
    """Publish the start pose at `hz` (and observe at `observe_hz`) for `seconds`."""
    from rtvla.robots.mujoco_aloha.scene import START_ACTION

    await robot.reset(0, 3)
    t0 = clock.now()
    timer = clock.timer()
    observations = []
    ticks = sorted(
        {("c", round(k / hz, 9)) for k in range(int(seconds * hz))}
        | {("o", round(k / observe_hz, 9)) for k in range(int(seconds * observe_hz))},
        key=lambda x: (x[1], x[0]),
    )
    for kind, t in ticks:
        await timer.wait_until(t0 + t)
        if kind == "o":
            observations.append(await robot.observe())
        else:
            robot.command(START_ACTION, clock.now())
    await timer.wait_until(t0 + seconds + 0.2)
    robot.episode_status()  # the lazy physics takes the last commands
    timer.close()
    return observations


def command_delays_ms(robot, hz: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """(link delay, delay until the actuators took it) per command, ms."""
    publish_times = robot.core.t0 + np.arange(int(seconds * hz)) / hz
    eff, at = (np.array(x) for x in zip(*robot.core.applied, strict=True))
    return (eff - publish_times) * 1000, (at - publish_times) * 1000


def test_state_stream_is_in_order_and_keeps_its_delay():
    clock = VirtualClock()
    robot = robot_of(clock, 4)  # the report's latency chain
    obs = clock.run(lambda: publish(robot, clock, 50, 8.0, observe_hz=100))
    true = np.array([o.true_times["state"] for o in obs])
    assert (np.diff(true) >= 0).all(), f"{(np.diff(true) < 0).mean():.1%} states went back"
    age = np.array([o.stamp for o in obs]) - true
    assert abs(age.mean() * 1000 - 26.4) < 1.5 and abs(age.std() * 1000 - 6.2) < 1.5
    assert np.abs(np.diff(age)).max() < 0.01  # a process, not independent draws


def test_a_fixed_command_delay_is_exact_in_the_mean():
    chain = LatencyChain.all_off()
    chain.command = LatencyChain().command.model_copy(update={"kind": "fixed", "std_ms": 0.0})
    clock = VirtualClock()
    robot = robot_of(clock, 0, latency=chain)
    clock.run(lambda: publish(robot, clock, 50, 6.0))
    link, taken = command_delays_ms(robot, 50, 6.0)
    np.testing.assert_allclose(link, 15.3, atol=1e-6)
    assert abs(taken.mean() - 15.3) < 0.01, taken.mean()  # not the nearest boundary's 16.0
    assert set(np.round(taken, 6)) == {14.0, 16.0}


def test_the_command_delay_does_not_depend_on_the_publish_rate():
    means = {}
    for hz in (50, 200, 500):
        clock = VirtualClock()
        robot = robot_of(clock, 2, latency=LatencyChain())
        clock.run(lambda robot=robot, clock=clock, hz=hz: publish(robot, clock, hz, 6.0))
        link, taken = command_delays_ms(robot, hz, 6.0)
        assert (np.diff(link / 1000 + np.arange(len(link)) / hz) >= -1e-12).all()  # in order
        means[hz] = (link.mean(), link.std(), taken.mean())
    links = [m[0] for m in means.values()]
    assert max(links) - min(links) < 0.3, means  # was 15.3 / 16.7 / 18.7 ms
    assert all(abs(m[0] - 15.3) < 1.5 and abs(m[1] - 5.4) < 1.5 for m in means.values()), means
    assert all(abs(m[2] - m[0]) < 0.3 for m in means.values()), means


def test_real_clock_condition_change_neither_blocks_the_loop_nor_loses_episode_time():
    """A reset to another condition used to restart the render subprocess on the event loop
    after t0 was set: episodes began 0.6-0.7 s late with stale first inputs."""
    import asyncio
    import time

    from rtvla.clock import RealClock

    clock = RealClock(use_uvloop=False)
    robot = robot_of(
        clock,
        cameras=["top"],
        width=64,
        height=48,
        conditions=["small_purple", "large_pink"],
        latency=LatencyChain.all_off(),
    )

    async def main():
        await robot.start()
        await robot.reset(0, 0)
        await asyncio.sleep(0.3)
        gaps, done = [], False

        async def ticker():
            last = time.monotonic()
            while not done:
                await asyncio.sleep(0.005)
                now = time.monotonic()
                gaps.append(now - last)
                last = now

        task = asyncio.ensure_future(ticker())
        await asyncio.sleep(0.05)
        await robot.reset(1, 1)
        first = await robot.observe()
        episode_time = clock.now() - robot.core.t0
        await asyncio.sleep(0.05)
        done = True
        await task
        await robot.stop()
        return gaps, first, episode_time

    gaps, first, episode_time = asyncio.run(main())
    assert robot.condition == "large_pink"
    assert max(gaps) < 0.3, f"the loop stalled {max(gaps):.3f} s during the reset"
    assert episode_time < 0.35, episode_time  # t0 set when ready (was 0.6-0.7 s late)
    assert first.stamp - first.true_times["state"] < 0.05
    assert "top" in first.images


def test_real_clock_images_are_received_when_they_were_available():
    """A frame rendered after its due receipt time is received when it was rendered: no
    observation before that time could have had it."""
    import asyncio

    from rtvla.clock import RealClock

    clock = RealClock(use_uvloop=False)
    robot = robot_of(clock, cameras=["top"], width=320, height=240, fps=60.0)

    async def main():
        await robot.start()
        await robot.reset(0, 0)
        obs = []
        for _ in range(300):
            await asyncio.sleep(0.003)
            before = clock.now()  # the frame may arrive while observe() runs: bound by after
            obs.append((before, await robot.observe(), clock.now()))
        await robot.stop()
        return obs

    obs = [(t, o, after) for t, o, after in asyncio.run(main()) if "top" in o.images]
    late = robot.describe()["render_late"]
    assert late > 0  # rendering fell behind the frame times: the case this is about
    inconsistent = 0
    for (t_prev, prev, _), (_, o, after) in itertools.pairwise(obs):
        new_frame = o.true_times.get("top") != prev.true_times.get("top")
        if new_frame and o.sensor_stamps["top.received"] <= t_prev:
            inconsistent += 1  # "received" before an observation that did not get it
        assert o.sensor_stamps["top.received"] <= after + 1e-9
    assert inconsistent == 0, f"{inconsistent} frames dated before they were available"
    counters = {}
    robot.ctx.count = lambda name, n=1: counters.__setitem__(name, counters.get(name, 0) + n)
    robot._report()
    assert counters["robot_render_late"] == late and "robot_physics_lag_max_us" in counters
