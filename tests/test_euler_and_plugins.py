"""The Euler sampler on analytic fields, and the agent with a third-party package's plugins."""

import numpy as np
import pytest

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.flow.integrate import FlowStep, SamplerHooks
from rtvla.interfaces.policy import PolicySpec
from rtvla.plugins.factory import build_policy, build_sampler
from rtvla.plugins.registry import load_plugin
from rtvla.runtime.agent import Agent, StartupError
from tests.helpers import make_config, run_agent, trace


def test_euler_grid_and_linear_ode():
    sampler = build_sampler("euler", {"steps": 4})
    assert [s.as_tuple() for s in sampler.steps()] == [
        (1.0, 1.0, 0.75),
        (0.75, 0.75, 0.5),
        (0.5, 0.5, 0.25),
        (0.25, 0.25, 0.0),
    ]
    assert sampler.nfe == 4
    # dx/dt = x integrated from t=1 to 0: Euler gives x1 * (1 - 1/N)^N, exact is x1 / e.
    x1 = np.array([1.0, -2.0])
    for n in (1, 4, 10, 100):
        x0 = build_sampler("euler", {"steps": n}).sample(lambda x, t, s: x, x1)
        np.testing.assert_allclose(x0, x1 * (1 - 1 / n) ** n, rtol=1e-12)
    err10 = abs(build_sampler("euler", {"steps": 10}).sample(lambda x, t, s: x, x1)[0] - np.e**-1)
    err100 = abs(build_sampler("euler", {"steps": 100}).sample(lambda x, t, s: x, x1)[0] - np.e**-1)
    assert err100 < err10 / 5  # first order convergence


def test_euler_is_exact_on_straight_flow_and_hooks_run_each_step():
    target = np.linspace(-1, 1, 12).reshape(6, 2)
    seen = []

    class Recorder(SamplerHooks):
        def before_step(self, x, step: FlowStep):
            seen.append(step.t)
            return x

    x1 = np.random.default_rng(0).standard_normal(target.shape)
    x0 = build_sampler("euler", {"steps": 7}).sample(
        lambda x, t, s: (x - target) / t, x1, hooks=Recorder()
    )
    np.testing.assert_allclose(x0, target, atol=1e-12)
    assert seen == pytest.approx([1 - k / 7 for k in range(7)])


def test_heun_sampler_from_example_package_is_second_order():
    heun_cls = load_plugin("samplers", "heun")
    heun = heun_cls(heun_cls.Params(steps=4))
    x1 = np.array([1.0])
    exact = np.exp(-1.0)
    euler = build_sampler("euler", {"steps": 8}).sample(lambda x, t, s: x, x1)
    # Same 8 NFE: Heun's error is far below Euler's.
    assert abs(heun.sample(lambda x, t, s: x, x1)[0] - exact) < abs(euler[0] - exact) / 4


def test_scripted_policy_through_sampler_matches_its_target():
    spec = PolicySpec(action_dim=4, state_dim=4, control_period=0.02)
    policy = build_policy("scripted", {"horizon": 10}, "euler", {"steps": 3}, spec)
    plain = build_policy("scripted", {"horizon": 10}, None, None, spec)
    state = np.array([0.1, 0.2, -0.3, 0.05])
    req = PolicyRequest(0, state, {}, "", RequestPlan(delay=0, horizon=10), noise_seed=3)
    expected = plain.target_chunk(state, req.start_offset_s)
    np.testing.assert_allclose(policy.infer(req).actions, expected, atol=1e-9)


def test_agent_runs_third_party_strategy_and_sampler(tmp_path):
    result = run_agent(
        tmp_path,
        duration_s=3.0,
        strategy={"name": "prefix_replan", "params": {"execute": 8, "lead": 6}},
        sampler={"name": "heun", "params": {"steps": 3}},
    )
    assert result.summary["strategy"] == "prefix_replan"
    t = trace(tmp_path)
    chunks = {c["chunk"]: c for c in t["chunks"]}
    for a in t["actions"]:
        if not a["hold"]:
            (p,) = a["provenance"]
            c = chunks[p["chunk"]]
            assert p["index"] - c["delay"] < 8  # only the executed prefix
            assert a["value"] == c["actions"][p["index"]]
    assert len(chunks) >= 3 / (8 * 0.02) * 0.8


def test_strategy_needing_a_missing_backend_feature_is_refused(tmp_path):
    from rtvla.interfaces.strategy import Strategy

    class NeedsGuidance(Strategy):
        requires = frozenset({"prefix_guidance"})

        def plan(self, ctx):
            return RequestPlan(delay=0, horizon=1)

        def merge(self, chunk, staged):
            pass

    import rtvla.runtime.agent as agent_module

    original = agent_module.build_strategy
    agent_module.build_strategy = lambda name, params, ctx: NeedsGuidance(None, ctx)
    try:
        with pytest.raises(StartupError, match="prefix_guidance"):
            Agent(make_config(), run_dir=tmp_path / "run")
    finally:
        agent_module.build_strategy = original
    assert not (tmp_path / "run").exists()  # refused at start-up: no empty trace left behind


def test_episodes_need_a_robot_with_tasks(tmp_path):
    with pytest.raises(StartupError, match="episodes"):
        Agent(make_config(episodes=2), run_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_robot_failure_stops_the_run_cleanly(tmp_path, monkeypatch):
    """A robot that fails mid-run: the run ends with the error recorded, trace complete."""
    from rtvla.robots.kinematic import KinematicRobot

    calls = {"n": 0}
    original = KinematicRobot.command

    def failing(self, action, publish_time):
        calls["n"] += 1
        if calls["n"] == 30:
            raise ConnectionError("arm bus timed out")
        original(self, action, publish_time)

    monkeypatch.setattr(KinematicRobot, "command", failing)
    result = run_agent(tmp_path, duration_s=3.0)
    assert result.stop_reason == "error" and "arm bus timed out" in result.error
    t = trace(tmp_path)
    assert len(t["actions"]) == 29
    assert t["events"][-1] == {**t["events"][-1], "event": "stop", "reason": "error"}
    assert any("arm bus timed out" in e.get("error", "") for e in t["events"])
    assert (tmp_path / "summary.json").is_file()


def test_inference_errors_are_counted_and_the_loop_goes_on(tmp_path, monkeypatch):
    from rtvla.policies.scripted import ScriptedPolicy

    original = ScriptedPolicy.infer
    calls = {"n": 0}

    def flaky(self, request):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("CUDA out of memory")
        return original(self, request)

    monkeypatch.setattr(ScriptedPolicy, "infer", flaky)
    result = run_agent(tmp_path, duration_s=3.0)
    assert result.stop_reason == "duration" and result.error is None
    assert result.summary["errors"] == 1
    assert result.summary["chunks_received"] > 10
    assert result.summary["ticks_due"] == 150
    failed = [r for r in trace(tmp_path)["requests"] if r.get("error")]
    assert len(failed) == 1 and "CUDA out of memory" in failed[0]["error"]
    assert failed[0]["chunk"] is None
