"""`rtvla report RUN_DIR`: continuity, timing and figures of any recorded run (sim or real).

The same metric code as `rtvla eval` on every episode of the run, pooled over episodes, plus
the report's Eq. 1 and Table 1 from the trace (`timing.py`), written as report.md and
report.json, and the local-trajectory figure of the episode with the median max |acc|.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rtvla.evaluation.aggregate import arm_joints, joint_names, resolve_joint
from rtvla.evaluation.continuity import GapSums, episode_continuity
from rtvla.evaluation.timing import eq1_table, render_timing, sensor_delays
from rtvla.evaluation.trace_io import EpisodeTrace, RunTrace, load_run


def _fmt(v: float | None, f: str = ".4f") -> str:
    return "undefined" if v is None else format(v, f)


def continuity_rows(trace: RunTrace, joint: int) -> tuple[list[dict], dict]:
    rows, omega, b, accs = [], None, None, []
    for n, ep in trace.episodes.items():
        if not ep.actions:
            continue
        c = episode_continuity(ep, trace.period)
        dim = c.omega.sum.shape[0]
        arms = arm_joints(dim)
        omega = c.omega if omega is None else omega.add(c.omega)
        b = c.b if b is None else b.add(c.b)
        accs.append(c.max_acc)
        with np.errstate(all="ignore"):
            arm_acc = float(np.nanmax(c.max_acc[arms]))
        rows.append(
            {
                "episode": n,
                "success": (ep.result or {}).get("success"),
                "ticks": len(ep.actions),
                "chunks": len(ep.chunks),
                "n_omega": c.omega.n,
                "n_b": c.b.n,
                "tail_gap": c.omega.mean([joint]),
                "switch_gap": c.b.mean([joint]),
                "max_acc": None if np.isnan(c.max_acc[joint]) else float(c.max_acc[joint]),
                "tail_gap_arms": c.omega.mean(arms),
                "switch_gap_arms": c.b.mean(arms),
                "max_acc_arms": None if np.isnan(arm_acc) else arm_acc,
            }
        )
    if omega is None:
        return rows, {}
    dim = omega.sum.shape[0]
    arms = arm_joints(dim)
    pooled: dict[str, Any] = {
        "n_omega": omega.n,
        "n_b": b.n,
        "tail_gap": omega.mean([joint]),
        "switch_gap": b.mean([joint]),
        "tail_gap_arms": omega.mean(arms),
        "switch_gap_arms": b.mean(arms),
    }
    pj: GapSums = omega
    names = joint_names(dim)
    pooled["per_joint_tail_gap"] = {
        names[j]: (None if pj.n == 0 else float(pj.sum[j] / pj.n)) for j in range(dim)
    }
    pooled["per_joint_switch_gap"] = {
        names[j]: (None if b.n == 0 else float(b.sum[j] / b.n)) for j in range(dim)
    }
    return rows, pooled


def report_run(run_dir: str | Path, out: str | Path | None = None, joint: str = "left_j3") -> dict:
    trace = load_run(run_dir)
    out = Path(out) if out is not None else Path(run_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    dim = next((ep.actions[0].value.shape[0] for ep in trace.episodes.values() if ep.actions), None)
    if dim is None:
        raise ValueError(f"{run_dir}: no published actions in the trace")
    j = resolve_joint(joint, dim)
    jname = joint_names(dim)[j]
    rows, pooled = continuity_rows(trace, j)
    eq1 = eq1_table(trace)
    sensors = sensor_delays(trace)
    doc = {
        "run_dir": str(run_dir),
        "joint": jname,
        "publish_hz": trace.publish_hz,
        "time_scale": trace.time_scale,
        "episodes": rows,
        "pooled": pooled,
        "eq1_ms": eq1,
        "sensors_ms": sensors,
    }
    (out / "report.json").write_text(json.dumps(doc, indent=1))
    lines = [
        f"# Run report: `{run_dir}`",
        "",
        f"Publish {trace.publish_hz:g} Hz (h = {1e3 * trace.period:.2f} ms), time scale "
        f"{trace.time_scale:g}; joint `{jname}` (`{joint}`); arms = mean over arm joints.",
        "",
        "## Continuity per episode (the report's Table 4 quantities)",
        "",
        "| episode | success | ticks | chunks | n(Omega) | n(B) | Tail Gap | Switch Gap | "
        "max acc | arms Tail | arms Switch | arms max acc |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['episode']} | {r['success']} | {r['ticks']} | {r['chunks']} | "
            f"{r['n_omega']} | {r['n_b']} | {_fmt(r['tail_gap'])} | {_fmt(r['switch_gap'])} | "
            f"{_fmt(r['max_acc'], '.1f')} | {_fmt(r['tail_gap_arms'])} | "
            f"{_fmt(r['switch_gap_arms'])} | {_fmt(r['max_acc_arms'], '.1f')} |"
        )
    if pooled:
        lines.append(
            f"| all | - | - | - | {pooled['n_omega']} | {pooled['n_b']} | "
            f"{_fmt(pooled['tail_gap'])} | {_fmt(pooled['switch_gap'])} | - | "
            f"{_fmt(pooled['tail_gap_arms'])} | {_fmt(pooled['switch_gap_arms'])} | - |"
        )
    lines += ["", *render_timing(eq1, sensors), ""]
    with_acc = [r for r in rows if r["max_acc"] is not None]
    if with_acc:
        from rtvla.evaluation.figures import local_trajectory

        with_acc.sort(key=lambda r: r["max_acc"])
        rep = with_acc[len(with_acc) // 2]
        single = RunTrace(
            trace.run_dir,
            trace.config,
            trace.summary,
            {rep["episode"]: trace.episodes[rep["episode"]]},
            trace.events,
        )
        png = local_trajectory(
            single, j, jname, out / "local_trajectory.png", f"episode {rep['episode']}"
        )
        lines += [
            f"Local trajectory (episode {rep['episode']}, median max |acc|): `{png.name}`",
            "",
        ]
    (out / "report.md").write_text("\n".join(lines))
    return doc


__all__ = ["EpisodeTrace", "report_run"]
