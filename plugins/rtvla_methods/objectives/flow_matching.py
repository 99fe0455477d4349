"""Plain conditional flow matching: x_t = (1 - t) x_0 + t x_1, target v* = x_1 - x_0."""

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


class FlowMatchingParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    time_sampling: TimeSampling = "beta"
    clip: float | None = Field(None, gt=0, description="clip the predicted velocity (None: off)")


def flow_matching_loss(
    model,
    cache,
    x0: torch.Tensor,
    mask: torch.Tensor,
    x1: torch.Tensor,
    t: torch.Tensor,
    clip: float | None,
) -> torch.Tensor:
    """MSE(V(x_t, t -> t), x_1 - x_0) at per-example times t (B,)."""
    tb = t.view(-1, 1, 1)
    xt = (1 - tb) * x0 + tb * x1
    v = clipped(model.velocity(cache, xt, t, t), clip)
    return masked_mse(v, x1 - x0, mask)


class FlowMatchingObjective(Objective):
    Params = FlowMatchingParams

    def loss(self, model, batch, generator: torch.Generator):
        x0, mask = batch.actions, batch.action_mask
        cache = model.encode(batch.prefix)
        x1 = noise_like(x0, generator)
        t = sample_times(x0.shape[0], self.params.time_sampling, generator, x0.device)
        loss = flow_matching_loss(model, cache, x0, mask, x1, t, self.params.clip)
        return loss, {"loss_flow": float(loss.detach())}
