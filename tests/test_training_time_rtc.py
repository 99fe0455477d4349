"""Training-time RTC: random clean prefix with token time 0, loss on the postfix only, and
the same network inputs as `prefix_inpaint` gives at inference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from rtvla_methods.objectives.training_time_rtc import (
    CleanPrefixModel,
    delay_probabilities,
    prefix_mask,
)
from rtvla_methods.samplers.inpaint import PrefixInpaintHooks

from rtvla.flow.context import HookContext, TokenConditioning
from rtvla.interfaces.base import ParamsError, validate_params
from rtvla.plugins.factory import build_sampler
from rtvla.plugins.registry import load_plugin
from tests.flow_util import one_torch_thread, tiny_batch, tiny_config, tiny_model  # noqa: F401


def objective(**params):
    cls = load_plugin("objectives", "training_time_rtc")
    return cls(validate_params(cls, params, "objective.params"))


class Recorder:
    """A fake network: records what it is fed, answers `answer(x, t)`."""

    def __init__(self, answer=None) -> None:
        self.calls = []
        self.answer = answer

    def encode(self, prefix):
        return None

    def velocity(self, cache, x, t, s, channel=None):
        self.calls.append((x.detach().clone(), t.clone(), s.clone()))
        return x * 0 if self.answer is None else self.answer(x, t)


def test_delay_distributions():
    p = delay_probabilities(5, "exp")
    want = np.exp(-np.arange(5)) / np.exp(-np.arange(5)).sum()
    np.testing.assert_allclose(p.numpy(), want, rtol=1e-12)
    assert delay_probabilities(4, "uniform").tolist() == [0.25] * 4
    obj = objective(max_delay=4, delay_distribution="exp")
    d = obj.sample_delays(20000, torch.Generator().manual_seed(0))
    freq = torch.bincount(d, minlength=4).double() / len(d)
    np.testing.assert_allclose(freq.numpy(), delay_probabilities(4, "exp").numpy(), atol=0.015)
    assert int(d.max()) <= 3


@pytest.mark.parametrize(
    ("base", "base_params", "n_calls"),
    [
        ("flow_matching", {}, 1),
        ("two_stage", {"flow_branch_probability": 0.0}, 4),  # v1, va, vb, student
    ],
)
def test_every_call_sees_the_clean_prefix_with_time_zero(base, base_params, n_calls):
    config = tiny_config()
    batch = tiny_batch(config, batch_size=16)
    obj = objective(max_delay=6, delay_distribution="uniform", base=base, base_params=base_params)
    delays = obj.sample_delays(16, torch.Generator().manual_seed(3))
    net = Recorder()
    obj.loss(net, batch, torch.Generator().manual_seed(3))
    assert len(net.calls) == n_calls
    assert delays.min() == 0 and delays.max() > 2  # a real spread of prefixes in the batch
    for x, t, s in net.calls:
        for b, d in enumerate(delays.tolist()):
            assert torch.equal(x[b, :d], batch.actions[b, :d])  # the prefix, exactly
            assert t[b, :d].eq(0).all() and s[b, :d].eq(0).all()
            assert t[b, d:].ne(0).any() or base == "two_stage"  # postfix keeps its time
    # in the first two-stage call every postfix token is at t = s = 1
    if base == "two_stage":
        _, t, s = net.calls[0]
        for b, d in enumerate(delays.tolist()):
            assert t[b, d:].eq(1).all() and s[b, d:].eq(1).all()


def test_loss_covers_the_postfix_only():
    config = tiny_config()
    batch = tiny_batch(config, batch_size=8)
    obj = objective(max_delay=5, delay_distribution="uniform", base="flow_matching")
    delays = obj.sample_delays(8, torch.Generator().manual_seed(1))
    clean = torch.arange(8).view(1, -1) < delays.view(-1, 1)
    model = tiny_model(config)

    class Spoiled:
        def encode(self, prefix):
            return model.encode(prefix)

        def velocity(self, cache, x, t, s, channel=None):
            v = model.velocity(cache, x, t, s, channel)
            return v + 1000.0 * clean.unsqueeze(-1)  # wrong only on the prefix

    with torch.no_grad():
        ref, _ = objective(max_delay=5, delay_distribution="uniform", base="flow_matching").loss(
            model, batch, torch.Generator().manual_seed(1)
        )
        spoiled, m = obj.loss(Spoiled(), batch, torch.Generator().manual_seed(1))
    assert float(spoiled) == pytest.approx(float(ref), rel=1e-6)
    assert float(ref) < 100
    assert m["mean_delay"] == pytest.approx(float(delays.float().mean()))


def test_training_inputs_match_prefix_inpaint_at_inference():
    """With the same d and Y, the network sees the same x on the prefix and the same
    per-token (t, s) in training as the inpaint hooks give it in sampling."""
    h, dim, d = 8, 4, 3
    y = torch.randn(1, h, dim)
    cond = TokenConditioning(h)
    ctx = HookContext(y, torch.ones(h, dtype=torch.bool), d, 2, None, cond)
    hooks = PrefixInpaintHooks(validate_params(PrefixInpaintHooks, {}, "hooks"), ctx)
    seen = []

    def v(x, t, s):
        seen.append((x.clone(), cond.times(t, x), cond.times(s, x)))
        return torch.ones_like(x)

    build_sampler("two_stage", {}).sample(v, torch.randn(1, h, dim), hooks)
    net = Recorder()
    wrapped = CleanPrefixModel(net, y, prefix_mask(torch.tensor([d]), h))
    for (x_inf, t_inf, s_inf), (t, s) in zip(seen, [(1.0, 1.0), (0.3, 0.0)], strict=True):
        wrapped.velocity(None, x_inf, t, s)
        x_tr, t_tr, s_tr = net.calls[-1]
        assert torch.equal(x_tr, x_inf) and torch.equal(x_inf[:, :d], y[:, :d])
        torch.testing.assert_close(t_tr, t_inf.expand(1, h))
        torch.testing.assert_close(s_tr, s_inf.expand(1, h))


def test_a_real_network_learns_to_continue_the_prefix():
    config = tiny_config()
    model = tiny_model(config).train()
    obj = objective(max_delay=6, base="flow_matching")
    batch = tiny_batch(config, batch_size=8)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for i in range(60):
        loss, _ = obj.loss(model, batch, torch.Generator().manual_seed(i % 4))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert math.isfinite(losses[-1]) and np.mean(losses[-8:]) < 0.6 * np.mean(losses[:8])


def test_bad_params_are_named():
    with pytest.raises(ParamsError, match="max_delay"):
        objective(max_delay=0)
    with pytest.raises(ParamsError, match=r"base_params\.tau"):
        objective(base="two_stage", base_params={"tau": 2.0})
    with pytest.raises(ValueError, match="max_delay 10 > chunk 8"):
        objective(max_delay=10).loss(Recorder(), tiny_batch(tiny_config()), torch.Generator())
