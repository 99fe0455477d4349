"""The report's two-stage SnapFlow objective (Algorithm 1), exactly.

Each batch takes, with probability 1/2, plain flow matching (t ~ U(0, 1) per example) or
the two-stage branch:

    v1     = V(x_1, 1 -> 1)                 x_tau = x_1 - (1 - tau) v1
    xt     = sg(x_tau)
    va     = sg(V(xt, tau -> tau))          x_half = xt - (tau / 2) va
    vb     = sg(V(x_half, tau/2 -> tau/2))  target = (va + vb) / 2
    vbar   = V(xt, tau -> 0)
    L      = MSE(v1, x_1 - x_0) + lambda * MSE(vbar, target)

with V = clip(v, -C, C), tau = 0.3, C = 20, lambda = 0.1 and sg = stop-gradient: the
shortcut term trains only the student's evaluation at (xt, tau -> 0), never the first stage
and never its own target. The prefix is encoded once per batch and shared by all four calls.
"""

from __future__ import annotations

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.interfaces.objective import Objective
from rtvla_methods.objectives.common import (
    TimeSampling,
    clipped,
    masked_mse,
    noise_like,
    sample_times,
)
from rtvla_methods.objectives.flow_matching import flow_matching_loss


class TwoStageParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    tau: float = Field(0.3, gt=0, lt=1)
    clip: float | None = Field(20.0, gt=0)
    shortcut_weight: float = Field(0.1, ge=0, description="lambda_sc")
    flow_branch_probability: float = Field(0.5, ge=0, le=1)
    time_sampling: TimeSampling = Field("uniform", description="flow branch: Algorithm 1's U(0,1)")


class TwoStageObjective(Objective):
    Params = TwoStageParams

    def two_stage_terms(
        self, model, cache, x0: torch.Tensor, mask: torch.Tensor, x1: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(first-stage flow loss, shortcut loss) of the two-stage branch."""
        p = self.params
        tau, c = p.tau, p.clip
        v1 = clipped(model.velocity(cache, x1, 1.0, 1.0), c)
        x_tau = x1 - (1 - tau) * v1
        xt = x_tau.detach()
        with torch.no_grad():
            va = clipped(model.velocity(cache, xt, tau, tau), c)
            x_half = xt - (tau / 2) * va
            vb = clipped(model.velocity(cache, x_half, tau / 2, tau / 2), c)
            target = (va + vb) / 2
        vbar = clipped(model.velocity(cache, xt, tau, 0.0), c)
        return masked_mse(v1, x1 - x0, mask), masked_mse(vbar, target, mask)

    def loss(self, model, batch, generator: torch.Generator):
        p = self.params
        x0, mask = batch.actions, batch.action_mask
        cache = model.encode(batch.prefix)
        x1 = noise_like(x0, generator)
        flow_branch = bool(
            torch.rand((), generator=generator, device=generator.device) < p.flow_branch_probability
        )
        if flow_branch:
            t = sample_times(x0.shape[0], p.time_sampling, generator, x0.device)
            loss = flow_matching_loss(model, cache, x0, mask, x1, t, p.clip)
            return loss, {"branch_two_stage": 0.0, "loss_flow": float(loss.detach())}
        first, shortcut = self.two_stage_terms(model, cache, x0, mask, x1)
        loss = first + p.shortcut_weight * shortcut
        return loss, {
            "branch_two_stage": 1.0,
            "loss_first_stage": float(first.detach()),
            "loss_shortcut": float(shortcut.detach()),
        }
