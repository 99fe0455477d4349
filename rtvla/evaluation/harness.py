"""The evaluation harness: plan the trials, skip the finished ones, run the rest, keep records.

Each finished trial is one JSON file `trials/<method>/<condition>/<trial>.json`, written
atomically (temp file + rename) by the driver as soon as the trial returns, so an interrupted
eval loses only the trials that were running. On restart a record is reused when its
`config_hash` matches the trial's run config; otherwise the trial runs again. Each record
carries the code revision that ran it (`code_revision`), and the run info names the other
revisions of reused records, since a config hash does not cover the code.

Backends: `local` runs trials in spawned worker processes (one torch thread each); `ray` runs
the same `run_trial` as Ray tasks on an existing cluster. Both give the same records for the
same seeds: trials run in virtual time and depend on nothing but their run config.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from rtvla.evaluation.eval_config import (
    EvalConfig,
    base_run,
    config_hash,
    method_condition_raw,
    trial_raw,
    trial_seed,
    validate_all,
)
from rtvla.evaluation.trial import TrialSpec, run_trial
from rtvla.model.checkpoint import git_revision


def trial_path(out: Path, method: str, condition: str, trial: int) -> Path:
    return out / "trials" / method / condition / f"{trial:04d}.json"


def plan(cfg: EvalConfig, out: Path, root: Path | None = None) -> list[TrialSpec]:
    """Every (method, condition, trial) of the config, trial-major so early results span all."""
    base = base_run(cfg, root)
    digests: dict[str, str] = {}
    specs = []
    for t in range(cfg.trials):
        for ci, cond in enumerate(cfg.conditions):
            for m in cfg.methods:
                mc = method_condition_raw(base, m, cond)
                seed = trial_seed(cfg, ci, t)
                raw = trial_raw(mc, seed)
                trace = out / "traces" / m.label / cond.name / f"{t:04d}"
                specs.append(
                    TrialSpec(
                        m.label,
                        cond.name,
                        t,
                        seed,
                        raw,
                        config_hash(raw, digests),
                        str(trace.resolve()) if cfg.keep_traces else None,
                        str(Path.cwd()),
                    )
                )
    return specs


def write_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


def load_record(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def split_done(specs: list[TrialSpec], out: Path) -> tuple[list[dict], list[TrialSpec]]:
    """(records kept from an earlier run, trials still to run)."""
    done, todo = [], []
    for s in specs:
        rec = load_record(trial_path(out, s.method, s.condition, s.trial))
        if rec is not None and rec.get("config_hash") == s.config_hash:
            done.append(rec)
        else:
            todo.append(s)
    return done, todo


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


def run_local(specs: list[TrialSpec], workers: int) -> Iterator[dict]:
    """Yield records as trials finish, in spawned worker processes."""
    if not specs:
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(workers, len(specs)), mp_context=ctx, initializer=_init_worker
    ) as pool:
        pending = {pool.submit(run_trial, s) for s in specs}
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    yield f.result()
        finally:
            for f in pending:
                f.cancel()


def run_ray(specs: list[TrialSpec], address: str | None, workers: int) -> Iterator[dict]:
    """Yield records as Ray tasks finish, on the cluster at `address` (None: RAY_ADDRESS or a
    local one started by `ray.init`)."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("--backend ray needs Ray: pip install 'rtvla[ray]'") from exc
    if not specs:
        return
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, log_to_driver=False, include_dashboard=False)
    task = ray.remote(num_cpus=1)(run_trial)
    try:
        pending = [task.remote(s) for s in specs]
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                yield ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def run_eval(
    cfg: EvalConfig,
    out: Path,
    root: Path | None = None,
    on_record: Callable[[dict, int, int], None] | None = None,
    on_start: Callable[[int, int], None] | None = None,
) -> tuple[list[dict], dict]:
    """Validate everything, run the missing trials, return (all records, run info).

    `on_start(to_run, reused)` is called once the plan is known, `on_record(record, done,
    to_run)` after each finished trial (progress)."""
    validate_all(cfg, root)  # fails before anything runs, naming method and condition
    out.mkdir(parents=True, exist_ok=True)
    specs = plan(cfg, out, root)
    done, todo = split_done(specs, out)
    revision = git_revision()
    start = time.perf_counter()
    records = list(done)
    if on_start is not None:
        on_start(len(todo), len(done))
    if cfg.backend == "ray":
        stream = run_ray(todo, cfg.ray_address, cfg.workers)
    else:
        stream = run_local(todo, cfg.workers)
    for rec in stream:
        rec["code_revision"] = revision
        write_atomic(trial_path(out, rec["method"], rec["condition"], rec["trial"]), rec)
        records.append(rec)
        if on_record is not None:
            on_record(rec, len(records) - len(done), len(todo))
    info = {
        "trials": len(specs),
        "reused": len(done),
        "ran": len(todo),
        "wall_s": time.perf_counter() - start,
        "backend": cfg.backend,
        "workers": cfg.workers,
        "code_revision": revision,
        # reused trials ran earlier, perhaps on other code: name every revision they came from
        "reused_revisions": sorted(
            {r.get("code_revision") or "unknown" for r in done} - {revision or "unknown"}
        ),
    }
    order = {s.key: i for i, s in enumerate(specs)}
    records.sort(key=lambda r: order.get((r["method"], r["condition"], r["trial"]), 1 << 30))
    return records, info
