"""The runtime core's contract: truthful trace, no invented commands, validated replies, atomic
merges, run-wide ids, failures that stop an episode, and the planning context strategies see."""

from __future__ import annotations

import numpy as np
import pytest

from rtvla.clock.virtual import VirtualClock
from rtvla.config.loading import validate
from rtvla.core.buffer import ActionBuffer, StaleTickError
from rtvla.core.history import PublishedHistory
from rtvla.core.resample import grid_positions, resample
from rtvla.core.types import Contribution, PublishedAction, RequestPlan
from rtvla.interfaces.strategy import Strategy
from rtvla.runtime.agent import Agent
from rtvla.runtime.inference import RejectedReply, validate_actions
from rtvla.trace.check import check_run
from tests.helpers import BASE, bare_publisher, run_agent, trace

# --- no invented commands ------------------------------------------------------------------


class Robot:
    def __init__(self, safe=None) -> None:
        self.safe = safe
        self.sent: list[np.ndarray] = []

    def command(self, value, t) -> None:
        self.sent.append(np.asarray(value).copy())

    def safe_hold_command(self):
        return self.safe


def _publisher(robot, buffer, until=0.2):
    clock = VirtualClock()
    pub = bare_publisher(clock, buffer, robot)
    clock.run(lambda: pub.run(until=until))
    return pub, pub.stats


def test_nothing_is_published_before_the_first_command_without_a_safe_hold():
    robot = Robot(safe=None)
    _, stats = _publisher(robot, ActionBuffer(2))
    assert robot.sent == []  # never zeros, never the observed state
    assert stats.no_command_ticks == 10 and stats.ticks_published == 0


def test_the_driver_safe_hold_goes_out_before_the_first_command_then_holds_repeat_last():
    buffer = ActionBuffer(2)
    buffer.put(3, np.array([0.5, -0.5]), (Contribution(0, 0, 1.0),))
    robot = Robot(safe=np.array([0.1, 0.2]))
    _, stats = _publisher(robot, buffer)
    sent = np.array(robot.sent)
    np.testing.assert_array_equal(sent[:3], [[0.1, 0.2]] * 3)  # safe hold, ticks 0-2
    np.testing.assert_array_equal(sent[3:], [[0.5, -0.5]] * 7)  # tick 3, then held
    assert stats.holds == 9 and stats.no_command_ticks == 0


# --- validation and atomic merges -----------------------------------------------------------


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        (np.full((4, 2), np.nan), "non-finite"),
        (np.zeros((3, 2)), r"shape \(3, 2\)"),
        (np.zeros((4, 3)), r"shape \(4, 3\)"),
        (np.array([["a", "b"]] * 4), "dtype"),
        ([[0.0, 1.0], [0.0]], "not an array|dtype"),
    ],
)
def test_replies_are_validated(actions, match):
    with pytest.raises(RejectedReply, match=match):
        validate_actions(actions, 4, 2)


def test_staged_writes_commit_atomically_or_not_at_all():
    buffer = ActionBuffer(2)
    buffer.put(5, np.ones(2), (Contribution(0, 0, 1.0),))
    buffer.take(4)  # tick 4 published
    staged = buffer.stage()
    staged.clear_from(5)
    staged.put(6, np.full(2, 2.0), (Contribution(1, 1, 1.0),))
    assert staged.get(5) is None and buffer.get(5) is not None  # reads see the staged state
    staged.writes[7] = staged.writes[6].__class__(7, np.full(2, np.nan), ())  # a bad write
    with pytest.raises(ValueError, match="non-finite"):
        buffer.commit(staged)
    assert buffer.ticks() == [5]  # nothing applied
    with pytest.raises(StaleTickError):
        buffer.stage().put(4, np.ones(2), ())


def _bad_replies(monkeypatch, bad_calls: dict[int, np.ndarray]):
    from rtvla.policies.scripted import ScriptedPolicy

    original = ScriptedPolicy.infer
    calls = {"n": 0}

    def infer(self, request):
        calls["n"] += 1
        reply = original(self, request)
        bad = bad_calls.get(calls["n"])
        if bad is None:
            return reply
        return type(reply)(actions=bad, timing=reply.timing)

    monkeypatch.setattr(ScriptedPolicy, "infer", infer)


def test_rejected_chunks_never_reach_the_robot_and_inference_goes_on(tmp_path, monkeypatch):
    _bad_replies(monkeypatch, {3: np.full((25, 6), np.nan), 5: np.zeros((24, 6))})
    result = run_agent(tmp_path, duration_s=3.0)
    t = trace(tmp_path)
    assert result.stop_reason == "duration"
    assert result.summary["chunks_rejected"] == 2
    rejected = [e for e in t["events"] if e["event"] == "chunk_rejected"]
    assert len(rejected) == 2 and "non-finite" in rejected[0]["reason"]
    assert "shape (24, 6)" in rejected[1]["reason"]
    assert all(np.isfinite(a["value"]).all() for a in t["actions"])
    assert sum(1 for r in t["requests"] if r.get("rejected")) == 2
    assert check_run(tmp_path) == []


def test_a_strategy_that_raises_in_merge_leaves_the_buffer_as_it_was(tmp_path, monkeypatch):
    from rtvla_methods.strategies.naive_async import NaiveAsyncStrategy

    original = NaiveAsyncStrategy.merge
    calls = {"n": 0}

    def merge(self, chunk, staged):
        calls["n"] += 1
        original(self, chunk, staged)
        if calls["n"] == 4:
            raise RuntimeError("strategy bug after staging")

    monkeypatch.setattr(NaiveAsyncStrategy, "merge", merge)
    run_agent(tmp_path, duration_s=2.0)
    t = trace(tmp_path)
    failed = [c for c in t["chunks"] if all(k is None for k in c["ticks"])]
    assert len(failed) == 1
    assert not any(p["chunk"] == failed[0]["chunk"] for a in t["actions"] for p in a["provenance"])
    assert check_run(tmp_path) == []


# --- failures, expired chunks, missing inputs -----------------------------------------------


def test_consecutive_backend_failures_stop_the_episode_with_a_reason(tmp_path, monkeypatch):
    from rtvla.policies.scripted import ScriptedPolicy

    def broken(self, request):
        raise ConnectionError("policy server unreachable")

    monkeypatch.setattr(ScriptedPolicy, "infer", broken)
    result = run_agent(
        tmp_path,
        duration_s=10.0,
        inference={"max_consecutive_failures": 3, "error_backoff_s": 0.1},
    )
    t = trace(tmp_path)
    assert len(t["requests"]) == 3
    assert all("unreachable" in r["error"] and r["chunk"] is None for r in t["requests"])
    stopped = [e for e in t["events"] if e["event"] == "episode_stopped"]
    assert stopped and stopped[0]["reason"] == "inference_failed"
    assert result.summary["clock_time_s"] < 1.0  # stopped, not retried for the whole run


def test_a_chunk_entirely_past_its_horizon_is_an_event_and_not_a_delay_sample(tmp_path):
    # 25-tick chunks (0.5 s) with a one-off 1 s model time: the second chunk is useless.
    from rtvla.runtime.model_latency import ModelLatency

    original = ModelLatency.seconds
    calls = {"n": 0}

    def seconds(self, measured):
        calls["n"] += 1
        return 1.0 if calls["n"] == 2 else original(self, measured)

    ModelLatency.seconds = seconds
    try:
        run_agent(tmp_path, duration_s=3.0, delay={"statistic": "max"})
    finally:
        ModelLatency.seconds = original
    t = trace(tmp_path)
    expired = [e for e in t["events"] if e["event"] == "chunk_expired"]
    assert len(expired) == 1
    later = [r for r in t["requests"] if r["request"] > 2 and r.get("delay_estimated") is not None]
    assert max(r["delay_estimated"] for r in later) < 25  # the 1 s round trip is not remembered
    assert check_run(tmp_path) == []


def test_the_loop_waits_for_an_observation_with_every_required_input(tmp_path, monkeypatch):
    from rtvla.policies.scripted import ScriptedPolicy
    from rtvla.robots.kinematic import KinematicRobot

    monkeypatch.setattr(
        ScriptedPolicy, "required_inputs", property(lambda self: frozenset({"image:top"}))
    )
    original = KinematicRobot.observe

    async def observe(self):
        obs = await original(self)
        if self.ctx.clock.now() < 0.5:
            return obs
        from dataclasses import replace

        return replace(obs, images={"top": np.zeros((4, 4, 3), np.uint8)})

    monkeypatch.setattr(KinematicRobot, "observe", observe)
    run_agent(tmp_path, duration_s=2.0)
    t = trace(tmp_path)
    seen = {o["seq"]: o for o in t["observations"]}
    assert t["requests"] and all(seen[r["obs_seq"]]["images"] for r in t["requests"])
    assert t["requests"][0]["obs_stamp"] >= 0.5 - 0.1


def test_a_missing_input_stops_the_episode_naming_it(tmp_path, monkeypatch):
    from rtvla.policies.scripted import ScriptedPolicy

    monkeypatch.setattr(
        ScriptedPolicy, "required_inputs", property(lambda self: frozenset({"image:top"}))
    )
    run_agent(tmp_path, duration_s=5.0, inference={"input_wait_s": 0.5})
    stopped = [e for e in trace(tmp_path)["events"] if e["event"] == "episode_stopped"]
    assert stopped[0]["reason"] == "missing_inputs" and "image:top" in stopped[0]["detail"]


# --- the planning context -------------------------------------------------------------------


class PrefixReader(Strategy):
    """Naive async that, at every plan, checks what it can read of the published prefix."""

    seen: list[dict] = []

    def plan(self, ctx):
        published = ctx.history.between(ctx.start_tick, ctx.now_tick)
        prefix, valid = ctx.committed_prefix()
        n = ctx.now_tick - ctx.start_tick
        PrefixReader.seen.append(
            {
                "k0": ctx.start_tick,
                "now_tick": ctx.now_tick,
                "published": [(a.tick, a.value.tolist()) for a in published],
                "prefix": prefix[: max(n, 0)].tolist(),
                "valid": valid[: max(n, 0)].tolist(),
                "age": ctx.obs_age_s,
                "delay": ctx.delay,
                "rtt": ctx.latency.expected_roundtrip_s,
            }
        )
        return RequestPlan(delay=ctx.delay, horizon=self.ctx.horizon - ctx.delay)

    def merge(self, chunk, staged):
        staged.clear_from(chunk.ready_tick)
        for j in range(chunk.ready_tick - chunk.start_tick, chunk.horizon):
            staged.put(
                chunk.predicted_tick(j), chunk.actions[j], (Contribution(chunk.chunk_id, j, 1.0),)
            )


def test_a_strategy_reads_the_published_prefix_and_the_planning_context(tmp_path, monkeypatch):
    import rtvla.runtime.agent as agent_module

    PrefixReader.seen = []
    monkeypatch.setattr(agent_module, "build_strategy", lambda n, p, ctx: PrefixReader(None, ctx))
    run_agent(tmp_path, duration_s=2.0)
    published = {a["tick"]: a["value"] for a in trace(tmp_path)["actions"]}
    with_prefix = [s for s in PrefixReader.seen if s["published"]]
    assert len(with_prefix) >= 5
    for s in with_prefix:
        # [k0, now) is already out: readable, and it is the start of the committed prefix
        assert [k for k, _ in s["published"]] == list(range(s["k0"], s["now_tick"]))
        for (k, value), row, ok in zip(s["published"], s["prefix"], s["valid"], strict=True):
            assert ok and value == published[k] == pytest.approx(row)
        assert s["age"] > 0 and s["rtt"] > 0.04  # ~60 ms model latency + feedback delay
        assert s["delay"] >= s["now_tick"] - s["k0"]  # d counts the observation's age


def test_the_age_aware_delay_estimate_rarely_underestimates(tmp_path):
    run_agent(tmp_path, duration_s=8.0, delay={"statistic": "max", "window": 10})
    rows = [r for r in trace(tmp_path)["requests"] if r.get("chunk") is not None]
    under = sum(r["delay_realized"] > r["delay_estimated"] for r in rows)
    assert len(rows) > 50
    assert under <= len(rows) // 20, (under, len(rows))


# --- ids, placement, resampling ---------------------------------------------------------------


def test_resampling_keeps_motion_speed_and_is_the_identity_at_equal_periods():
    chunk = np.stack([np.arange(5.0), np.arange(5.0) ** 2, [1, 1, 0, 0, 0]], axis=1)
    same, u = resample(chunk, 0.02, 0.02, gripper_dims=[2])
    np.testing.assert_array_equal(same, chunk)
    fine, u = resample(chunk, 0.02, 0.01, gripper_dims=[2])
    assert len(fine) == 10 and u.tolist() == [0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4, 4.5]
    np.testing.assert_allclose(fine[:9, 0], u[:9])  # linear joint: exact
    assert fine[9, 0] == 4  # the last action holds for its own period
    assert fine[3, 1] == pytest.approx((1 + 4) / 2)  # linear between samples
    assert fine[:, 2].tolist() == [1, 1, 1, 1, 0, 0, 0, 0, 0, 0]  # gripper held, not blended
    spline, _ = resample(chunk, 0.02, 0.01, method="spline")
    assert spline[3, 1] == pytest.approx(1.5**2, abs=0.2)  # smoother than linear's 2.5
    assert len(grid_positions(50, 0.02, 0.005)) == 200  # 1 s of motion on any grid
    coarse, u = resample(chunk, 0.02, 0.04)
    np.testing.assert_array_equal(coarse, chunk[[0, 2, 4]])


def test_ids_are_unique_over_a_run_with_several_episodes(tmp_path):
    config = {
        **BASE,
        "duration_s": None,
        "episodes": 2,
        "robot": {
            "name": "mujoco_aloha",
            "params": {"task": "transfer_cube", "time_limit_s": 1.0, "cameras": []},
        },
        "policy": {"name": "scripted", "params": {"horizon": 25}},
    }
    Agent(validate(config), run_dir=tmp_path).run()
    t = trace(tmp_path)
    assert {c["episode"] for c in t["chunks"]} == {0, 1}
    assert check_run(tmp_path) == []  # includes uniqueness of ids over the run


def test_a_published_action_history_is_bounded():
    history = PublishedHistory(capacity=3)
    for k in range(5):
        history.record(PublishedAction(k, 0.0, 0.0, np.zeros(1), (), False))
    assert len(history) == 3 and history.get(1) is None and history.last.tick == 4


# --- the trace checker on full runs ----------------------------------------------------------

MUJOCO_LATENCY = {
    "camera_offset": {"kind": "normal", "mean_ms": 17.7, "std_ms": 1.8},
    "camera_readout": {"kind": "normal", "mean_ms": 32.8, "std_ms": 3.3},
    "proprio": {"kind": "normal", "mean_ms": 26.4, "std_ms": 6.2},
    "command": {"kind": "normal", "mean_ms": 15.3, "std_ms": 5.4},
}


def _mujoco_expert_config(clock: str, episodes: int, strategy: str) -> dict:
    return {
        **BASE,
        "duration_s": None,
        "episodes": episodes,
        "clock": {"kind": clock, "start_delay_s": 0.1},
        "robot": {
            "name": "mujoco_aloha",
            "params": {
                "task": "transfer_cube",
                "conditions": ["small_purple", "large_pink"],
                "time_limit_s": 2.0,
                "cameras": ["top"],
                "width": 64,
                "height": 48,
                "privileged": True,
                "latency": MUJOCO_LATENCY,
            },
        },
        "policy": {"name": "expert", "params": {"task": "transfer_cube", "horizon": 50}},
        "strategy": {"name": strategy},
        "sampler": None,
    }


@pytest.mark.parametrize("clock", ["virtual", "real"])
@pytest.mark.parametrize("strategy", ["sync", "naive_async"])
def test_trace_checker_passes_on_mujoco_runs_with_the_latency_chain(tmp_path, clock, strategy):
    """Two episodes (a condition change between them), cameras and the report's latencies: every
    tick is accounted for, between-episode ticks included, and provenance resolves."""
    Agent(validate(_mujoco_expert_config(clock, 2, strategy)), run_dir=tmp_path).run()
    assert check_run(tmp_path) == []
    t = trace(tmp_path)
    assert [e["episode"] for e in t["events"] if e["event"] == "episode_end"] == [0, 1]
    assert 0 in {a["episode"] for a in t["actions"]}
    between = [e for e in t["events"] if e["event"] == "between_episodes"]
    if clock == "real":  # the reset takes wall time: those ticks are counted, not lost
        assert between and between[0]["count"] > 0


def test_trace_checker_passes_on_a_real_clock_kinematic_run(tmp_path):
    run_agent(tmp_path, duration_s=1.5, clock={"kind": "real", "start_delay_s": 0.05})
    assert check_run(tmp_path) == []


def test_trace_checker_catches_a_lying_trace(tmp_path):
    run_agent(tmp_path, duration_s=1.0)
    path = tmp_path / "chunks.jsonl"
    lines = path.read_text().splitlines()
    import json

    first = json.loads(lines[0])
    first["ticks"] = [None if k is None else k + 1 for k in first["ticks"]]
    path.write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    problems = check_run(tmp_path)
    assert problems and "records index" in problems[0]


# --- the policy's action period, not the publish period, sets the motion's speed -------------


def _episode_durations(tmp_path, publish_hz: int, policy: dict, privileged_only: bool) -> list:
    config = {
        **BASE,
        "duration_s": None,
        "episodes": 1,
        "clock": {"kind": "virtual", "model_latency": {"kind": "fixed", "ms": 0}},
        "rates": {"observation_hz": 50, "inference_hz": None, "publish_hz": publish_hz},
        "robot": {
            "name": "mujoco_aloha",
            "params": {
                "task": "transfer_cube",
                "conditions": ["small_purple"],
                "time_limit_s": 10,
                "cameras": [],
                "privileged": True,
            },
        },
        "policy": policy,
        "strategy": {"name": "sync"},
        "sampler": None if privileged_only else {"name": "euler", "params": {"steps": 10}},
        "trace": {"enabled": False},
    }
    result = Agent(validate(config), run_dir=tmp_path / str(publish_hz)).run()
    return [(e["elapsed_s"], e["success"]) for e in result.summary["episode_results"]]


def test_publish_rate_does_not_change_the_expert_s_motion(tmp_path):
    """The expert's plan is a function of time: at 50, 100 and 200 Hz publication the episode
    takes the same time to within a policy tick (20 ms), and succeeds."""
    expert = {"name": "expert", "params": {"task": "transfer_cube", "horizon": 50}}
    runs = {hz: _episode_durations(tmp_path, hz, expert, True) for hz in (50, 100, 200)}
    ((base, ok),) = runs[50]
    assert ok
    for hz in (100, 200):
        ((elapsed, success),) = runs[hz]
        assert success and abs(elapsed - base) <= 0.02 + 1e-9, (hz, elapsed, base)


def test_publish_rate_does_not_change_the_learned_policy_s_speed(tmp_path):
    """The shipped checkpoint (50 Hz data) at 100 and 200 Hz: before resampling, chunks played
    2x and 4x too fast (episodes of 2.9-3.5 s instead of 5.8-6.8 s). Closed loop, observations
    land at other moments, so the path differs a little: same success, durations within 5%."""
    flow = {
        "name": "flow",
        "params": {"checkpoint": "checkpoints/default/transfer_cube_state.pt", "torch_threads": 1},
    }
    runs = {hz: _episode_durations(tmp_path, hz, flow, False) for hz in (50, 100, 200)}
    ((base, ok),) = runs[50]
    for hz in (100, 200):
        ((elapsed, success),) = runs[hz]
        assert success == ok and abs(elapsed - base) <= 0.05 * base, (hz, elapsed, base)
