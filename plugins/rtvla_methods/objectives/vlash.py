"""VLASH's offset augmentation (mit-han-lab/vlash): learn to plan from the future state.

At inference VLASH conditions on the commanded action for tick k0 + d - 1 instead of the
measured state. Training mirrors it: per example an offset o ~ U{0..O} (O = 4 or 8); images
(and any other state features, e.g. object poses) stay at frame t, the robot state becomes
the commanded action a[t+o-1] for o > 0 (o = 0: the measured state), and the target chunk is
a[t+o : t+o+H], masked past the episode end. The windows come from the data loader
(`WindowSampler.future_ticks`, which `rtvla train` sets from `future_ticks` here); the loss is
the base objective's (flow matching, or two-stage so the two-stage sampler works too).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.interfaces.objective import Objective
from rtvla_methods.objectives.base import BaseName, build_base


class VlashParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_offset: int = Field(8, ge=0, description="O: o ~ U{0..O} (VLASH uses 4 or 8)")
    base: BaseName = "two_stage"
    base_params: dict[str, Any] = Field(default_factory=dict)


def offset_batch(batch, offsets: torch.Tensor):
    """The batch as VLASH trains on it: state a[t+o-1] for o > 0, target a[t+o : t+o+H]."""
    f = batch.future
    if f is None:
        raise ValueError(
            "vlash needs the data loader's longer windows (TrainBatch.future): set "
            "WindowSampler.future_ticks to the objective's future_ticks (rtvla train does)"
        )
    b, h = batch.actions.shape[:2]
    e = f.states.shape[1]
    if int(offsets.max()) > e:
        raise ValueError(f"offset {int(offsets.max())} exceeds the windows' {e} extra ticks")
    rows = torch.arange(b, device=offsets.device)
    shifted = f.states[rows, (offsets - 1).clamp_min(0)]
    state = torch.where((offsets > 0).view(-1, 1), shifted, batch.prefix.state)
    idx = offsets.view(-1, 1) + torch.arange(h, device=offsets.device).view(1, -1)
    actions = f.actions[rows.view(-1, 1), idx]
    mask = f.mask[rows.view(-1, 1), idx]
    return replace(
        batch, prefix=replace(batch.prefix, state=state), actions=actions, action_mask=mask
    )


class VlashObjective(Objective):
    Params = VlashParams

    def __init__(self, params: VlashParams) -> None:
        super().__init__(params)
        self.base = build_base(params.base, params.base_params)

    @property
    def future_ticks(self) -> int:
        """How many ticks beyond H the data loader must provide."""
        return self.params.max_offset

    def loss(self, model, batch, generator: torch.Generator):
        n = batch.actions.shape[0]
        offsets = torch.randint(0, self.params.max_offset + 1, (n,), generator=generator)
        loss, metrics = self.base.loss(
            model, offset_batch(batch, offsets.to(batch.actions.device)), generator
        )
        return loss, {**metrics, "mean_offset": float(offsets.float().mean())}
