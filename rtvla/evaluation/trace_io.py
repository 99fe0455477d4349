"""Reading a run directory back: the one place that knows the trace's record shapes.

Every metric (continuity, timing, calibration, the eval harness) reads runs through
`load_run`, so a change of the trace format is a change here only. What this reader accepts:

- chunk ids, request ids and observation seqs either unique over the run or restarting per
  episode: records are keyed by `(episode, id)`, which is unique either way;
- chunk `actions` on the publish grid (index j predicts tick `start_tick + j`), `ticks` as the
  tick each index was placed at or null (older traces: a guess `start_tick + j`);
- action records with `provenance` [{chunk, index, weight}] and `hold`; ticks where nothing was
  published either as an action record with `no_command: true` (or `kind: "no_command"`), or as
  a `no_command` event: both are kept out of the published series;
- `rates.publish_hz` in config.yaml, an optional `resample.time_scale` (or a top-level
  `time_scale`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

TRACE_FILES = {
    "observations": "observations.jsonl",
    "requests": "requests.jsonl",
    "chunks": "chunks.jsonl",
    "actions": "actions.jsonl",
    "events": "events.jsonl",
}


class TraceFormatError(ValueError):
    """A run directory that cannot be read: the message names the file, line and field."""


@dataclass(frozen=True)
class ChunkRecord:
    """A received chunk. `actions[j]` is its prediction for tick `start_tick + j`."""

    chunk: int
    episode: int
    request: int | None
    start_tick: int
    ready_tick: int
    actions: np.ndarray  # (M, D) on the publish grid
    placed: tuple[int | None, ...]  # tick index j was actually placed at (None: never)
    order: int  # arrival order within the run (line number)
    obs_stamp: float | None = None
    delay_estimated: float | None = None
    delay_realized: float | None = None

    def predicts(self, tick: int) -> bool:
        return 0 <= tick - self.start_tick < self.actions.shape[0]

    def prediction(self, tick: int) -> np.ndarray:
        """This chunk's prediction for `tick` (raises if it has none)."""
        return self.actions[tick - self.start_tick]


@dataclass(frozen=True)
class Contribution:
    chunk: int
    index: int
    weight: float


@dataclass(frozen=True)
class ActionRecord:
    """A published command (a hold repeats a previous value and has no provenance)."""

    tick: int
    episode: int
    value: np.ndarray
    hold: bool
    provenance: tuple[Contribution, ...]
    due: float | None = None
    published: float | None = None


@dataclass
class EpisodeTrace:
    """One episode's records, actions sorted by tick, chunks in arrival order."""

    episode: int
    actions: list[ActionRecord] = field(default_factory=list)
    chunks: list[ChunkRecord] = field(default_factory=list)
    requests: list[dict[str, Any]] = field(default_factory=list)
    observations: list[dict[str, Any]] = field(default_factory=list)
    result: dict[str, Any] | None = None  # the episode_end event's fields

    def chunk_map(self) -> dict[int, ChunkRecord]:
        return {c.chunk: c for c in self.chunks}


@dataclass
class RunTrace:
    run_dir: Path
    config: dict[str, Any]
    summary: dict[str, Any] | None
    episodes: dict[int, EpisodeTrace]
    events: list[dict[str, Any]]

    @property
    def publish_hz(self) -> float:
        rates = self.config.get("rates") or {}
        hz = rates.get("publish_hz")
        if hz is None:
            raise TraceFormatError(f"{self.run_dir}/config.yaml: no rates.publish_hz")
        return float(hz)

    @property
    def period(self) -> float:
        """The publish period h (s): the step of velocity and acceleration."""
        return 1.0 / self.publish_hz

    @property
    def time_scale(self) -> float:
        resample = self.config.get("resample") or {}
        value = resample.get("time_scale", self.config.get("time_scale"))
        return 1.0 if value is None else float(value)

    @property
    def joint_names(self) -> list[str] | None:
        names = (self.summary or {}).get("joint_names")
        return list(names) if names else None


def _lines(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    out = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                # A run killed mid-write may leave a torn last line; anything else is an error.
                rest = f.read()
                if rest.strip():
                    raise TraceFormatError(f"{path}:{n}: not JSON ({exc})") from exc
    return out


def _need(rec: dict[str, Any], key: str, where: str) -> Any:
    if key not in rec:
        raise TraceFormatError(f"{where}: missing field {key!r}")
    return rec[key]


def _is_no_command(rec: dict[str, Any]) -> bool:
    return bool(rec.get("no_command")) or rec.get("kind") == "no_command"


def parse_chunk(rec: dict[str, Any], order: int, where: str = "chunk") -> ChunkRecord:
    actions = np.asarray(_need(rec, "actions", where), dtype=np.float64)
    if actions.ndim != 2:
        raise TraceFormatError(f"{where}: actions must be (M, D), got shape {actions.shape}")
    start = int(_need(rec, "start_tick", where))
    ticks = rec.get("ticks")
    if ticks is None:
        placed: tuple[int | None, ...] = tuple(start + j for j in range(actions.shape[0]))
    else:
        placed = tuple(None if t is None else int(t) for t in ticks)
    ready = rec.get("ready_tick")
    return ChunkRecord(
        chunk=int(_need(rec, "chunk", where)),
        episode=int(rec.get("episode", 0)),
        request=rec.get("request"),
        start_tick=start,
        ready_tick=int(start if ready is None else ready),
        actions=actions,
        placed=placed,
        order=order,
        obs_stamp=rec.get("obs_stamp"),
        delay_estimated=rec.get("delay_estimated"),
        delay_realized=rec.get("delay_realized", rec.get("delay")),
    )


def parse_action(rec: dict[str, Any], where: str = "action") -> ActionRecord:
    prov = tuple(
        Contribution(int(p["chunk"]), int(p["index"]), float(p.get("weight", 1.0)))
        for p in rec.get("provenance") or []
    )
    return ActionRecord(
        tick=int(_need(rec, "tick", where)),
        episode=int(rec.get("episode", 0)),
        value=np.asarray(_need(rec, "value", where), dtype=np.float64),
        hold=bool(rec.get("hold", False)),
        provenance=prov,
        due=rec.get("due"),
        published=rec.get("published"),
    )


def load_run(run_dir: str | Path) -> RunTrace:
    """Read a run directory (config.yaml, the .jsonl files, summary.json if written)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise TraceFormatError(f"run directory not found: {run_dir}")
    cfg_path = run_dir / "config.yaml"
    if not cfg_path.is_file():
        raise TraceFormatError(f"{run_dir}: no config.yaml (not a run directory?)")
    config = yaml.safe_load(cfg_path.read_text()) or {}
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None

    episodes: dict[int, EpisodeTrace] = {}

    def ep(n: int) -> EpisodeTrace:
        if n not in episodes:
            episodes[n] = EpisodeTrace(n)
        return episodes[n]

    for i, rec in enumerate(_lines(run_dir / TRACE_FILES["chunks"])):
        c = parse_chunk(rec, i, f"{run_dir.name}/chunks.jsonl:{i + 1}")
        ep(c.episode).chunks.append(c)
    for i, rec in enumerate(_lines(run_dir / TRACE_FILES["actions"])):
        if _is_no_command(rec):
            continue
        a = parse_action(rec, f"{run_dir.name}/actions.jsonl:{i + 1}")
        ep(a.episode).actions.append(a)
    for rec in _lines(run_dir / TRACE_FILES["requests"]):
        ep(int(rec.get("episode", 0))).requests.append(rec)
    for rec in _lines(run_dir / TRACE_FILES["observations"]):
        ep(int(rec.get("episode", 0))).observations.append(rec)
    events = _lines(run_dir / TRACE_FILES["events"])
    for e in events:
        if e.get("event") == "episode_end" and "episode" in e:
            ep(int(e["episode"])).result = e
    for e in episodes.values():
        e.actions.sort(key=lambda a: a.tick)
    return RunTrace(run_dir, config, summary, dict(sorted(episodes.items())), events)
