"""Inference-time RTC guidance (rtc_guidance hooks): mask, weight, VJP, and whole samples
against independent computations written here from methods.md's formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from rtvla_methods.samplers.rtc import RTCGuidanceHooks, guidance_weight, soft_mask

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.flow.context import HookContext, TokenConditioning
from rtvla.flow.integrate import FlowStep, integrate, uniform_steps
from rtvla.interfaces.base import ParamsError, validate_params
from rtvla.interfaces.policy import PolicySpec
from rtvla.plugins.factory import build_policy, build_sampler
from tests.flow_util import one_torch_thread, tiny_batch, tiny_config, tiny_model, write_checkpoint  # noqa: F401

H, D = 8, 3


def make_hooks(prefix, delay=2, horizon=3, valid=None, **params) -> RTCGuidanceHooks:
    ctx = HookContext(
        prefix=prefix,
        prefix_valid=valid,
        delay=delay,
        horizon=horizon,
        clip=None,
        conditioning=TokenConditioning(prefix.shape[1] if prefix is not None else H),
    )
    return RTCGuidanceHooks(validate_params(RTCGuidanceHooks, params, "hooks"), ctx)


def test_soft_mask_h8_d2_s3_is_the_documented_example():
    w = soft_mask(8, 2, 3, "exp")
    np.testing.assert_allclose(w.numpy(), [1, 1, 0.488, 0.189, 0.041, 0, 0, 0], atol=5e-4)


def test_soft_mask_formula_for_every_schedule():
    h, d, s = 12, 3, 4
    end = h - s
    for i, w in enumerate(soft_mask(h, d, s, "linear").tolist()):
        c = min(1.0, max(0.0, (end - i) / (end - d + 1)))
        assert w == pytest.approx(1.0 if i < d else (c if i < end else 0.0), abs=1e-7)
    for i, w in enumerate(soft_mask(h, d, s, "exp").tolist()):
        c = min(1.0, max(0.0, (end - i) / (end - d + 1)))
        want = 1.0 if i < d else (c * (math.exp(c) - 1) / (math.e - 1) if i < end else 0.0)
        assert w == pytest.approx(want, abs=1e-6)
    assert soft_mask(h, d, s, "ones").tolist() == [1.0] * end + [0.0] * s
    assert soft_mask(h, d, s, "zeros").tolist() == [1.0] * d + [0.0] * (h - d)
    # d past the end is cut to the end (the reference's start = min(start, end))
    assert soft_mask(8, 7, 4, "exp").tolist() == [1.0] * 4 + [0.0] * 4


def test_soft_mask_rejects_an_impossible_horizon():
    with pytest.raises(ValueError, match="s <= H"):
        soft_mask(8, 2, 9)


def test_guidance_weight_and_its_cap():
    for t in (0.1, 0.3, 0.5, 0.75, 0.9):
        raw = (t * t + (1 - t) ** 2) / (t * (1 - t))
        assert guidance_weight(t, 100.0) == pytest.approx(raw)
        assert guidance_weight(t, 2.5) == pytest.approx(min(2.5, raw))
    assert guidance_weight(0.5, 5.0) == pytest.approx(2.0)  # the minimum of the raw weight
    assert guidance_weight(0.1, 5.0) == 5.0  # raw 9.11, capped
    assert guidance_weight(1.0, 5.0) == 5.0 and guidance_weight(0.0, 5.0) == 5.0
    # the report's repository's cap of 0.5 is below the raw minimum 2: the schedule is inert
    assert {guidance_weight(t, 0.5) for t in np.linspace(0, 1, 11)} == {0.5}


def linear_field(m: torch.Tensor, c: float):
    """v(x, t, s) = x @ M + c t: x0_hat = x - t v has Jacobian^T e = e - t e M^T."""

    def v(x, t, s):
        return x @ m + c * t

    return v


def independent_rtc(x1, y, w_mask, steps, m, c, beta, guidance):
    """RTC sampling written out from methods.md for the linear field, no hooks involved."""
    x = x1.clone()
    for st in steps:
        t = st.t
        v = x @ m + c * t
        x0_hat = x - t * v
        e = (y - x0_hat) * w_mask.view(1, -1, 1)
        g = e - t * (e @ m.T) if guidance == "vjp" else e
        w = beta if t in (0.0, 1.0) else min(beta, (t**2 + (1 - t) ** 2) / (t * (1 - t)))
        x = x + st.dt * (v - w * g)
    return x


@pytest.mark.parametrize("guidance", ["vjp", "identity"])
@pytest.mark.parametrize(
    "steps",
    [
        [FlowStep(0.7, 0.7, 0.4)],
        uniform_steps(10),
        build_sampler("two_stage", {}).steps(),
    ],
    ids=["one-step", "euler10", "two-stage"],
)
def test_guided_sampling_matches_an_independent_computation(guidance, steps):
    gen = torch.Generator().manual_seed(0)
    m = torch.randn(D, D, generator=gen, dtype=torch.float64) * 0.5
    x1 = torch.randn(1, H, D, generator=gen, dtype=torch.float64)
    y = torch.randn(1, H, D, generator=gen, dtype=torch.float64)
    hooks = make_hooks(y, delay=2, horizon=3, guidance=guidance, beta=5.0)
    out = integrate(linear_field(m, 0.3), x1, steps, hooks)
    want = independent_rtc(x1, y, soft_mask(H, 2, 3).double(), steps, m, 0.3, 5.0, guidance)
    torch.testing.assert_close(out, want, rtol=0, atol=1e-12)
    plain = integrate(linear_field(m, 0.3), x1, steps)
    assert (out - plain).abs().max() > 1e-3  # guidance acted


def test_vjp_and_identity_differ_only_by_the_jacobian():
    m = torch.zeros(D, D, dtype=torch.float64)  # v independent of x: the Jacobian is I
    x1 = torch.randn(1, H, D, dtype=torch.float64)
    y = torch.randn(1, H, D, dtype=torch.float64)
    a = integrate(linear_field(m, 1.0), x1, uniform_steps(5), make_hooks(y, guidance="vjp"))
    b = integrate(linear_field(m, 1.0), x1, uniform_steps(5), make_hooks(y, guidance="identity"))
    torch.testing.assert_close(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("sampler", [("euler", {"steps": 10}), ("two_stage", {})])
def test_beta_zero_is_plain_sampling_exactly(sampler):
    model = tiny_model(tiny_config())
    batch = tiny_batch(tiny_config(), batch_size=1)
    with torch.no_grad():
        cache = model.encode(batch.prefix)
    x1 = torch.randn(1, 8, 4)
    y = torch.randn(1, 8, 4)

    def v(x, t, s):
        return model.velocity(cache, x, t, s)

    s = build_sampler(*sampler)
    with torch.no_grad():
        plain = s.sample(v, x1)
        off = s.sample(v, x1, make_hooks(y, beta=0.0))
        on = s.sample(v, x1, make_hooks(y, beta=5.0))
    assert torch.equal(plain, off)
    assert not torch.equal(plain, on)


def test_no_prefix_or_an_invalid_one_changes_nothing():
    m = torch.randn(D, D, dtype=torch.float64)
    x1 = torch.randn(1, H, D, dtype=torch.float64)
    plain = integrate(linear_field(m, 0.1), x1, uniform_steps(4))
    none = make_hooks(None)
    assert torch.equal(integrate(linear_field(m, 0.1), x1, uniform_steps(4), none), plain)
    invalid = make_hooks(torch.randn(1, H, D), valid=torch.zeros(H, dtype=torch.bool))
    assert torch.equal(integrate(linear_field(m, 0.1), x1, uniform_steps(4), invalid), plain)
    part = make_hooks(torch.randn(1, H, D), delay=4, horizon=2, valid=torch.arange(H) < 3)
    assert part.weights[3:].eq(0).all() and part.weights[:3].eq(1).all()


def test_vjp_matches_finite_differences_on_a_small_model():
    config = tiny_config()
    model = tiny_model(config).double()
    batch = tiny_batch(config, batch_size=1)
    prefix = batch.prefix
    prefix.state = prefix.state.double()
    with torch.no_grad():
        cache = model.encode(prefix)
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(1, 8, 4, generator=gen, dtype=torch.float64)
    y = torch.randn(1, 8, 4, generator=gen, dtype=torch.float64)
    t = 0.6

    def v(x, t, s):
        return model.velocity(cache, x, t, s)

    hooks = make_hooks(y, delay=2, horizon=2, beta=1.0)  # interior t: weight min(1, 2.17) = 1
    with torch.no_grad():  # as the backend calls it
        guided = hooks.velocity(x, FlowStep(t, t, 0.5), v)
        plain = v(x, t, t)
    g = (plain - guided) / 1.0  # v_guided = v - w g
    w_mask = soft_mask(8, 2, 2).double().view(1, -1, 1)

    def x0_hat(z):
        with torch.no_grad():
            return z - t * v(z, t, t)

    e = (y - x0_hat(x)) * w_mask
    for k in range(3):
        u = torch.randn(1, 8, 4, generator=gen, dtype=torch.float64)
        h = 1e-5
        fd = ((x0_hat(x + h * u) - x0_hat(x - h * u)) / (2 * h) * e).sum()
        assert float((g * u).sum()) == pytest.approx(float(fd), rel=1e-6, abs=1e-9), k


def test_through_the_flow_backend_under_no_grad(tmp_path):
    """The backend samples under no_grad with frozen weights; the hook still gets its VJP,
    and the chunk equals guided Euler written out here with the model and autograd."""
    config = tiny_config()
    path = write_checkpoint(tmp_path / "m.pt", config)
    spec = PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=())
    backend = build_policy("flow", {"checkpoint": str(path)}, "euler", {"steps": 4}, spec)
    y = np.linspace(4, 6, 32).reshape(8, 4)
    request = PolicyRequest(
        request_id=0,
        state=np.array([0.1, -0.2, 0.3, 0.0]),
        images={},
        prompt="rotate",
        plan=RequestPlan(delay=3, horizon=2, prefix=y, extra={"sampler_hooks": "rtc_guidance"}),
        noise_seed=5,
    )
    got = backend.infer(request).actions
    assert not any(p.requires_grad for p in backend.model.parameters())

    with torch.no_grad():
        cache = backend.encode(request)
    yn = backend.normalizer.action(torch.as_tensor(y, dtype=torch.float32)[None])
    mask = soft_mask(8, 3, 2).view(1, -1, 1)
    x = torch.randn((1, 8, 4), generator=torch.Generator().manual_seed(5))
    for st in uniform_steps(4):
        xg = x.clone().requires_grad_(True)
        v = backend.model.velocity(cache, xg, st.t, st.s)
        x0 = xg - st.t * v
        (g,) = torch.autograd.grad(x0, xg, ((yn - x0) * mask).detach())
        x = (x + st.dt * (v - guidance_weight(st.t, 5.0) * g)).detach()
    want = backend.normalizer.unaction(x)[0].numpy()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    plain = backend.infer(PolicyRequest(**{**request.__dict__, "plan": RequestPlan(3, 2)}))
    assert np.abs(got[:3] - y[:3]).mean() < np.abs(plain.actions[:3] - y[:3]).mean()


def test_bad_params_name_the_key():
    with pytest.raises(ParamsError, match="schedule"):
        make_hooks(torch.zeros(1, H, D), schedule="cosine")
    with pytest.raises(ParamsError, match="beta"):
        make_hooks(torch.zeros(1, H, D), beta=-1)
