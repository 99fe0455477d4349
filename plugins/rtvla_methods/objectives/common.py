"""Pieces every flow objective shares: noise, time sampling, masked MSE, velocity clip."""

from __future__ import annotations

from typing import Literal

import torch

TimeSampling = Literal["uniform", "beta"]


def noise_like(x: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """x_1 ~ N(0, I), drawn on the generator's device and moved to x's."""
    n = torch.randn(x.shape, generator=generator, device=generator.device, dtype=x.dtype)
    return n.to(x.device)


def sample_times(
    n: int, kind: TimeSampling, generator: torch.Generator, device: torch.device
) -> torch.Tensor:
    """Per-example flow times: U(0, 1) (the report's Algorithm 1) or openpi's
    Beta(1.5, 1) * 0.999 + 0.001 (more weight near t = 1, the noisy end)."""
    u = torch.rand(n, generator=generator, device=generator.device)
    if kind == "uniform":
        t = u
    elif kind == "beta":
        # Beta(1.5, 1) has CDF t^1.5, so t = u^(1/1.5) samples it exactly.
        t = u.pow(1.0 / 1.5) * 0.999 + 0.001
    else:
        raise ValueError(f"unknown time sampling {kind!r}; use 'uniform' or 'beta'")
    return t.to(device)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the valid action tokens' elements (mask (B, H))."""
    w = mask.to(pred.dtype).unsqueeze(-1)
    denom = (w.sum() * pred.shape[-1]).clamp_min(1.0)
    return ((pred - target) ** 2 * w).sum() / denom


def clipped(v: torch.Tensor, clip: float | None) -> torch.Tensor:
    return v if clip is None else v.clamp(-clip, clip)
