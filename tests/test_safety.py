"""The safety envelope and the watchdog: what reaches the robot, whatever a strategy wrote."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rtvla.config.models import SafetyConfig
from rtvla.runtime.safety import SafetyEnvelope
from rtvla.trace.check import check_run
from tests.helpers import run_agent, trace

H = 0.02  # 50 Hz


def envelope(**config) -> SafetyEnvelope:
    return SafetyEnvelope(SafetyConfig(**config), 2, ((-1.0, 1.0), (-0.5, 0.5)), H)


def test_position_limits_clip_and_are_reported():
    env = envelope()
    v = env.apply(np.array([2.0, -0.2]))
    np.testing.assert_array_equal(v.value, [1.0, -0.2])
    assert v.reasons == ("position",) and not v.hold


def test_velocity_and_acceleration_limit_each_step():
    # 0.1 per tick; joint 0 may change its step by 100 * H^2 = 0.04 per tick, joint 1 freely
    env = envelope(max_velocity=5.0, max_acceleration=[100.0, None])
    env.apply(np.zeros(2))
    v = env.apply(np.array([0.5, 0.3]))  # no previous step yet: only the velocity bound
    np.testing.assert_allclose(v.value, [0.1, 0.1])
    assert v.reasons == ("velocity",)
    v = env.apply(np.array([0.1, 0.1]))  # asks to stop at once: joint 0 may slow by 0.04 only
    np.testing.assert_allclose(v.value, [0.16, 0.1])
    assert v.reasons == ("acceleration",)
    v = env.apply(np.array([0.5, 0.1]))  # both bounds at once
    np.testing.assert_allclose(v.value, [0.26, 0.1])  # step 0.06 + 0.04
    assert v.reasons == ("velocity", "acceleration")


def test_non_finite_commands_never_reach_the_robot():
    env = envelope()
    first = env.apply(np.array([np.nan, 0.0]))
    assert first.value is None and first.reasons == ("non_finite",)
    env.apply(np.array([0.2, 0.1]))
    v = env.apply(np.array([np.inf, 0.0]))
    np.testing.assert_array_equal(v.value, [0.2, 0.1])
    assert v.hold and v.reasons == ("non_finite",)


def test_on_violation_hold_sends_the_last_command():
    env = envelope(max_velocity=1.0, on_violation="hold")
    env.apply(np.array([0.0, 0.0]))
    v = env.apply(np.array([0.5, 0.0]))
    np.testing.assert_array_equal(v.value, [0.0, 0.0])
    assert v.hold and v.reasons == ("velocity",)


def test_safe_pose_must_be_inside_the_limits_and_needs_a_speed():
    with pytest.raises(ValueError, match="outside the position limits"):
        envelope(hold="safe_pose", safe_pose=[0.0, 0.9], max_velocity=1.0)
    with pytest.raises(ValueError, match="max_velocity"):
        SafetyConfig(hold="safe_pose", safe_pose=[0.0, 0.0])
    with pytest.raises(ValueError, match="3 values"):
        envelope(max_velocity=[1.0, 1.0, 1.0])


# --- on the full agent ----------------------------------------------------------------------


def _steps(actions):
    values = np.array([a["value"] for a in actions])
    return np.abs(np.diff(values, axis=0))


def test_the_return_after_an_outage_is_a_ramp_not_a_jump(tmp_path, monkeypatch):
    """A policy that goes silent for a second (the robot holds) and then answers with a plan
    far from where the robot is: the envelope turns the jump into motion at max_velocity."""
    from rtvla.policies.scripted import ScriptedPolicy
    from rtvla.runtime.model_latency import ModelLatency

    original, infer = ModelLatency.seconds, ScriptedPolicy.infer
    calls = {"n": 0}

    def seconds(self, measured):
        calls["n"] += 1
        return 1.0 if calls["n"] == 5 else original(self, measured)

    def far_plan(self, request):
        reply = infer(self, request)
        if calls["n"] < 5:
            return reply
        return type(reply)(actions=reply.actions + 0.5, timing=reply.timing)

    monkeypatch.setattr(ModelLatency, "seconds", seconds)
    monkeypatch.setattr(ScriptedPolicy, "infer", far_plan)
    vmax = 2.0
    run_agent(tmp_path / "free", duration_s=3.0)
    calls["n"] = 0
    run_agent(tmp_path / "safe", duration_s=3.0, safety={"max_velocity": vmax})
    free = trace(tmp_path / "free")["actions"]
    safe = trace(tmp_path / "safe")["actions"]
    assert _steps(free).max() > 3 * vmax * H  # without the envelope the handover jumps
    assert _steps(safe).max() <= vmax * H + 1e-9
    clipped = [a for a in safe if a["clipped"]]
    assert clipped and all("velocity" in a["clipped"] for a in clipped)
    summary = json.loads((tmp_path / "safe" / "summary.json").read_text())
    assert summary["clips"]["velocity"] == len(clipped)
    assert check_run(tmp_path / "safe") == []


def test_hold_decays_to_the_safe_pose_within_the_limits(tmp_path, monkeypatch):
    from rtvla.runtime.model_latency import ModelLatency

    original = ModelLatency.seconds
    calls = {"n": 0}

    def seconds(self, measured):  # the third call never comes back within the run
        calls["n"] += 1
        return 100.0 if calls["n"] == 3 else original(self, measured)

    monkeypatch.setattr(ModelLatency, "seconds", seconds)
    pose = [0.0] * 6
    run_agent(
        tmp_path,
        duration_s=4.0,
        safety={"hold": "safe_pose", "safe_pose": pose, "max_velocity": 1.0},
    )
    actions = trace(tmp_path)["actions"]
    holds = [a for a in actions if a["hold"]]
    assert len(holds) > 50
    np.testing.assert_allclose(holds[-1]["value"], pose, atol=1e-9)  # reached
    assert _steps(actions).max() <= 1.0 * H + 1e-9  # at the envelope's speed


def test_the_watchdog_holds_reports_degraded_then_stops_the_episode(tmp_path, monkeypatch):
    from rtvla.runtime.model_latency import ModelLatency

    original = ModelLatency.seconds
    calls = {"n": 0}

    def seconds(self, measured):
        calls["n"] += 1
        return 100.0 if calls["n"] == 4 else original(self, measured)

    monkeypatch.setattr(ModelLatency, "seconds", seconds)
    result = run_agent(
        tmp_path,
        duration_s=10.0,
        safety={"watchdog": {"degraded_after_s": 0.3, "stop_after_s": 1.0}},
    )
    t = trace(tmp_path)
    events = [e["event"] for e in t["events"]]
    assert "watchdog_degraded" in events and "watchdog_stop" in events
    degraded_at = next(e["t"] for e in t["events"] if e["event"] == "watchdog_degraded")
    after = [a for a in t["actions"] if a["published"] > degraded_at + 1e-9]
    assert after and all(a["hold"] for a in after)  # no more stale plan once degraded
    stopped = next(e for e in t["events"] if e["event"] == "episode_stopped")
    assert stopped["reason"] == "watchdog"
    assert result.summary["health"] == "degraded"
    assert result.summary["clock_time_s"] < 3.0
    assert check_run(tmp_path) == []
