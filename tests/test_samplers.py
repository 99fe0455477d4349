"""Samplers: time grids, NFE, and their arithmetic on known velocity fields."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rtvla.flow.integrate import SamplerHooks
from rtvla.interfaces.base import ParamsError
from rtvla.plugins.factory import build_sampler


def affine_field(a: float, b: float, c: float):
    """v(x, t, s) = a x + b t + c s, recording every call."""
    calls = []

    def v(x, t, s):
        calls.append((np.array(x, copy=True), t, s))
        return a * x + b * t + c * s

    return v, calls


def test_two_stage_grid_and_nfe():
    sampler = build_sampler("two_stage", {})
    steps = [s.as_tuple() for s in sampler.steps()]
    assert steps == [(1.0, 1.0, 0.3), (0.3, 0.0, 0.0)]
    assert sampler.nfe == 2
    assert sampler.clip == 20.0


def test_two_stage_matches_hand_formula():
    rng = np.random.default_rng(0)
    x1 = rng.standard_normal((50, 14))
    a, b, c = 0.7, -1.3, 2.1
    v, calls = affine_field(a, b, c)
    tau = 0.3
    out = build_sampler("two_stage", {"tau": tau, "clip": 20.0}).sample(v, x1)
    # x_tau = x1 - (1 - tau) V(x1, 1 -> 1); x0 = x_tau - tau V(x_tau, tau -> 0)
    v1 = a * x1 + b * 1.0 + c * 1.0
    x_tau = x1 - (1 - tau) * v1
    v2 = a * x_tau + b * tau + c * 0.0
    expected = x_tau - tau * v2
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    assert [(t, s) for _, t, s in calls] == [(1.0, 1.0), (tau, 0.0)]
    np.testing.assert_allclose(calls[1][0], x_tau, atol=1e-12)


def test_two_stage_clips_velocity():
    x1 = np.array([[0.0, 1.0, -1.0]])
    v, _ = affine_field(100.0, 0.0, 0.0)  # velocities 0, 100, -100 at the first step
    out = build_sampler("two_stage", {"tau": 0.5, "clip": 3.0}).sample(v, x1)
    x_tau = x1 - 0.5 * np.clip(100 * x1, -3, 3)
    expected = x_tau - 0.5 * np.clip(100 * x_tau, -3, 3)
    np.testing.assert_allclose(out, expected, atol=1e-12)
    unclipped = build_sampler("two_stage", {"tau": 0.5, "clip": None}).sample(v, x1)
    assert not np.allclose(unclipped, expected)


def test_two_stage_on_torch_tensors():
    x1 = torch.randn(1, 8, 3)

    def v(x, t, s):
        return 2 * x - t + 0.5 * s

    out = build_sampler("two_stage", {}).sample(v, x1)
    x_tau = x1 - 0.7 * (2 * x1 - 1 + 0.5)
    assert torch.allclose(out, x_tau - 0.3 * (2 * x_tau - 0.3), atol=1e-6)


def test_uniform2_matches_hand_formula():
    x1 = np.linspace(-1, 1, 12).reshape(4, 3)
    a, b, c = -0.4, 0.9, 0.2
    v, calls = affine_field(a, b, c)
    out = build_sampler("uniform2", {}).sample(v, x1)
    x_half = x1 - 0.5 * (a * x1 + b + c)
    expected = x_half - 0.5 * (a * x_half + 0.5 * b + 0.5 * c)
    np.testing.assert_allclose(out, expected, atol=1e-12)
    assert [(t, s) for _, t, s in calls] == [(1.0, 1.0), (0.5, 0.5)]


@pytest.mark.parametrize("n", [1, 2, 5, 10])
def test_euler_grid(n):
    sampler = build_sampler("euler", {"steps": n})
    assert sampler.nfe == n
    steps = sampler.steps()
    assert steps[0].t == 1.0 and steps[-1].t_next == 0.0
    assert all(s.t == s.s for s in steps)


def test_straight_path_field_is_integrated_exactly_by_every_sampler():
    """v = (x - target) / t is the exact flow to `target`; every grid must land on it."""
    target = np.random.default_rng(1).standard_normal((10, 4))
    x1 = np.random.default_rng(2).standard_normal((10, 4))

    def v(x, t, s):
        return (x - target) / t

    for name, params in [("euler", {"steps": 3}), ("uniform2", {}), ("two_stage", {"clip": None})]:
        out = build_sampler(name, params).sample(v, x1)
        np.testing.assert_allclose(out, target, atol=1e-9, err_msg=name)


def test_hooks_see_every_step_of_two_stage():
    seen = []

    class Record(SamplerHooks):
        def before_step(self, x, step):
            seen.append(step.as_tuple())
            return x

    build_sampler("two_stage", {"tau": 0.25}).sample(lambda x, t, s: x, np.zeros(3), Record())
    assert seen == [(1.0, 1.0, 0.25), (0.25, 0.0, 0.0)]


@pytest.mark.parametrize(
    ("name", "params", "key"),
    [
        ("two_stage", {"tau": 1.5}, "tau"),
        ("two_stage", {"clip": -1}, "clip"),
        ("uniform2", {"x": 1}, "x"),
    ],
)
def test_bad_params_name_the_key(name, params, key):
    with pytest.raises(ParamsError, match=f"sampler.params.{key}"):
        build_sampler(name, params)


# --- the methods' sampler hooks on every grid, through the flow backend ----------------------

HOOKS = [
    {"name": "prefix_inpaint"},
    {"name": "rtc_guidance"},
    {"name": "rtc_guidance", "params": {"guidance": "identity"}},
    {"name": "legato_anchor", "params": {"ramp": 2}},
]
GRIDS = [("euler", {"steps": 5}), ("euler", {"steps": 10}), ("two_stage", {})]


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    from tests.flow_util import tiny_config, write_checkpoint

    return write_checkpoint(tmp_path_factory.mktemp("ckpt") / "m.pt", tiny_config())


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: f"{g[0]}{g[1].get('steps', '')}")
@pytest.mark.parametrize("hooks", HOOKS, ids=lambda h: h["name"] + str(h.get("params", "")))
def test_every_method_hook_works_on_euler_and_two_stage(tiny_checkpoint, grid, hooks):
    """Each hook runs on the grid's NFE and pulls the chunk's first d positions towards Y."""
    from rtvla.core.types import PolicyRequest, RequestPlan
    from rtvla.interfaces.policy import PolicySpec
    from rtvla.plugins.factory import build_policy

    torch.set_num_threads(1)
    spec = PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=())
    backend = build_policy("flow", {"checkpoint": str(tiny_checkpoint)}, *grid, spec)
    y = np.linspace(4, 6, 32).reshape(8, 4)

    def infer(extra):
        plan = RequestPlan(delay=3, horizon=2, prefix=y, extra=extra)
        req = PolicyRequest(0, np.zeros(4), {}, "p", plan, noise_seed=3)
        return backend.infer(req)

    guided, plain = infer({"sampler_hooks": hooks}), infer({})
    assert guided.info["nfe"] == backend.sampler.nfe
    assert np.isfinite(guided.actions).all()
    err = np.abs(guided.actions[:3] - y[:3]).mean()
    assert err < 0.75 * np.abs(plain.actions[:3] - y[:3]).mean()  # 2 NFE guide less
