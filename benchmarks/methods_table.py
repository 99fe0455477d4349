"""The quick per-method table for issue 10 from an `rtvla eval` output directory.

    rtvla eval configs/methods/eval_table.yaml --no-figures      # -> runs/eval/methods_table
    python benchmarks/methods_table.py runs/eval/methods_table

Per method, over every trial (3 cube conditions x 10 paired seeds): success S/N, mean
episode time (a failure counts with its time limit, as `rtvla eval` does), Tail Gap and Switch
Gap on `left_j3` pooled over all trials' overlap / handover ticks, max |acceleration| on
`left_j3` and averaged over the 12 arm joints (median trial, the report's "representative"
one), and inference calls per second of episode time. Reads the per-trial records
(`trials/<method>/<condition>/<trial>.json`). Each chunk's `start_tick` in the trace is the
tick its action 0 is for (VLASH's plan says k0 + d), so the gaps are `rtvla eval`'s own.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from rtvla.evaluation.aggregate import arm_joints, resolve_joint
from rtvla.evaluation.continuity import EpisodeContinuity, GapSums

ORDER = [
    "sync",
    "naive_async",
    "temporal_ensembling",
    "temporal_smoothing",
    "rtc",
    "training_time_rtc",
    "legato",
    "vlash",
]


def load(out: Path) -> dict[str, list[dict]]:
    """Per-trial records by method."""
    by_method: dict[str, list[dict]] = {}
    for path in sorted((out / "trials").glob("*/*/*.json")):
        rec = json.loads(path.read_text())
        by_method.setdefault(path.parts[-3], []).append(rec)
    if not by_method:
        raise SystemExit(f"no trial records under {out / 'trials'}")
    return by_method


def fmt(x: float | None, spec: str) -> str:
    return "undefined" if x is None or np.isnan(x) else format(x, spec)


def row(method: str, recs: list[dict], joint_name: str) -> str:
    conts = [EpisodeContinuity.from_json(r["continuity"]) for r in recs]
    dim = conts[0].max_acc.shape[0]
    j, arms = resolve_joint(joint_name, dim), arm_joints(dim)
    omega, b = GapSums.zeros(dim), GapSums.zeros(dim)
    for c in conts:
        omega, b = omega.add(c.omega), b.add(c.b)
    acc = np.array([c.max_acc for c in conts])
    acc_joint = float(np.nanmedian(acc[:, j]))
    acc_arms = float(np.nanmedian(np.nanmean(acc[:, arms], axis=1)))
    wins = sum(bool(r["success"]) for r in recs)
    times = [r["elapsed_s"] for r in recs]
    calls = [r["requests"] / r["elapsed_s"] for r in recs if r["elapsed_s"]]
    conditions = len({r.get("condition") for r in recs})
    return (
        f"| {method} | {wins}/{len(recs)} | {np.mean(times):.2f} | "
        f"{fmt(omega.mean([j]), '.4f')} | {fmt(b.mean([j]), '.4f')} | "
        f"{acc_joint:.1f} | {acc_arms:.1f} | {np.mean(calls):.2f} | {conditions} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("out", type=Path, help="an rtvla eval output directory")
    ap.add_argument("--joint", default="left_j3")
    args = ap.parse_args(argv)
    by_method = load(args.out)
    j = args.joint
    print(
        f"| method | success | mean time s | Tail Gap {j} | Switch Gap {j} | "
        f"max acc {j} rad/s^2 | max acc, mean over arm joints | inference calls/s | conditions |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for method in sorted(by_method, key=lambda m: [*ORDER, m].index(m)):
        print(row(method, by_method[method], j))
    return 0


if __name__ == "__main__":
    sys.exit(main())
