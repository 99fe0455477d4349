"""What a policy backend hands to strategy-built sampler hooks for one call.

A strategy asks for hooks in its plan: `RequestPlan.extra["sampler_hooks"] = "name"` or
`{"name": ..., "params": {...}}`, naming an `rtvla.sampler_hooks` entry point: a
`SamplerHooks` subclass with a `Params` model, a `feature` string (what the backend then
advertises, e.g. "prefix_inpainting") and a constructor `(params, ctx: HookContext)`.

Hooks work in the model's normalized action space; the backend converts the prefix Y there.
`conditioning` lets a hook mark tokens clean (flow time pinned at 0, training-time RTC) or set
the extra per-token channel (Legato's anchor weight); the backend's velocity honours both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch


@dataclass
class TokenConditioning:
    """Per-token inputs of the action expert for the current call."""

    horizon: int
    clean: torch.Tensor | None = None  # (H,) bool: tokens whose t and s are 0
    channel: torch.Tensor | None = None  # (H,) float: the extra per-token input

    def times(self, t: float, like: torch.Tensor) -> float | torch.Tensor:
        """t as a scalar, or per token (1, H) when some tokens are pinned clean."""
        if self.clean is None or not bool(self.clean.any()):
            return t
        full = torch.full((1, self.horizon), float(t), dtype=like.dtype, device=like.device)
        return full.masked_fill(self.clean.to(like.device).view(1, -1), 0.0)


@dataclass
class HookContext:
    prefix: torch.Tensor | None  # (1, H, D) Y in normalized action space (None: no prefix)
    prefix_valid: torch.Tensor | None  # (H,) bool
    delay: int
    horizon: int  # execution horizon s
    clip: float | None
    conditioning: TokenConditioning
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def chunk_length(self) -> int:
        return self.conditioning.horizon
