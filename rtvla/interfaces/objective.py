"""Training objectives: a loss on a batch, given the model.

The model side of the contract (see `rtvla.model.policy`):
`cache = model.encode(batch.prefix)` once per batch, then any number of
`model.velocity(cache, x, t, s, channel=None)` calls in normalized action space, with t and s
floats or per-example (B,) / per-token (B, H) tensors. The batch carries `actions` (B, H, D)
(normalized) and `action_mask` (B, H) (False past an episode's end, excluded from the loss).
"""

from __future__ import annotations

import abc
from typing import Any

from pydantic import BaseModel

from rtvla.interfaces.base import Plugin


class Objective(Plugin, abc.ABC):
    def __init__(self, params: BaseModel) -> None:
        self.params = params

    @abc.abstractmethod
    def loss(self, model: Any, batch: Any, generator: Any) -> tuple[Any, dict[str, float]]:
        """Return (scalar loss tensor, metrics dict of floats); draw randomness from
        `generator` (a torch.Generator) only, so training is reproducible from a seed."""
