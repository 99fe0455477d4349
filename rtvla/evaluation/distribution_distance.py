"""Energy distance between a sampler's chunks and the demonstrations for the same observation.

Error against the one recorded chunk rewards the conditional mean; mode coverage asks only
which mode a draw lands nearest. The energy distance compares the two *distributions*: for a
frame, X = K chunks the sampler draws from K noise seeds, Y = the M reference chunks of the
demonstrations at that observation (demo_pool.py: the recorded chunk at the nearest-state
frame of each of the M other episodes nearest the frame's state), and

    E(X, Y) = 2 mean_ij |x_i - y_j| - mean_{i != i'} |x_i - x_i'| - mean_{j != j'} |y_j - y_j'|

(Szekely and Rizzo's energy distance). |a - b| is the root mean square over the chunk's H x D
elements of the difference in normalized action units (each dimension divided by the
demonstrations' action std), so one unit is one action std per element. The within-set means
skip i = i' (the U-statistic): E is an unbiased estimate of the population energy distance,
which is zero exactly when the two distributions are equal; the estimate can dip below zero
by sampling noise. (The V-statistic, including i = i', is >= 0 and exactly 0 for identical
sets, but its bias E|x - x'| / K + E|y - y'| / M shrinks with the sampler's own spread and so
favours a collapsed sampler; `estimator: v` selects it anyway.)

A sampler that collapses onto the mean of two modes scores about 2 E|m - y| - E|y - y'|,
well above zero; one that covers both modes in their proportions scores near zero. Each
frame's `demo mean` row is that collapsed point (the references' mean chunk) as a yardstick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

MEAN_ROW = "demo mean (collapsed)"


class DistanceConfig(BaseModel):
    """Which frames, draws and reference chunks the energy distance uses."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = False
    windows: int = Field(32, ge=1, description="evenly spaced among the evaluated windows")
    draws: int = Field(8, ge=2, description="noise seeds per frame (X)")
    references: int = Field(8, ge=2, description="nearest-state other episodes per frame (Y)")
    estimator: Literal["u", "v"] = Field("u", description="u: unbiased; v: >= 0, biased")


def distance_seed(seed: int, window: int, draw: int) -> int:
    """Noise per (frame, draw), apart from the other analyses' seeds."""
    return (2**43 + seed * 1_000_003 + window * 1_021 + draw) % (2**63)


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) RMS distances between flattened chunks."""
    diff = a[:, None, :] - b[None, :, :]
    return np.sqrt(np.mean(diff * diff, axis=-1))


def _within(a: np.ndarray, estimator: str) -> float:
    n = len(a)
    if n < 2:
        return 0.0
    total = float(_pairwise(a, a).sum())
    return total / (n * (n - 1)) if estimator == "u" else total / (n * n)


def energy_distance(
    x: np.ndarray, y: np.ndarray, scale: np.ndarray | None = None, estimator: str = "u"
) -> float:
    """E(X, Y) for sets of chunks x (K, H, D) and y (M, H, D), each dimension divided by
    `scale` (D,) first (None: 1)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.ndim != 3 or y.ndim != 3 or x.shape[1:] != y.shape[1:]:
        raise ValueError(f"x {x.shape} and y {y.shape} must be (K, H, D) and (M, H, D)")
    if len(x) < 1 or len(y) < 1:
        raise ValueError("both sets need at least one chunk")
    if estimator not in ("u", "v"):
        raise ValueError(f"estimator must be 'u' or 'v', got {estimator!r}")
    if scale is not None:
        scale = np.asarray(scale, dtype=np.float64)
        if scale.shape != (x.shape[2],) or np.any(scale <= 0):
            raise ValueError(f"scale must be ({x.shape[2]},) and positive, got {scale.shape}")
        x, y = x / scale, y / scale
    xf, yf = x.reshape(len(x), -1), y.reshape(len(y), -1)
    cross = float(_pairwise(xf, yf).mean())
    return 2.0 * cross - _within(xf, estimator) - _within(yf, estimator)


@dataclass
class DistanceAccumulator:
    """Per sampler, the energy distance of each frame's draws to its reference chunks."""

    scale: np.ndarray
    estimator: str = "u"
    frames: list[int] = field(default_factory=list)
    multimodal: list[bool | None] = field(default_factory=list)
    spread: list[float] = field(default_factory=list)
    rows: dict[str, list[float]] = field(default_factory=dict)

    def frame(self, window: int, refs: np.ndarray, multimodal: bool | None = None) -> None:
        """Start a frame: its references (M, H, D), and whether its modes diverge there
        (None: unknown, e.g. no mode metadata)."""
        self.frames.append(window)
        self.multimodal.append(multimodal)
        refs = np.asarray(refs, dtype=np.float64)
        self.spread.append(_within((refs / self.scale).reshape(len(refs), -1), "u"))
        mean = refs.mean(axis=0, keepdims=True)
        self._add(MEAN_ROW, energy_distance(mean, refs, self.scale, self.estimator))

    def add(self, label: str, draws: np.ndarray, refs: np.ndarray) -> None:
        """`draws` (K, H, D): one sampler's chunks for the current frame."""
        self._add(label, energy_distance(draws, refs, self.scale, self.estimator))

    def _add(self, label: str, value: float) -> None:
        row = self.rows.setdefault(label, [])
        if len(row) != len(self.frames) - 1:
            raise ValueError(f"{label}: one value per frame, call frame() first")
        row.append(value)

    def summarize(self, draws: int, references: int) -> dict[str, Any]:
        mm = np.asarray([m is True for m in self.multimodal])
        known = any(m is not None for m in self.multimodal)
        out: dict[str, Any] = {
            "metric": "energy distance (RMS over the chunk, demonstrations' action-std units)",
            "estimator": self.estimator,
            "frames": self.frames,
            "windows": len(self.frames),
            "multimodal_frames": int(mm.sum()) if known else None,
            "draws": draws,
            "references": references,
            "reference_spread": float(np.mean(self.spread)) if self.spread else None,
            "samplers": {},
        }
        labels = [k for k in self.rows if k != MEAN_ROW] + [MEAN_ROW]
        for label in labels:
            v = np.asarray(self.rows[label])
            row = {
                "mean": float(v.mean()),
                "median": float(np.median(v)),
                "p95": float(np.percentile(v, 95)),
                "per_frame": v.tolist(),
            }
            if known:
                row["multimodal_mean"] = float(v[mm].mean()) if mm.any() else None
                row["unimodal_mean"] = float(v[~mm].mean()) if (~mm).any() else None
            out["samplers"][label] = row
        return out


def format_distance(summary: dict[str, Any]) -> list[str]:
    """Console rows: mean / median / P95 energy distance per sampler (and by frame kind)."""
    rows = summary["samplers"]
    width = max([len(k) for k in rows] + [7])
    known = summary["multimodal_frames"] is not None
    head = f"  {'sampler':<{width}}  {'mean':>8}  {'median':>8}  {'P95':>8}"
    if known:
        head += f"  {'multimodal':>10}  {'unimodal':>8}"
    mm = (
        f", {summary['multimodal_frames']} of them multimodal (mode gap >= min_gap)"
        if known
        else ""
    )
    lines = [
        f"energy distance to the demonstrations, {summary['windows']} frames{mm} x "
        f"{summary['draws']} draws vs {summary['references']} nearest-state other episodes "
        f"({summary['estimator']}-statistic; RMS over the chunk in action-std units; the "
        f"references' own mean pairwise distance {summary['reference_spread']:.4f}):",
        head,
    ]

    def cell(v: float | None) -> str:
        return "-" if v is None else f"{v:.4f}"

    for label, m in rows.items():
        line = f"  {label:<{width}}  {m['mean']:8.4f}  {m['median']:8.4f}  {m['p95']:8.4f}"
        if known:
            line += f"  {cell(m['multimodal_mean']):>10}  {cell(m['unimodal_mean']):>8}"
        lines.append(line)
    return lines
