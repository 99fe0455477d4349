"""Chunk-continuity and smoothness metrics of the report (sec. 6.1.3), from trace records.

For a published action a_k and the previous chunk's prediction for the same tick,
d_k = mean_j |a_kj - tail_kj|. Omega (the valid-overlap set) is every published, non-hold tick
whose current chunk has a previous chunk that predicts that tick; B (the handover set) is the
ticks of Omega where the current chunk differs from the one of the tick before. Tail Gap is the
mean of d_k over Omega, Switch Gap over B; an empty set gives None ("undefined"), never 0.

"Current chunk" of a tick: the newest (last to arrive) chunk in the action's provenance, so an
ensembled or smoothed action counts as the newest chunk's; "previous chunk": the chunk that
arrived just before it in the same episode. Velocity and acceleration are finite differences at
the publish period h over consecutive published ticks (holds included: they are commanded).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtvla.evaluation.trace_io import ActionRecord, ChunkRecord, EpisodeTrace


@dataclass
class GapSums:
    """Per-joint sums of |a - tail| over a tick set and its size; add them across episodes."""

    sum: np.ndarray
    n: int = 0

    @classmethod
    def zeros(cls, dim: int) -> GapSums:
        return cls(np.zeros(dim), 0)

    def add(self, other: GapSums) -> GapSums:
        return GapSums(self.sum + other.sum, self.n + other.n)

    def per_joint(self) -> np.ndarray | None:
        return None if self.n == 0 else self.sum / self.n

    def mean(self, joints: list[int] | None = None) -> float | None:
        """Mean over the tick set of d_k, d_k averaged over `joints` (default: all)."""
        pj = self.per_joint()
        if pj is None:
            return None
        return float(pj.mean() if joints is None else pj[joints].mean())

    def to_json(self) -> dict:
        return {"sum": self.sum.tolist(), "n": self.n}

    @classmethod
    def from_json(cls, d: dict) -> GapSums:
        return cls(np.asarray(d["sum"], dtype=np.float64), int(d["n"]))


@dataclass
class Handover:
    """Per tick of an episode: the chunk it came from and the previous chunk's prediction."""

    ticks: np.ndarray  # (T,) published ticks, sorted
    values: np.ndarray  # (T, D)
    current: list[int | None]  # current chunk per tick (None: hold)
    tail: np.ndarray  # (T, D) previous chunk's prediction, NaN where none
    in_omega: np.ndarray  # (T,) bool
    in_b: np.ndarray  # (T,) bool


def current_chunk(action: ActionRecord, order: dict[int, int]) -> int | None:
    """The newest chunk that contributed to an action (None for a hold or no provenance)."""
    if action.hold or not action.provenance:
        return None
    known = [c.chunk for c in action.provenance if c.chunk in order]
    if not known:
        raise ValueError(
            f"tick {action.tick}: provenance names chunks "
            f"{[c.chunk for c in action.provenance]} that the trace does not have"
        )
    return max(known, key=lambda c: order[c])


def handovers(episode: EpisodeTrace) -> Handover:
    """The per-tick overlap structure of one episode."""
    chunks: list[ChunkRecord] = sorted(episode.chunks, key=lambda c: c.order)
    order = {c.chunk: i for i, c in enumerate(chunks)}
    by_id = {c.chunk: c for c in chunks}
    previous = {c.chunk: (chunks[i - 1] if i > 0 else None) for i, c in enumerate(chunks)}
    acts = episode.actions
    dim = acts[0].value.shape[0] if acts else (chunks[0].actions.shape[1] if chunks else 0)
    ticks = np.array([a.tick for a in acts], dtype=np.int64)
    values = np.array([a.value for a in acts], dtype=np.float64).reshape(len(acts), dim)
    tail = np.full((len(acts), dim), np.nan)
    in_omega = np.zeros(len(acts), dtype=bool)
    in_b = np.zeros(len(acts), dtype=bool)
    current: list[int | None] = []
    last: int | None = None
    for i, a in enumerate(acts):
        cur = current_chunk(a, order)
        current.append(cur)
        if cur is not None:
            prev = previous[by_id[cur].chunk]
            if prev is not None and prev.predicts(a.tick):
                tail[i] = prev.prediction(a.tick)
                in_omega[i] = True
                in_b[i] = cur != last
        last = cur
    return Handover(ticks, values, current, tail, in_omega, in_b)


def gap_sums(h: Handover) -> tuple[GapSums, GapSums]:
    """(Omega sums, B sums) of |a_k - tail_k| per joint."""
    dev = np.abs(h.values - h.tail)
    dim = h.values.shape[1]
    omega = GapSums(dev[h.in_omega].sum(axis=0) if h.in_omega.any() else np.zeros(dim))
    omega.n = int(h.in_omega.sum())
    b = GapSums(dev[h.in_b].sum(axis=0) if h.in_b.any() else np.zeros(dim))
    b.n = int(h.in_b.sum())
    return omega, b


def derivatives(ticks: np.ndarray, values: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (T, D) and acceleration (T, D) by finite differences; NaN where a tick before
    is missing (a missed tick or the series' start), so gaps never read as jumps."""
    vel = np.full(values.shape, np.nan)
    acc = np.full(values.shape, np.nan)
    if len(ticks) >= 2:
        ok1 = np.diff(ticks) == 1
        v = (values[1:] - values[:-1]) / h
        vel[1:][ok1] = v[ok1]
    if len(ticks) >= 3:
        ok2 = (ticks[2:] - ticks[1:-1] == 1) & (ticks[1:-1] - ticks[:-2] == 1)
        a = (values[2:] - 2 * values[1:-1] + values[:-2]) / (h * h)
        acc[2:][ok2] = a[ok2]
    return vel, acc


def max_abs(x: np.ndarray) -> np.ndarray:
    """Per-column max |x| ignoring NaN; NaN for a column with no value."""
    if x.size == 0 or np.all(np.isnan(x)):
        return np.full(x.shape[1] if x.ndim == 2 else 1, np.nan)
    with np.errstate(all="ignore"):
        return np.nanmax(np.abs(x), axis=0)


@dataclass
class EpisodeContinuity:
    omega: GapSums
    b: GapSums
    max_acc: np.ndarray  # (D,) max |acceleration| per joint, NaN if fewer than 3 ticks

    def to_json(self) -> dict:
        return {
            "omega": self.omega.to_json(),
            "b": self.b.to_json(),
            "max_acc": [None if np.isnan(v) else float(v) for v in self.max_acc],
        }

    @classmethod
    def from_json(cls, d: dict) -> EpisodeContinuity:
        return cls(
            GapSums.from_json(d["omega"]),
            GapSums.from_json(d["b"]),
            np.array([np.nan if v is None else v for v in d["max_acc"]], dtype=np.float64),
        )


def episode_continuity(episode: EpisodeTrace, period: float) -> EpisodeContinuity:
    """Gap sums over Omega and B and max |acceleration| of one episode's published actions."""
    h = handovers(episode)
    omega, b = gap_sums(h)
    _, acc = derivatives(h.ticks, h.values, period)
    return EpisodeContinuity(omega, b, max_abs(acc))
