"""Prefix inpainting hooks (training-time RTC at inference, Black et al. 2512.05964).

The first d positions of the chunk are the previous plan's actions Y[:d] (they will execute
while this chunk is computed): before every step they are overwritten with Y and their token
time is pinned at 0, so the network sees them as clean context; no vector-Jacobian product.
d is the plan's delay, cut to the leading run of valid prefix entries.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.context import HookContext
from rtvla.flow.integrate import FlowStep, SamplerHooks


class InpaintParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_delay: int | None = Field(None, ge=0, description="cap on d (None: the plan's delay)")


def leading_valid(valid: torch.Tensor | None) -> int:
    if valid is None:
        return 0
    bad = (~valid.bool()).nonzero()
    return int(bad[0]) if len(bad) else int(valid.numel())


class PrefixInpaintHooks(SamplerHooks):
    Params = InpaintParams
    feature: ClassVar[str] = "prefix_inpainting"

    def __init__(self, params: InpaintParams, ctx: HookContext) -> None:
        d = min(ctx.delay, ctx.chunk_length, leading_valid(ctx.prefix_valid))
        if params.max_delay is not None:
            d = min(d, params.max_delay)
        self.d = d if ctx.prefix is not None else 0
        self.prefix = ctx.prefix
        if self.d:
            clean = torch.zeros(ctx.chunk_length, dtype=torch.bool)
            clean[: self.d] = True
            ctx.conditioning.clean = clean

    def _paint(self, x):
        if not self.d:
            return x
        x = x.clone()
        x[:, : self.d] = self.prefix[:, : self.d].to(x)
        return x

    def before_step(self, x, step: FlowStep):
        return self._paint(x)

    def finish(self, x):
        return self._paint(x)
