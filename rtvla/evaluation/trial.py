"""One evaluation trial: one episode of one method under one condition, in virtual time.

`run_trial` is what a worker process or a Ray task executes: it validates the trial's run
config, runs the agent (its trace into `trace_dir`), and reduces the trace to the trial's
record (success, time, continuity sums, timing). The record is plain JSON, so the same trial
gives the same record wherever it ran.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class TrialSpec:
    method: str
    condition: str
    trial: int
    seed: int
    raw: dict[str, Any]  # the trial's run config (raw mapping)
    config_hash: str
    trace_dir: str | None  # None: a temporary directory, removed afterwards
    cwd: str | None = None  # relative paths in `raw` (checkpoints) are relative to this

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.method, self.condition, self.trial)


class TrialInterrupted(RuntimeError):
    """The trial's run was stopped by a signal before its episode ended."""


TIMING_KEYS = ("T_pre", "T_up", "T_model", "T_down", "T_queue", "T_roundtrip")


def _mean(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def reduce_trace(run_dir: Path) -> dict[str, Any]:
    """The trial's metrics from its trace (one episode)."""
    from rtvla.evaluation.continuity import episode_continuity
    from rtvla.evaluation.trace_io import load_run

    trace = load_run(run_dir)
    if len(trace.episodes) != 1:
        raise ValueError(f"{run_dir}: expected one episode, found {sorted(trace.episodes)}")
    (ep,) = trace.episodes.values()
    cont = episode_continuity(ep, trace.period)
    result = ep.result or {}
    holds = sum(1 for a in ep.actions if a.hold)
    return {
        "success": bool(result.get("success", False)),
        "reward": result.get("reward"),
        "elapsed_s": result.get("elapsed_s"),
        "end_reason": result.get("reason"),
        "continuity": cont.to_json(),
        "ticks_published": len(ep.actions),
        "holds": holds,
        "chunks": len(ep.chunks),
        "requests": len(ep.requests),
        "timing": {k: _mean([r.get(k) for r in ep.requests]) for k in TIMING_KEYS},
        "delay_realized": _mean([c.delay_realized for c in ep.chunks]),
        "publish_hz": trace.publish_hz,
        "time_scale": trace.time_scale,
    }


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Run one trial and return its record (raises if the run stopped by an error)."""
    import structlog
    import torch

    from rtvla import logs
    from rtvla.config.loading import validate
    from rtvla.runtime.agent import Agent

    torch.set_num_threads(1)
    if spec.cwd and Path(spec.cwd).is_dir() and Path.cwd() != Path(spec.cwd):
        os.chdir(spec.cwd)  # a Ray worker starts elsewhere; the config's paths are the driver's
    cfg = validate(spec.raw)
    logs.configure("console", "warning")
    tmp = None
    if spec.trace_dir is None:
        tmp = tempfile.mkdtemp(prefix="rtvla-trial-")
        run_dir = Path(tmp) / "trace"
    else:
        run_dir = Path(spec.trace_dir)
        if run_dir.exists():  # a trial interrupted mid-run: start its trace afresh
            shutil.rmtree(run_dir)
        run_dir.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        result = Agent(cfg, run_dir=run_dir).run()
        wall = time.perf_counter() - start
        structlog.reset_defaults()
        if result.stop_reason.startswith("signal"):
            # stopped by Ctrl-C or SIGTERM mid-episode: not a finished trial, keep no record
            raise TrialInterrupted(
                f"trial {spec.method}/{spec.condition}/{spec.trial}: {result.stop_reason}"
            )
        if result.error:
            raise RuntimeError(
                f"trial {spec.method}/{spec.condition}/{spec.trial}: run stopped by an error: "
                f"{result.error}"
            )
        record = reduce_trace(run_dir)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    record.update(
        {
            "method": spec.method,
            "condition": spec.condition,
            "trial": spec.trial,
            "seed": spec.seed,
            "config_hash": spec.config_hash,
            "trace_dir": spec.trace_dir,
            "wall_s": wall,
        }
    )
    return record
