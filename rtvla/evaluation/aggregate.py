"""Trial records -> the report's tables: success, time, throughput, continuity, timing.

Success rate R = S/N with a 95% Wilson interval, mean time T over all N trials (a failed trial
counts with the time it ran, the task's limit), throughput Q = R * 3600 / T. Continuity pools
|a - tail| over the Omega and B ticks of all of a method's trials (so a trial with many
overlap ticks weighs more), per joint, for the report's joint and averaged over the arm
joints; max |acceleration| is given for the median trial (the report's "representative
trial") and the worst one. Gaps over an empty set are None, with n(Omega) and n(B) beside.
"""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np

from rtvla.evaluation.continuity import EpisodeContinuity, GapSums
from rtvla.evaluation.eval_config import EvalConfig, base_run, method_condition_raw
from rtvla.evaluation.paired import paired_tests
from rtvla.evaluation.success import wilson

ALOHA_ARM_JOINTS = (0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12)


def joint_names(dim: int) -> list[str]:
    if dim == 14:
        from rtvla.robots.mujoco_aloha.scene import JOINT_NAMES

        return list(JOINT_NAMES)
    return [f"j{i}" for i in range(dim)]


def arm_joints(dim: int) -> list[int]:
    return list(ALOHA_ARM_JOINTS) if dim == 14 else list(range(dim))


def resolve_joint(name: str, dim: int) -> int:
    """A joint by name (`left_elbow`) or as the report writes it (`left_j3`: left arm's 3rd)."""
    names = joint_names(dim)
    if name in names:
        return names.index(name)
    arm, _, j = name.partition("_j")
    if j.isdigit() and dim == 14 and arm in ("left", "right"):
        k = int(j) - 1
        if 0 <= k < 6:
            return (0 if arm == "left" else 7) + k
    raise ValueError(f"joint {name!r}: not one of {names} nor left_jN/right_jN (N = 1..6)")


def success_block(recs: list[dict]) -> dict[str, Any]:
    n = len(recs)
    s = sum(1 for r in recs if r["success"])
    lo, hi = wilson(s, n)
    times = [r["elapsed_s"] for r in recs if r.get("elapsed_s") is not None]
    t_all = float(np.mean(times)) if times else None
    ok_times = [r["elapsed_s"] for r in recs if r["success"]]
    rate = s / n if n else None
    return {
        "successes": s,
        "n": n,
        "rate": rate,
        "wilson": [lo, hi],
        "mean_time_s": t_all,
        "mean_success_time_s": float(np.mean(ok_times)) if ok_times else None,
        "throughput_per_h": (rate * 3600 / t_all) if rate is not None and t_all else None,
    }


def continuity_block(recs: list[dict], joint: int) -> dict[str, Any]:
    conts = [EpisodeContinuity.from_json(r["continuity"]) for r in recs]
    if not conts:
        return {}
    dim = conts[0].omega.sum.shape[0]
    omega, b = GapSums.zeros(dim), GapSums.zeros(dim)
    for c in conts:
        omega, b = omega.add(c.omega), b.add(c.b)
    arms = arm_joints(dim)
    acc = np.array([c.max_acc for c in conts])  # (trials, D)

    def acc_stats(cols: list[int]) -> dict[str, float | None]:
        per_trial = acc[:, cols]
        with np.errstate(all="ignore"):
            trial_max = np.nanmax(per_trial, axis=1) if per_trial.size else np.array([])
        trial_max = trial_max[~np.isnan(trial_max)]
        if trial_max.size == 0:
            return {"median_trial": None, "worst_trial": None}
        return {
            "median_trial": float(np.median(trial_max)),
            "worst_trial": float(trial_max.max()),
        }

    def gaps(cols: list[int]) -> dict[str, Any]:
        return {
            "tail_gap": omega.mean(cols),
            "switch_gap": b.mean(cols),
            "n_omega": omega.n,
            "n_b": b.n,
            "max_acc": acc_stats(cols),
        }

    names = joint_names(dim)
    return {
        "joint": names[joint],
        "report_joint": gaps([joint]),
        "arm_mean": gaps(arms),
        "per_joint": {names[j]: gaps([j]) for j in range(dim)},
    }


def timing_block(recs: list[dict]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("T_model", "T_roundtrip", "T_queue"):
        vals = [r["timing"].get(key) for r in recs if r.get("timing")]
        vals = [v for v in vals if v is not None]
        out[key + "_ms"] = float(np.mean(vals)) * 1e3 if vals else None
    delays = [r.get("delay_realized") for r in recs if r.get("delay_realized") is not None]
    out["delay_realized_ticks"] = float(np.mean(delays)) if delays else None
    out["requests_per_trial"] = float(np.mean([r["requests"] for r in recs])) if recs else None
    return out


def aggregate(cfg: EvalConfig, records: list[dict]) -> dict[str, Any]:
    """results.json's body (without run info)."""
    dim = None
    for r in records:
        dim = len(r["continuity"]["max_acc"])
        break
    joint = resolve_joint(cfg.joint, dim) if dim else 0
    methods = []
    base = base_run(cfg)
    for m in cfg.methods:
        mine = [r for r in records if r["method"] == m.label]
        resolved = method_condition_raw(base, m, cfg.conditions[0])
        rates = dict(resolved.get("rates") or {})
        scale = (resolved.get("resample") or {}).get("time_scale")
        row = {
            "label": m.label,
            "paper": m.paper,
            "strategy": m.strategy.name,
            "sampler": m.sampler.name if m.sampler else None,
            "nfe": m.nfe_value,
            "rates": rates,
            "time_scale": scale,
            "set": m.set,
            **success_block(mine),
            "continuity": continuity_block(mine, joint),
            "timing": timing_block(mine),
            "by_condition": {
                c.name: success_block([r for r in mine if r["condition"] == c.name])
                for c in cfg.conditions
            },
        }
        methods.append(row)
    ref = next((x for x in methods if x["label"] == cfg.baseline_label), None)
    for row in methods:
        t, t0 = row["timing"]["T_model_ms"], ref["timing"]["T_model_ms"] if ref else None
        row["timing"]["speedup_vs_baseline"] = (t0 / t) if t and t0 else None
    return {
        "name": cfg.name,
        "baseline": cfg.baseline_label,
        "joint": cfg.joint,
        "conditions": [c.name for c in cfg.conditions],
        "trials_per_condition": cfg.trials,
        "methods": methods,
        "paired": paired_tests(records, [m.label for m in cfg.methods]),
    }


CSV_FIELDS = [
    "method",
    "condition",
    "trial",
    "seed",
    "success",
    "reward",
    "elapsed_s",
    "end_reason",
    "ticks_published",
    "holds",
    "chunks",
    "requests",
    "n_omega",
    "n_b",
    "tail_gap_joint",
    "switch_gap_joint",
    "max_acc_joint",
    "tail_gap_arms",
    "switch_gap_arms",
    "max_acc_arms",
    "T_model_ms",
    "wall_s",
]


def csv_text(cfg: EvalConfig, records: list[dict]) -> str:
    """results.csv: one row per trial."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    for r in records:
        c = EpisodeContinuity.from_json(r["continuity"])
        dim = c.omega.sum.shape[0]
        j, arms = resolve_joint(cfg.joint, dim), arm_joints(dim)
        with np.errstate(all="ignore"):
            acc_arms = float(np.nanmax(c.max_acc[arms])) if dim else float("nan")
        t_model = (r.get("timing") or {}).get("T_model")
        w.writerow(
            {
                **{k: r.get(k) for k in CSV_FIELDS if k in r},
                "n_omega": c.omega.n,
                "n_b": c.b.n,
                "tail_gap_joint": c.omega.mean([j]),
                "switch_gap_joint": c.b.mean([j]),
                "max_acc_joint": None if np.isnan(c.max_acc[j]) else float(c.max_acc[j]),
                "tail_gap_arms": c.omega.mean(arms),
                "switch_gap_arms": c.b.mean(arms),
                "max_acc_arms": None if np.isnan(acc_arms) else acc_arms,
                "T_model_ms": None if t_model is None else t_model * 1e3,
            }
        )
    return buf.getvalue()
