"""Training-time RTC (Black et al., arXiv 2512.05964): learn to continue a clean prefix.

Per example a delay d is drawn (p(d) proportional to exp(-d) over 0..D-1, as the reference
fork, or uniform); the first d tokens are set to the recorded actions and get flow time 0
(t and s, per token) in EVERY network call of the base objective (flow matching, or the
two-stage branch so the checkpoint serves the two-stage sampler too), and the loss covers
only tokens i >= d. That is exactly what `prefix_inpaint` does at inference: x[:d] = Y[:d]
with token time 0 before every step, no vector-Jacobian product.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Literal

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.interfaces.objective import Objective
from rtvla_methods.objectives.base import BaseName, build_base


class TrainingTimeRTCParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_delay: int = Field(10, ge=1, description="D: d is drawn from 0..D-1")
    delay_distribution: Literal["exp", "uniform"] = Field(
        "exp", description="exp: p(d) proportional to exp(-d) (the reference fork); uniform"
    )
    base: BaseName = "two_stage"
    base_params: dict[str, Any] = Field(default_factory=dict)


def delay_probabilities(max_delay: int, kind: str) -> torch.Tensor:
    """p(d) for d = 0..D-1."""
    d = torch.arange(max_delay, dtype=torch.float64)
    w = torch.exp(-d) if kind == "exp" else torch.ones_like(d)
    return w / w.sum()


def prefix_mask(delays: torch.Tensor, horizon: int) -> torch.Tensor:
    """(B, H) bool: True for the clean prefix tokens i < d."""
    return torch.arange(horizon, device=delays.device).view(1, -1) < delays.view(-1, 1)


class CleanPrefixModel:
    """The model as the base objective sees it: before every velocity call the prefix tokens
    are overwritten with the clean actions, and their t and s are pinned at 0."""

    def __init__(self, model, clean_actions: torch.Tensor, clean: torch.Tensor) -> None:
        self.model = model
        self.clean_actions = clean_actions
        self.clean = clean

    def encode(self, prefix):
        return self.model.encode(prefix)

    def _pin(self, t) -> torch.Tensor:
        b, h = self.clean.shape
        tt = torch.as_tensor(t, dtype=self.clean_actions.dtype, device=self.clean.device)
        tt = tt.reshape(-1, 1).expand(b, h) if tt.ndim <= 1 else tt.expand(b, h)
        return tt.masked_fill(self.clean, 0.0)

    def velocity(self, cache, x, t, s, channel=None):
        x = torch.where(self.clean.unsqueeze(-1), self.clean_actions, x)
        return self.model.velocity(cache, x, self._pin(t), self._pin(s), channel)


class TrainingTimeRTCObjective(Objective):
    Params = TrainingTimeRTCParams

    def __init__(self, params: TrainingTimeRTCParams) -> None:
        super().__init__(params)
        self.base = build_base(params.base, params.base_params)
        self.probabilities = delay_probabilities(params.max_delay, params.delay_distribution)

    def sample_delays(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return torch.multinomial(self.probabilities, n, replacement=True, generator=generator)

    def loss(self, model, batch, generator: torch.Generator):
        h = batch.actions.shape[1]
        if self.params.max_delay > h:
            raise ValueError(f"training_time_rtc max_delay {self.params.max_delay} > chunk {h}")
        delays = self.sample_delays(batch.actions.shape[0], generator).to(batch.actions.device)
        clean = prefix_mask(delays, h)
        wrapped = CleanPrefixModel(model, batch.actions, clean)
        postfix = replace(batch, action_mask=batch.action_mask & ~clean)
        loss, metrics = self.base.loss(wrapped, postfix, generator)
        return loss, {**metrics, "mean_delay": float(delays.float().mean())}
