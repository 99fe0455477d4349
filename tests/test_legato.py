"""Legato: anchor weights, the anchored sampler (legato_anchor hooks) and the objective's
target velocity, which must make the anchored sampler land exactly on the data."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rtvla_methods.samplers.legato import (
    LegatoAnchorHooks,
    anchor_weights,
    anchored_state,
    anchored_target,
)

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.flow.context import HookContext, TokenConditioning
from rtvla.interfaces.base import validate_params
from rtvla.interfaces.policy import PolicySpec
from rtvla.plugins.factory import build_policy, build_sampler
from rtvla.plugins.registry import load_plugin
from tests.flow_util import one_torch_thread, tiny_batch, tiny_config, tiny_model, write_checkpoint  # noqa: F401

H, D = 12, 3
GRIDS = [("euler", {"steps": 5}), ("euler", {"steps": 10}), ("two_stage", {})]


def hooks_for(prefix, delay, ramp, valid=None) -> tuple[LegatoAnchorHooks, TokenConditioning]:
    cond = TokenConditioning(H)
    ctx = HookContext(prefix, valid, delay, 0, None, cond)
    params = validate_params(LegatoAnchorHooks, {"ramp": ramp}, "hooks")
    return LegatoAnchorHooks(params, ctx), cond


def test_anchor_weights_ramp():
    w = anchor_weights(3, 4, 10)[0].tolist()
    assert w == pytest.approx([1, 1, 1, 0.75, 0.5, 0.25, 0, 0, 0, 0])
    assert anchor_weights(2, 0, 5)[0].tolist() == [1, 1, 0, 0, 0]  # r = 0: no ramp
    assert anchor_weights(0, 1, 3)[0].tolist() == [0, 0, 0]
    assert anchor_weights(0, 2, 3)[0].tolist() == [0.5, 0, 0]
    batch = anchor_weights(torch.tensor([1, 4]), torch.tensor([2, 0]), 6)
    assert batch.tolist() == [[1, 0.5, 0, 0, 0, 0], [1, 1, 1, 1, 0, 0]]
    with pytest.raises(ValueError, match="d and r"):
        anchor_weights(-1, 2, 5)


def oracle(a, eps, omega, steps, seen):
    """The objective's target velocity for each grid step, checking the sampler's state."""
    t_next = {st.t: st.t_next for st in steps}

    def v(x, t, s):
        torch.testing.assert_close(x, anchored_state(a, eps, omega, t), rtol=0, atol=1e-12)
        seen.append((t, s))
        return anchored_target(a, eps, omega, t, t_next[t])

    return v


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: f"{g[0]}{g[1].get('steps', '')}")
@pytest.mark.parametrize("d_r", [(0, 0), (3, 4), (2, 0), (5, 20), None], ids=str)
def test_anchored_sampler_fed_the_exact_target_reproduces_the_chunk(grid, d_r):
    gen = torch.Generator().manual_seed(7)
    a = torch.randn(1, H, D, generator=gen, dtype=torch.float64)
    eps = torch.randn(1, H, D, generator=gen, dtype=torch.float64)
    hooks, cond = hooks_for(a, *(d_r or (0, 0)))
    if d_r is None:  # any omega, not only a ramp: 0, 1 and values between
        hooks.omega = torch.cat([torch.tensor([1.0, 0.0]), torch.rand(H - 2, generator=gen)])
    omega = hooks.omega.double()
    sampler = build_sampler(*grid)
    seen = []
    out = sampler.sample(oracle(a, eps, omega, sampler.steps(), seen), eps, hooks)
    torch.testing.assert_close(out, a, rtol=0, atol=1e-10)
    assert seen == [(st.t, st.s) for st in sampler.steps()]
    if d_r is not None:
        assert cond.channel is hooks.omega  # omega is the network's extra per-token input


def test_the_target_is_grid_specific():
    """Fed Euler-5's target, the Euler-10 sampler misses the data (so derive per grid)."""
    gen = torch.Generator().manual_seed(1)
    a = torch.randn(1, H, D, generator=gen, dtype=torch.float64)
    eps = torch.randn(1, H, D, generator=gen, dtype=torch.float64)
    hooks, _ = hooks_for(a, 2, 6)
    omega = hooks.omega.double()

    def euler5_target(x, t, s):
        return anchored_target(a, eps, omega, t, max(t - 0.2, 0.0))

    out = build_sampler("euler", {"steps": 10}).sample(euler5_target, eps, hooks)
    assert (out - a).abs().max() > 0.05


def test_omega_zero_is_plain_flow_matching():
    a, eps = torch.randn(2, H, D), torch.randn(2, H, D)
    zero = torch.zeros(2, H)
    t = torch.tensor([0.3, 0.9])
    torch.testing.assert_close(
        anchored_state(a, eps, zero, t), (1 - t.view(-1, 1, 1)) * a + t.view(-1, 1, 1) * eps
    )
    torch.testing.assert_close(anchored_target(a, eps, zero, t, t - 0.1), eps - a)


def test_hooks_mix_noise_and_plan_and_respect_validity():
    y = torch.full((1, H, D), 2.0)
    valid = torch.arange(H) < 4
    hooks, _ = hooks_for(y, 3, 4, valid)
    assert hooks.omega.tolist() == pytest.approx([1, 1, 1, 0.75] + [0] * (H - 4))
    x1 = torch.zeros(1, H, D)
    first = hooks.before_step(x1, build_sampler("euler", {"steps": 2}).steps()[0])
    torch.testing.assert_close(first[0, :, 0], 2.0 * hooks.omega)  # (1 - w) eps + w A
    none, cond0 = hooks_for(None, 3, 4)
    assert torch.equal(none.after_step(x1 + 1, None), x1 + 1)
    assert cond0.channel.eq(0).all()


def test_objective_feeds_the_anchored_state_and_omega_and_trains_to_the_target():
    """A fake network that returns the exact target has zero loss; its inputs are the
    anchored interpolant, omega as channel, and (t, s) of the configured grid."""
    config = tiny_config()
    batch = tiny_batch(config, batch_size=6)
    cls = load_plugin("objectives", "legato")
    obj = cls(
        validate_params(cls, {"max_delay": 3, "max_ramp": 4, "sampler": {"name": "two_stage"}}, "p")
    )
    gen = torch.Generator().manual_seed(0)
    draw_gen = torch.Generator().manual_seed(0)
    eps = torch.randn(batch.actions.shape, generator=draw_gen)  # noise_like's draw
    draw = obj.draw(6, config.horizon, draw_gen)
    calls = []

    class Exact:
        def encode(self, prefix):
            return None

        def velocity(self, cache, x, t, s, channel=None):
            calls.append((x, t, s, channel))
            return anchored_target(batch.actions, eps, draw["omega"], t, draw["t_next"])

    loss, _ = obj.loss(Exact(), batch, gen)
    assert float(loss) == pytest.approx(0.0, abs=1e-10)
    x, t, s, channel = calls[0]
    torch.testing.assert_close(channel, draw["omega"])
    torch.testing.assert_close(x, anchored_state(batch.actions, eps, draw["omega"], draw["t"]))
    assert {(round(float(a), 6), round(float(b), 6)) for a, b in zip(t, s, strict=True)} <= {
        (1.0, 1.0),
        (0.3, 0.0),
    }


def test_objective_leaves_out_anchored_tokens_and_weighs_by_one_minus_omega_squared():
    config = tiny_config()
    batch = tiny_batch(config, batch_size=4)
    cls = load_plugin("objectives", "legato")
    obj = cls(validate_params(cls, {"max_delay": 3, "max_ramp": 4}, "p"))
    gen_copy = torch.Generator().manual_seed(5)
    eps = torch.randn(batch.actions.shape, generator=gen_copy)
    draw = obj.draw(4, config.horizon, gen_copy)
    w = draw["omega"]
    target = anchored_target(batch.actions, eps, w, draw["t"], draw["t_next"])
    err = torch.randn(batch.actions.shape, generator=torch.Generator().manual_seed(9))

    class Off:
        def encode(self, prefix):
            return None

        def velocity(self, cache, x, t, s, channel=None):
            return target + err + 100.0 * (w == 1).unsqueeze(-1)  # omega = 1: must not count

    loss, _ = obj.loss(Off(), batch, torch.Generator().manual_seed(5))
    weight = (batch.action_mask & (w < 1)) * (1 - w) ** 2
    want = (err**2 * weight.unsqueeze(-1)).sum() / (weight.sum() * err.shape[-1])
    assert float(loss) == pytest.approx(float(want), rel=1e-5)


def test_a_real_network_learns_from_the_objective():
    config = tiny_config()
    model = tiny_model(config).train()
    cls = load_plugin("objectives", "legato")
    obj = cls(validate_params(cls, {"max_delay": 3, "max_ramp": 4}, "p"))
    batch = tiny_batch(config, batch_size=8)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for i in range(60):
        loss, _ = obj.loss(model, batch, torch.Generator().manual_seed(i % 4))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-8:]) < 0.6 * np.mean(losses[:8])


def test_through_the_flow_backend_the_prefix_is_anchored(tmp_path):
    config = tiny_config()
    path = write_checkpoint(tmp_path / "m.pt", config)
    spec = PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=())
    backend = build_policy("flow", {"checkpoint": str(path)}, "euler", {"steps": 5}, spec)
    y = np.linspace(4, 6, 32).reshape(8, 4)
    hooks = {"name": "legato_anchor", "params": {"ramp": 3}}
    request = PolicyRequest(
        request_id=0,
        state=np.zeros(4),
        images={},
        prompt="p",
        plan=RequestPlan(delay=2, horizon=2, prefix=y, extra={"sampler_hooks": hooks}),
        noise_seed=5,
    )
    out = backend.infer(request).actions
    np.testing.assert_allclose(out[:2], y[:2], rtol=0, atol=1e-4)  # omega = 1: exactly A
    assert "legato_anchor" in backend.features
