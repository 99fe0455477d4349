"""Feature statistics for normalisation, in LeRobot's stats.json shape.

Numeric features get min/max/mean/std/count and quantiles q01..q99 per component. Camera
features get per-channel min/max/mean/std and quantiles q01..q99 of pixel values scaled to
[0, 1], shaped (3, 1, 1) as LeRobot writes them (its per-episode metadata has the same stats
columns for every feature, so a dataset LeRobot appends to keeps one schema), from up to
`max_samples` frames of each episode.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
Stats = dict[str, np.ndarray]


def array_stats(values: np.ndarray) -> Stats:
    """Stats over the first axis of (N, *shape) numeric data; exact quantiles."""
    x = np.asarray(values)
    if x.ndim == 0 or len(x) == 0:
        raise ValueError(f"stats need at least one sample, got shape {x.shape}")
    if x.ndim == 1:
        x = x[:, None]
    x = x.astype(np.float64, copy=False)
    out: Stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)], dtype=np.int64),
    }
    qs = np.quantile(x, list(QUANTILES.values()), axis=0)
    out.update({name: q for name, q in zip(QUANTILES, qs, strict=True)})
    return out


def sample_indices(length: int, max_samples: int) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, length - 1, min(length, max_samples))).astype(int))


def image_stats(frames: Sequence[np.ndarray] | np.ndarray, max_samples: int = 100) -> Stats:
    """Per-channel pixel stats in [0, 1] from evenly spaced frames, shaped (3, 1, 1).

    Frames are strided to about 128 pixels a side first: pixel statistics for normalisation
    do not need every pixel, and this keeps stats cheap next to video encoding.
    """
    idx = sample_indices(len(frames), max_samples)
    h, w = np.asarray(frames[0]).shape[:2]
    step = max(1, round(max(h, w) / 128))
    sample = np.stack([np.asarray(frames[i])[::step, ::step] for i in idx])
    channels = np.ascontiguousarray(sample.reshape(-1, sample.shape[-1]).T)  # (C, pixels)
    mean = channels.mean(axis=1, dtype=np.float64)
    centred = channels.astype(np.float32) - mean[:, None].astype(np.float32)
    std = np.sqrt(np.mean(np.square(centred, dtype=np.float32), axis=1, dtype=np.float64))

    def scaled(v: np.ndarray) -> np.ndarray:
        return (np.asarray(v, dtype=np.float64) / 255.0).reshape(-1, 1, 1)

    out = {
        "min": scaled(channels.min(axis=1)),
        "max": scaled(channels.max(axis=1)),
        "mean": scaled(mean),
        "std": scaled(std),
        "count": np.array([len(idx)], dtype=np.int64),
    }
    qs = np.stack([uint8_quantiles(c, list(QUANTILES.values())) for c in channels], axis=1)
    out.update({name: scaled(q) for name, q in zip(QUANTILES, qs, strict=True)})
    return out


def uint8_quantiles(values: np.ndarray, qs: Sequence[float]) -> np.ndarray:
    """Exactly `np.quantile(values, qs)` (linear interpolation) for uint8 data, from a
    256-bin histogram instead of a sort."""
    v = np.asarray(values)
    if v.dtype != np.uint8:
        return np.quantile(v.astype(np.float64), qs)
    cum = np.cumsum(np.bincount(v.reshape(-1), minlength=256))
    n = int(cum[-1])
    pos = np.asarray(qs, dtype=np.float64) * (n - 1)
    lo, hi = np.floor(pos).astype(np.int64), np.ceil(pos).astype(np.int64)
    v_lo = np.searchsorted(cum, lo + 1).astype(np.float64)  # the lo-th smallest value
    v_hi = np.searchsorted(cum, hi + 1).astype(np.float64)
    return v_lo + (pos - lo) * (v_hi - v_lo)


def aggregate(parts: Sequence[Stats]) -> Stats:
    """Combine per-episode stats: exact min/max/mean/std; quantiles as count-weighted means."""
    if not parts:
        raise ValueError("no stats to aggregate")
    counts = np.array([float(p["count"][0]) for p in parts])
    total = counts.sum()
    weights = counts / total
    means = np.stack([p["mean"] for p in parts])
    shape = (-1,) + (1,) * (means.ndim - 1)
    mean = (means * weights.reshape(shape)).sum(axis=0)
    var = (
        (np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2) * weights.reshape(shape)
    ).sum(axis=0)
    out: Stats = {
        "min": np.min(np.stack([p["min"] for p in parts]), axis=0),
        "max": np.max(np.stack([p["max"] for p in parts]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(total)], dtype=np.int64),
    }
    for name in QUANTILES:
        if all(name in p for p in parts):
            out[name] = (np.stack([p[name] for p in parts]) * weights.reshape(shape)).sum(axis=0)
    return out


def to_json(stats: Mapping[str, Stats]) -> dict[str, dict[str, Any]]:
    return {key: {k: np.asarray(v).tolist() for k, v in s.items()} for key, s in stats.items()}


def from_json(data: Mapping[str, Any]) -> dict[str, Stats]:
    """stats.json (nested lists) -> numpy arrays; a non-dict entry is a clear error."""
    out: dict[str, Stats] = {}
    for key, entry in data.items():
        if not isinstance(entry, Mapping):
            raise ValueError(
                f"stats for {key!r} must be an object of arrays, got {type(entry).__name__}"
            )
        out[key] = {k: np.asarray(v) for k, v in entry.items()}
    return out
