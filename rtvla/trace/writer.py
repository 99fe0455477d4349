"""Writes the run directory: resolved config, JSON-lines records, summary.

Every line is written whole and flushed at once, so a run stopped by a signal leaves files
whose every line parses. Lines are encoded with orjson: the writer runs on the event loop beside
the publisher, and `json` took 0.36 ms for one 50x14 chunk (orjson: a tenth of that), enough to
make a 500 Hz tick late.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path
from typing import IO, Any

import numpy as np
import orjson
import yaml

from rtvla.core.types import Chunk, Observation, PublishedAction

TRACE_FILES = {
    "observations": "observations.jsonl",
    "requests": "requests.jsonl",
    "chunks": "chunks.jsonl",
    "actions": "actions.jsonl",
    "events": "events.jsonl",
}


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS | orjson.OPT_APPEND_NEWLINE


def _fallback(value: Any) -> Any:
    """What orjson does not encode itself: non-contiguous or odd-dtype arrays, numpy scalars."""
    if isinstance(value, np.ndarray | np.generic):
        return _plain(value)
    raise TypeError(f"cannot write {type(value).__name__} to the trace")


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


class TraceWriter:
    """Trace records for one run. With `run_dir=None` it records nothing (trace disabled)."""

    def __init__(self, run_dir: Path | None, clock_now=None, on_failure=None) -> None:
        self.run_dir = run_dir
        self._files: dict[str, IO[bytes]] = {}
        self._good: dict[str, int] = {}  # bytes of each file known to be whole lines
        self._now = clock_now or (lambda: float("nan"))
        self.failure: str | None = None
        self.on_failure = on_failure
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
            for kind, name in TRACE_FILES.items():
                # Unbuffered: each line is one write, so a refused write leaves no bytes
                # waiting in a buffer, and the file can be cut back to whole lines.
                self._files[kind] = open(run_dir / name, "wb", buffering=0)  # noqa: SIM115
                self._good[kind] = 0

    @property
    def enabled(self) -> bool:
        return self.run_dir is not None

    def write(self, kind: str, record: dict[str, Any]) -> None:
        """Append one line. If the disk refuses it (full, quota, file size limit), the partial
        line is cut off, nothing more is written, and `on_failure` is told: every line
        already in the files still parses."""
        f = self._files.get(kind)
        if f is None or self.failure is not None:
            return
        line = orjson.dumps(record, default=_fallback, option=_ORJSON_OPTIONS)
        try:
            view = memoryview(line)
            while view:  # a raw write may take fewer bytes than offered
                view = view[f.write(view) :]
        except OSError as exc:
            self._fail(kind, exc)
            return
        self._good[kind] += len(line)

    def _fail(self, kind: str, exc: OSError) -> None:
        self.failure = f"writing {TRACE_FILES[kind]} failed: {exc}"
        for name, f in self._files.items():
            with contextlib.suppress(OSError):
                os.ftruncate(f.fileno(), self._good[name])  # drop a half-written line
        if self.on_failure is not None:
            self.on_failure(self.failure)

    def write_config(self, resolved: dict[str, Any]) -> None:
        if self.run_dir is not None:
            (self.run_dir / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))

    def write_summary(self, summary: dict[str, Any]) -> None:
        """Atomically; on a full disk the old summary (or none) stays, never half of one."""
        if self.run_dir is not None:
            tmp = self.run_dir / "summary.json.tmp"
            try:
                tmp.write_text(json.dumps(_plain(summary), indent=2))
                tmp.replace(self.run_dir / "summary.json")
            except OSError as exc:
                tmp.unlink(missing_ok=True)
                self.failure = self.failure or f"writing summary.json failed: {exc}"

    def event(self, kind: str, **fields: Any) -> None:
        self.write("events", {"t": self._now(), "event": kind, **fields})

    def observation(self, obs: Observation, episode: int) -> None:
        if not self.enabled:
            return
        self.write(
            "observations",
            {
                "seq": obs.seq,
                "episode": episode,
                "stamp": obs.stamp,
                "received": obs.received,
                "state": obs.state,
                "sensor_stamps": obs.sensor_stamps,
                "true_times": obs.true_times,
                "images": {k: list(v.shape) for k, v in obs.images.items()},
                "extras": obs.extras,
            },
        )

    def chunk(
        self,
        chunk: Chunk,
        episode: int,
        placements: list[int | None],
        delay_estimated: int | None = None,
        positions: Any = None,
    ) -> None:
        """`actions[j]` is the prediction for tick `start_tick + j`; `ticks[j]` is where the
        strategy placed it (null: not placed). `model_actions` and `positions` (grid index ->
        action index) appear only when the chunk was resampled onto the publish grid."""
        if not self.enabled:
            return
        record = {
            "chunk": chunk.chunk_id,
            "request": chunk.request_id,
            "episode": episode,
            "obs_seq": chunk.obs_seq,
            "obs_stamp": chunk.obs_stamp,
            "start_tick": chunk.start_tick,
            "k0": chunk.k0,
            "ready_tick": chunk.ready_tick,
            "delay": chunk.delay,
            "delay_estimated": delay_estimated,
            "delay_realized": chunk.delay,
            "ticks": placements,
            "actions": chunk.actions,
            "action_period": chunk.action_period,
            "publish_period": chunk.publish_period,
        }
        model = chunk.model_actions
        if model is not None and not np.array_equal(model, chunk.actions):
            record["model_actions"] = model
            record["positions"] = positions
        self.write("chunks", record)

    def action(self, action: PublishedAction, episode: int) -> None:
        if not self.enabled:
            return
        self.write(
            "actions",
            {
                "tick": action.tick,
                "episode": episode,
                "due": action.due,
                "published": action.published,
                "lateness": action.lateness,
                "hold": action.hold,
                "value": action.value,
                "provenance": [c.to_json() for c in action.provenance],
                "clipped": list(action.clipped),
            },
        )

    def ticks_unpublished(self, kind: str, first: int, count: int, episode: int) -> None:
        """A run of ticks that got no command: `missed` (woke too late), `no_command` (nothing
        valid to send yet) or `between_episodes` (the robot was being reset)."""
        if count > 0:
            self.event(kind, first=first, count=count, episode=episode)

    def discard(self) -> None:
        """Close and remove what this writer created (a run refused at start-up)."""
        self.close()
        if self.run_dir is None:
            return
        for name in [*TRACE_FILES.values(), "config.yaml"]:
            (self.run_dir / name).unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            self.run_dir.rmdir()  # only if nothing else is in it

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()


def read_trace(run_dir: str | Path, kind: str) -> list[dict[str, Any]]:
    """Read one record kind back; every line must parse."""
    path = Path(run_dir) / TRACE_FILES[kind]
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]
