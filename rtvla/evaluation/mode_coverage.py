"""Mode coverage: do a sampler's draws reproduce both demonstrated modes, or one, or neither?

Where the demonstrations are multimodal for the same observation (the multimodal expert's
per-episode `mode`, recorded in the dataset's rtvla episode metadata), a faithful sampler
lands on either mode across noise draws; a collapsing one lands on one mode or between them.

Distance rule. Every distance is the mean absolute difference over a whole chunk, in
normalized action units (each dimension divided by the demonstrations' action std). For a
frame, each mode's reference chunk is the recorded chunk (the next H actions, the last one
repeated past the episode's end) at the frame, among all other episodes of that mode, whose
state is nearest the frame's state (Euclidean, in state-std units; demo_pool.py). The gap is
the distance between the two modes' reference chunks; frames whose gap is below `min_gap` are not
multimodal and are left out. A sampled chunk is assigned to the mode whose reference is
nearest; it lies *between* modes when that nearest distance exceeds `between` x the gap
(default 0.25; the modes' midpoint is 0.5 x the gap from each, so `between` < 0.5).

Per sampler, over the multimodal frames: `covered` is the share of frames whose draws land
on every mode at least once; `on_mode` the share of draws that are not between; `match` the
share of draws nearest the frame's own episode mode; `sampled_freq` the share of draws
nearest each mode, beside `data_freq`, the share of episodes of each mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rtvla.evaluation.demo_pool import DemoPool, chunk_at


class ModeCoverageConfig(BaseModel):
    """Which frames and draws the mode-coverage analysis runs on, and its distance rule."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = False
    column: str = Field("mode", description="per-episode metadata column holding the mode")
    windows: int = Field(64, ge=1, description="evenly spaced among the evaluated windows")
    draws: int = Field(8, ge=2, description="noise seeds per frame")
    min_gap: float = Field(0.2, ge=0, description="least gap between modes (normalized units)")
    between: float = Field(
        0.25, gt=0, lt=0.5, description="nearest distance > this x gap: between modes"
    )


def coverage_seed(seed: int, window: int, draw: int) -> int:
    """Noise per (frame, draw), apart from the other analyses' seeds."""
    return (2**42 + seed * 1_000_003 + window * 1_019 + draw) % (2**63)


class ModePool(DemoPool):
    """The demonstrations of each mode, searchable by state for a frame's reference chunks."""

    def __init__(
        self,
        episodes: dict[int, tuple[int, np.ndarray, np.ndarray]],
        horizon: int,
    ) -> None:
        """`episodes[index] = (mode, states (T, S), actions (T, D))`."""
        modes = sorted({m for m, _, _ in episodes.values()})
        if len(modes) < 2:
            raise ValueError(
                f"mode coverage needs demonstrations of at least two modes, the dataset has "
                f"{modes} (collect with a configs/collect_multimodal_*.yaml config)"
            )
        super().__init__({i: (s, a) for i, (_, s, a) in episodes.items()}, horizon)
        self.modes = modes
        self.episodes = episodes
        counts = {m: sum(1 for mm, _, _ in episodes.values() if mm == m) for m in modes}
        self.data_freq = {m: counts[m] / len(episodes) for m in modes}

    def references(self, state: np.ndarray, exclude: int | None = None) -> dict[int, np.ndarray]:
        """Per mode, the recorded chunk at the frame whose state is nearest `state`, among
        that mode's episodes other than `exclude` (the frame's own)."""
        best: dict[int, tuple[float, int, int]] = {}
        for index, (d, t) in self.nearest_frames(state, exclude).items():
            mode = self.episodes[index][0]
            if mode not in best or d < best[mode][0]:
                best[mode] = (d, index, t)
        missing = [m for m in self.modes if m not in best]
        if missing:
            raise ValueError(f"no other episode of mode(s) {missing} to compare with")
        return {
            m: chunk_at(self.episodes[best[m][1]][2], best[m][2], self.horizon) for m in self.modes
        }

    def gap(self, refs: dict[int, np.ndarray]) -> float:
        """The least distance between two modes' reference chunks."""
        chunks = list(refs.values())
        return min(self.distance(a, b) for i, a in enumerate(chunks) for b in chunks[i + 1 :])

    def distance(self, a: np.ndarray, b: np.ndarray) -> float:
        return float(np.mean(np.abs(np.asarray(a) - np.asarray(b)) / self.action_scale))


@dataclass
class ModeCoverage:
    """Collects, per sampler, where each draw of each multimodal frame lands."""

    pool: ModePool
    min_gap: float
    between: float
    frames: int = 0
    skipped: int = 0
    gaps: list[float] = field(default_factory=list)
    rows: dict[str, dict[str, list]] = field(default_factory=dict)

    def frame(self, state: np.ndarray, episode: int) -> dict[int, np.ndarray] | None:
        """The frame's reference chunks, or None where the modes do not diverge there."""
        refs = self.pool.references(state, exclude=episode)
        gap = self._gap(refs)
        if gap < self.min_gap:
            self.skipped += 1
            return None
        self.frames += 1
        self.gaps.append(gap)
        return refs

    def _gap(self, refs: dict[int, np.ndarray]) -> float:
        return self.pool.gap(refs)

    def add(
        self, label: str, draws: np.ndarray, refs: dict[int, np.ndarray], frame_mode: int
    ) -> None:
        """`draws` (K, H, D): one sampler's chunks for a frame from K noise samples."""
        gap = self._gap(refs)
        nearest, between = [], []
        for chunk in draws:
            d = {m: self.pool.distance(chunk, r) for m, r in refs.items()}
            m = min(d, key=d.get)
            nearest.append(m)
            between.append(d[m] > self.between * gap)
        row = self.rows.setdefault(label, {"nearest": [], "between": [], "mode": []})
        row["nearest"].append(nearest)
        row["between"].append(between)
        row["mode"].append(frame_mode)

    def summarize(self, draws: int) -> dict[str, Any]:
        modes = self.pool.modes
        out: dict[str, Any] = {
            "frames": self.frames,
            "skipped_unimodal": self.skipped,
            "draws": draws,
            "min_gap": self.min_gap,
            "between": self.between,
            "gap_mean": float(np.mean(self.gaps)) if self.gaps else None,
            "data_freq": {str(m): f for m, f in self.pool.data_freq.items()},
            "samplers": {},
        }
        for label, row in self.rows.items():
            near = np.asarray(row["nearest"])  # (F, K)
            betw = np.asarray(row["between"])
            own = np.asarray(row["mode"])[:, None]
            on_mode = ~betw
            landed = [set(n[ok].tolist()) for n, ok in zip(near, on_mode, strict=True)]
            covered = np.mean([hit >= set(modes) for hit in landed])
            out["samplers"][label] = {
                "covered": float(covered),
                "on_mode": float(on_mode.mean()),
                "match": float((near == own).mean()),
                "sampled_freq": {str(m): float((near == m).mean()) for m in modes},
            }
        return out


def format_coverage(summary: dict[str, Any]) -> list[str]:
    """Console rows: coverage, on-mode share, match and sampled mode frequencies."""
    rows = summary["samplers"]
    width = max([len(k) for k in rows] + [7])
    data = " ".join(f"{m}:{f:.2f}" for m, f in summary["data_freq"].items())
    lines = [
        f"mode coverage over {summary['frames']} multimodal frames x {summary['draws']} draws "
        f"({summary['skipped_unimodal']} frames below gap {summary['min_gap']} left out; "
        f"between: nearest > {summary['between']} x gap); data mode freq {data}:",
        f"  {'sampler':<{width}}  {'covered':>7}  {'on mode':>7}  {'match':>6}  sampled freq",
    ]
    for label, m in rows.items():
        freq = " ".join(f"{k}:{v:.2f}" for k, v in m["sampled_freq"].items())
        lines.append(
            f"  {label:<{width}}  {m['covered']:7.3f}  {m['on_mode']:7.3f}  {m['match']:6.3f}  "
            f"{freq}"
        )
    return lines
