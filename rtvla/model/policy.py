"""The flow policy network: `encode` the prefix once, then call `velocity` per NFE.

Everything here is in the model's normalized space; `rtvla.policies.flow` converts robot
units in and out. The two calls are the contract objectives and samplers rely on:

    cache = model.encode(prefix_inputs)              # once per policy call / batch
    v = model.velocity(cache, x, t, s, channel=None)  # per function evaluation

t and s are floats or tensors of shape (B,) or (B, H) (per-token times).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field

import torch
from torch import nn

from rtvla.model.config import FlowModelConfig
from rtvla.model.expert import ActionExpert
from rtvla.model.prefix import PrefixEncoder


@dataclass
class PrefixInputs:
    """A batch of conditions: normalized state (B, S), prompt ids and mask (B, L), and
    images {camera: (B, 3, size, size) uint8} (see `prefix.prepare_images`)."""

    state: torch.Tensor
    prompt_ids: torch.Tensor
    prompt_mask: torch.Tensor
    images: dict[str, torch.Tensor] = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return int(self.state.shape[0])

    def to(self, device: torch.device | str) -> PrefixInputs:
        return PrefixInputs(
            self.state.to(device),
            self.prompt_ids.to(device),
            self.prompt_mask.to(device),
            {k: v.to(device) for k, v in self.images.items()},
        )


@dataclass
class PrefixCache:
    """The encoded prefix and each expert block's cross-attention keys/values."""

    tokens: torch.Tensor  # (B, P, W)
    mask: torch.Tensor  # (B, 1, 1, P) bool, True = attend
    kv: list[tuple[torch.Tensor, torch.Tensor]]
    aux: torch.Tensor | None = None  # training-only auxiliary prediction (see FlowModelConfig)

    @property
    def batch_size(self) -> int:
        return int(self.tokens.shape[0])


def _per_token(value: float | torch.Tensor, b: int, h: int, like: torch.Tensor) -> torch.Tensor:
    """A time (or channel) as (B, 1) when it is the same for every token, else (B, H).

    (B, 1) lets the expert compute its time conditioning once per example, not per token.
    """
    v = torch.as_tensor(value, dtype=like.dtype, device=like.device)
    if v.ndim == 0:
        return v.expand(b, 1)
    if v.ndim == 1:
        if v.shape[0] not in (1, b):
            raise ValueError(f"time of shape {tuple(v.shape)} does not match batch {b}")
        return v.view(-1, 1).expand(b, 1)
    if v.ndim == 2 and v.shape[1] in (1, h) and v.shape[0] in (1, b):
        return v.expand(b, v.shape[1])
    raise ValueError(f"time of shape {tuple(v.shape)} is neither scalar, (B,) nor (B, {h})")


class FlowPolicyModel(nn.Module):
    def __init__(self, config: FlowModelConfig) -> None:
        super().__init__()
        self.config = config
        self.prefix_encoder = PrefixEncoder(config)
        self.expert = ActionExpert(config)
        self._captured: list[PrefixCache] | None = None

    def encode(self, inputs: PrefixInputs) -> PrefixCache:
        tokens, mask, aux = self.prefix_encoder(
            inputs.state, inputs.prompt_ids, inputs.prompt_mask, inputs.images
        )
        cache = PrefixCache(tokens, mask[:, None, None, :], self.expert.keys_values(tokens), aux)
        if self._captured is not None:
            self._captured.append(cache)
        return cache

    @contextlib.contextmanager
    def capture_encodes(self) -> Iterator[list[PrefixCache]]:
        """Collect every cache `encode` makes inside the block: the trainer reads the
        auxiliary prediction from the objective's own encode instead of encoding twice."""
        self._captured = []
        try:
            yield self._captured
        finally:
            self._captured = None

    def velocity(
        self,
        cache: PrefixCache,
        x: torch.Tensor,
        t: float | torch.Tensor,
        s: float | torch.Tensor,
        channel: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """v(x, t -> s) for x (B, H, D); `channel` (B, H) or (H,) is the extra token input."""
        c = self.config
        if x.ndim != 3 or x.shape[1:] != (c.horizon, c.action_dim):
            raise ValueError(f"x must be (B, {c.horizon}, {c.action_dim}), got {tuple(x.shape)}")
        b, h = x.shape[0], x.shape[1]
        tt = _per_token(t, b, h, x)
        ss = _per_token(s, b, h, x)
        if channel is None:
            ch = torch.zeros(b, 1, dtype=x.dtype, device=x.device)
        else:  # (H,) is one value per token, not per example
            channel = torch.as_tensor(channel)
            ch = _per_token(channel.view(1, -1) if channel.ndim == 1 else channel, b, h, x)
        return self.expert(x, tt, ss, ch, cache.kv, cache.mask)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
