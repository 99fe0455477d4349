"""Sampling spread: how much of a sampler's error is the noise it starts from.

A flow sampler draws one action chunk per noise sample. Where the demonstrations vary for the
same observation (the expert jitters its waypoints), a faithful sampler reproduces that
variation, and a single draw is then further from the recorded action than the mean of many
draws would be. Few-step samplers collapse towards the mean and can score a lower single-draw
error without being more accurate. This analysis runs each sampler from several noise seeds
per frame and separates the two parts:

- `single_mae`: mean absolute joint error of one draw (what the main table reports);
- `seed_mean_mae`: the error of the mean over the draws (the bias left once noise averages out);
- `spread`: mean absolute deviation of the draws from their own mean (the sampling variation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


def spread_seed(seed: int, window: int, draw: int) -> int:
    """Fresh noise per draw, offset from the main evaluation's seeds (window indices)."""
    return (2**40 + seed * 1_000_003 + window * 1_009 + draw) % (2**63)


@dataclass
class SpreadAccumulator:
    """Collects the draws of each sampler per frame, over the arm joints only."""

    arm_joints: tuple[int, ...]
    single: dict[str, list[float]] = field(default_factory=dict)
    seed_mean: dict[str, list[float]] = field(default_factory=dict)
    spread: dict[str, list[float]] = field(default_factory=dict)

    def add(self, label: str, draws: np.ndarray, ref: np.ndarray) -> None:
        """`draws` (K, k, D) from K seeds for one frame, `ref` (k, D) the recorded actions."""
        if draws.ndim != 3 or draws.shape[1:] != ref.shape:
            raise ValueError(f"draws {draws.shape} do not match the reference {ref.shape}")
        joints = list(self.arm_joints)
        d, r = draws[..., joints], ref[..., joints]
        mean = d.mean(axis=0)
        self.single.setdefault(label, []).append(float(np.abs(d - r).mean()))
        self.seed_mean.setdefault(label, []).append(float(np.abs(mean - r).mean()))
        self.spread.setdefault(label, []).append(float(np.abs(d - mean).mean()))

    def summarize(self, draws: int) -> dict[str, Any]:
        return {
            "draws": draws,
            "windows": len(next(iter(self.single.values()), [])),
            "samplers": {
                label: {
                    "single_mae": float(np.mean(self.single[label])),
                    "seed_mean_mae": float(np.mean(self.seed_mean[label])),
                    "spread": float(np.mean(self.spread[label])),
                }
                for label in self.single
            },
        }


def format_spread(summary: dict[str, Any]) -> list[str]:
    lines = [
        f"sampling spread, {summary['draws']} noise draws on each of {summary['windows']} frames "
        "(arm joints, rad):",
        f"  {'sampler':<14}{'one draw MAE':>14}{'mean-of-draws MAE':>19}{'spread':>10}",
    ]
    for label, s in summary["samplers"].items():
        lines.append(
            f"  {label:<14}{s['single_mae']:>14.5f}{s['seed_mean_mae']:>19.5f}{s['spread']:>10.5f}"
        )
    return lines
