"""Legato's objective (arXiv 2602.12978): train the velocity the anchored sampler needs.

Per example: d ~ U{0..max_delay}, r ~ U{0..max_ramp} (the report's repository: 10 and 50),
omega from them (`rtvla_methods.samplers.legato.anchor_weights`), A = the recorded chunk a,
and one step (t -> s, t_next) of the deployed sampler's grid, uniformly. The network sees
the anchored interpolant y_t with omega as its extra per-token input and is trained towards

    f* = (x_{t_next} - y_t) / (t_next - t),   x_t = (1 - t) a + t eps,
    y_t = (1 - omega) x_t + omega a,

after which `y = (1 - omega)(y_t + dt f*) + omega a` is exactly y_{t_next}: the anchored
sampler fed f* lands on a at t = 0 for any omega, on Euler-N and on the two-stage grid
(whose second step is the s = 0 mean velocity). f* depends on the step, so `sampler` must
be the one deployed. omega = 1 tokens do not reach the output (the anchor overwrites them)
and are left out; with `weighting: output` (default) a token's error counts with (1-omega)^2,
the factor by which an error in f reaches the sampler's next state; `uniform` weighs all
omega < 1 tokens alike.
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.config.models import PluginRef
from rtvla.interfaces.objective import Objective
from rtvla.plugins.factory import build_sampler
from rtvla_methods.objectives.common import clipped, noise_like
from rtvla_methods.samplers.legato import anchor_weights, anchored_state, anchored_target


class LegatoObjectiveParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_delay: int = Field(10, ge=0, description="d ~ U{0..max_delay}")
    max_ramp: int = Field(50, ge=0, description="r ~ U{0..max_ramp}")
    sampler: PluginRef = Field(
        default_factory=lambda: PluginRef(name="euler", params={"steps": 5}),
        description="the deployed sampler whose grid the target is derived for",
    )
    weighting: Literal["output", "uniform"] = "output"


def weighted_mse(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Sum of weight * squared error over tokens and dims / (sum of weights * D)."""
    w = weight.to(pred.dtype).unsqueeze(-1)
    return ((pred - target) ** 2 * w).sum() / (w.sum() * pred.shape[-1]).clamp_min(1e-12)


class LegatoObjective(Objective):
    Params = LegatoObjectiveParams

    def __init__(self, params: LegatoObjectiveParams) -> None:
        super().__init__(params)
        self.sampler = build_sampler(params.sampler.name, params.sampler.params)
        steps = self.sampler.steps()
        self.grid = torch.tensor([(st.t, st.s, st.t_next) for st in steps], dtype=torch.float64)

    def draw(self, batch_size: int, horizon: int, generator: torch.Generator) -> dict[str, Any]:
        """omega (B, H) and each example's step (t, s, t_next), all from `generator`."""
        p = self.params
        d = torch.randint(0, p.max_delay + 1, (batch_size,), generator=generator)
        r = torch.randint(0, p.max_ramp + 1, (batch_size,), generator=generator)
        k = torch.randint(0, len(self.grid), (batch_size,), generator=generator)
        t, s, t_next = self.grid[k].float().unbind(-1)
        return {"omega": anchor_weights(d, r, horizon), "t": t, "s": s, "t_next": t_next}

    def loss(self, model, batch, generator: torch.Generator):
        a, mask = batch.actions, batch.action_mask
        dev = a.device
        cache = model.encode(batch.prefix)
        eps = noise_like(a, generator)
        draw = self.draw(a.shape[0], a.shape[1], generator)
        omega = draw["omega"].to(dev)
        t, s, t_next = (draw[k].to(dev) for k in ("t", "s", "t_next"))
        y = anchored_state(a, eps, omega, t)
        target = anchored_target(a, eps, omega, t, t_next)
        pred = clipped(model.velocity(cache, y, t, s, channel=omega), self.sampler.clip)
        keep = mask & (omega < 1)
        weight = keep.to(a.dtype)
        if self.params.weighting == "output":
            weight = weight * (1 - omega) ** 2
        loss = weighted_mse(pred, target, weight)
        return loss, {
            "loss_legato": float(loss.detach()),
            "mean_omega": float(omega.mean()),
        }
