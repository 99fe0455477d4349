"""Objectives: the report's Algorithm 1 (branch choice, stop-gradients) and flow matching."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from rtvla.interfaces.base import validate_params
from rtvla.plugins.registry import load_plugin
from tests.flow_util import one_torch_thread, tiny_batch, tiny_config, tiny_model  # noqa: F401


def objective(name: str, **params):
    cls = load_plugin("objectives", name)
    return cls(validate_params(cls, params, "objective.params"))


class AffineFlow(nn.Module):
    """v(x, t, s) = w x + a t + b s + c: a small differentiable model with the flow-model
    contract, recording every call (input, times, whether autograd was on)."""

    def __init__(self) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor(0.8))
        self.a = nn.Parameter(torch.tensor(-0.5))
        self.b = nn.Parameter(torch.tensor(0.3))
        self.c = nn.Parameter(torch.tensor(0.1))
        self.calls = []
        self.encodes = 0

    def encode(self, prefix):
        self.encodes += 1
        return None

    def velocity(self, cache, x, t, s, channel=None):
        t_ = (
            torch.as_tensor(t, dtype=x.dtype).reshape(-1, *([1] * (x.ndim - 1)))
            if torch.is_tensor(t)
            else t
        )
        s_ = (
            torch.as_tensor(s, dtype=x.dtype).reshape(-1, *([1] * (x.ndim - 1)))
            if torch.is_tensor(s)
            else s
        )
        self.calls.append(
            {
                "x": x.detach().clone(),
                "t": t,
                "s": s,
                "grad": torch.is_grad_enabled(),
                "x_req": x.requires_grad,
            }
        )
        return self.w * x + self.a * t_ + self.b * s_ + self.c


class Batch:
    def __init__(self, actions, mask=None):
        self.actions = actions
        self.action_mask = torch.ones(actions.shape[:2], dtype=torch.bool) if mask is None else mask
        self.prefix = None


def test_two_stage_branch_calls_and_stop_gradients():
    model = AffineFlow()
    obj = objective("two_stage", flow_branch_probability=0.0)  # always the two-stage branch
    x0 = torch.randn(3, 5, 2)
    _, metrics = obj.loss(model, Batch(x0), torch.Generator().manual_seed(0))
    assert metrics["branch_two_stage"] == 1.0
    assert model.encodes == 1  # one prefix encoding shared by all four evaluations
    tau = 0.3
    times = [(c["t"], c["s"]) for c in model.calls]
    assert times == [(1.0, 1.0), (tau, tau), (tau / 2, tau / 2), (tau, 0.0)]
    grad = [c["grad"] for c in model.calls]
    assert grad == [True, False, False, True]  # va, vb under sg
    # the student input is sg(x_tau): no graph behind it
    assert model.calls[3]["x_req"] is False
    torch.testing.assert_close(model.calls[3]["x"], model.calls[1]["x"])
    # x_half = xt - tau/2 * va
    xt = model.calls[1]["x"]
    va = (model.w * xt + model.a * tau + model.b * tau + model.c).detach()
    torch.testing.assert_close(model.calls[2]["x"], xt - tau / 2 * va)


def reference_two_stage(model, x0, x1, tau=0.3, lam=0.1, clip=20.0, detach=True):
    """Algorithm 1's two-stage branch written out by hand (detach=False drops every sg)."""
    sg = (lambda z: z.detach()) if detach else (lambda z: z)

    def V(x, t, s):
        return model.velocity(None, x, t, s).clamp(-clip, clip)

    v1 = V(x1, 1.0, 1.0)
    x_tau = x1 - (1 - tau) * v1
    xt = sg(x_tau)
    va = sg(V(xt, tau, tau))
    x_half = xt - tau / 2 * va
    vb = sg(V(x_half, tau / 2, tau / 2))
    target = (va + vb) / 2
    vbar = V(xt, tau, 0.0)
    return ((v1 - (x1 - x0)) ** 2).mean() + lam * ((vbar - target) ** 2).mean()


def grads(model, loss):
    model.zero_grad()
    loss.backward()
    return torch.stack([p.grad.clone() for p in model.parameters()])


def test_two_stage_gradients_equal_the_hand_written_algorithm():
    model = AffineFlow()
    obj = objective("two_stage", flow_branch_probability=0.0)
    x0 = torch.randn(4, 6, 3)
    gen = torch.Generator().manual_seed(5)
    loss, _ = obj.loss(model, Batch(x0), gen)
    g_obj = grads(model, loss)
    x1 = torch.randn(x0.shape, generator=torch.Generator().manual_seed(5))  # same draw
    ref = reference_two_stage(model, x0, x1)
    torch.testing.assert_close(loss, ref)
    torch.testing.assert_close(g_obj, grads(model, ref))
    # without stop-gradients the gradients differ: the test can tell
    no_sg = reference_two_stage(model, x0, x1, detach=False)
    torch.testing.assert_close(loss, no_sg)
    assert not torch.allclose(g_obj, grads(model, no_sg))


def test_shortcut_term_does_not_reach_the_first_stage():
    """On the real network: the shortcut loss has no gradient path to x_1 (through x_tau),
    the first-stage loss does; the shortcut still trains the network's parameters."""
    config = tiny_config()
    model = tiny_model(config).train()
    batch = tiny_batch(config)
    obj = objective("two_stage")
    x1 = torch.randn(batch.actions.shape, requires_grad=True)
    cache = model.encode(batch.prefix)
    first, shortcut = obj.two_stage_terms(model, cache, batch.actions, batch.action_mask, x1)
    (g_short,) = torch.autograd.grad(shortcut, x1, allow_unused=True, retain_graph=True)
    assert g_short is None
    (g_first,) = torch.autograd.grad(first, x1, retain_graph=True)
    assert g_first.abs().sum() > 0
    head = model.expert.out.weight
    (g_head,) = torch.autograd.grad(shortcut, head)
    assert g_head.abs().sum() > 0


def test_branch_choice_is_a_fair_coin():
    model = AffineFlow()
    obj = objective("two_stage")
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn(2, 3, 1)
    picks = [obj.loss(model, Batch(x0), gen)[1]["branch_two_stage"] for _ in range(400)]
    frac = sum(picks) / len(picks)
    assert 0.4 < frac < 0.6  # 4 sigma for n = 400
    forced = objective("two_stage", flow_branch_probability=1.0)
    assert all(forced.loss(model, Batch(x0), gen)[1]["branch_two_stage"] == 0.0 for _ in range(20))


def test_flow_matching_loss_is_the_path_mse():
    model = AffineFlow()
    x0 = torch.randn(5, 4, 2)
    obj = objective("flow_matching", time_sampling="uniform")
    loss, _ = obj.loss(model, Batch(x0), torch.Generator().manual_seed(3))
    gen = torch.Generator().manual_seed(3)
    x1 = torch.randn(x0.shape, generator=gen)
    t = torch.rand(5, generator=gen).view(-1, 1, 1)
    xt = (1 - t) * x0 + t * x1
    v = model.w * xt + model.a * t + model.b * t + model.c
    torch.testing.assert_close(loss, ((v - (x1 - x0)) ** 2).mean())


def test_padding_is_left_out_of_the_loss():
    model = AffineFlow()
    x0 = torch.randn(2, 6, 3)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[:, 4:] = False
    changed = x0.clone()
    changed[:, 4:] += 100.0
    for name in ("flow_matching", "two_stage"):
        obj = objective(name)
        a, _ = obj.loss(model, Batch(x0, mask), torch.Generator().manual_seed(1))
        b, _ = obj.loss(model, Batch(changed, mask), torch.Generator().manual_seed(1))
        torch.testing.assert_close(a, b)
        c, _ = obj.loss(model, Batch(changed), torch.Generator().manual_seed(1))
        assert not torch.allclose(a, c)


def test_beta_time_sampling_matches_openpi():
    from rtvla_methods.objectives.common import sample_times

    t = sample_times(200_000, "beta", torch.Generator().manual_seed(0), torch.device("cpu"))
    assert float(t.min()) >= 0.001 and float(t.max()) <= 1.0
    # Beta(1.5, 1) has mean 0.6
    assert abs(float(t.mean()) - (0.6 * 0.999 + 0.001)) < 0.005
    with pytest.raises(ValueError, match="time sampling"):
        sample_times(3, "gauss", torch.Generator(), torch.device("cpu"))


def test_two_stage_objective_trains_the_real_network():
    config = tiny_config()
    model = tiny_model(config).train()
    batch = tiny_batch(config, batch_size=8)
    obj = objective("two_stage")
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(30):
        loss, _ = obj.loss(model, batch, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert all(torch.isfinite(torch.tensor(losses)))
    assert sum(losses[-5:]) / 5 < sum(losses[:5]) / 5


@pytest.mark.parametrize("method", ["training_time_rtc", "legato", "vlash"])
def test_method_train_configs_validate_and_build_their_objective(method):
    """configs/train_<method>.yaml: a valid training config whose objective plugin builds,
    fine-tuning the shipped default checkpoint with its model config."""
    import yaml

    from rtvla.training.config import TrainConfig
    from rtvla.training.trainer import build_objective

    with open(f"configs/train_{method}.yaml") as f:
        config = TrainConfig.model_validate(yaml.safe_load(f))
    assert config.objective.name == method
    assert config.init_from == "checkpoints/default/transfer_cube_state.pt"
    assert config.steps == 1000 and config.batch_size == 16 and config.seed == 0
    objective = build_objective(config)
    assert type(objective) is load_plugin("objectives", method)
