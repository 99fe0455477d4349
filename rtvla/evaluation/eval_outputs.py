"""Writes an eval's results: results.json, results.csv, report.md and the PNG figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rtvla.evaluation.aggregate import aggregate, csv_text, joint_names, resolve_joint
from rtvla.evaluation.eval_config import EvalConfig
from rtvla.evaluation.report_md import render


def representative(records: list[dict], joint: int) -> dict | None:
    """The trial whose max |acceleration| of `joint` is the median among trials with a trace."""
    with_trace = [
        r
        for r in records
        if r.get("trace_dir")
        and Path(r["trace_dir"]).is_dir()
        and r["continuity"]["max_acc"][joint] is not None
    ]
    if not with_trace:
        return None
    with_trace.sort(key=lambda r: r["continuity"]["max_acc"][joint])
    return with_trace[len(with_trace) // 2]


def notes_for(res: dict) -> list[str]:
    notes = []
    for m in res["methods"]:
        c = m["continuity"].get("report_joint") if m["continuity"] else None
        if c is not None and c["n_omega"] == 0:
            notes.append(
                f"{m['label']}: no tick where a previous chunk's prediction overlaps the "
                "published action (n(Omega) = 0), so Tail and Switch Gap are undefined."
            )
    return notes


def write_outputs(
    cfg: EvalConfig,
    records: list[dict],
    info: dict,
    out: Path,
    figures: bool = True,
    notes: list[str] | None = None,
) -> dict:
    res = aggregate(cfg, records)
    res["run"] = info
    (out / "results.json").write_text(json.dumps(res, indent=1, default=_json_default))
    (out / "results.csv").write_text(csv_text(cfg, records))
    all_notes = [*(notes or []), *notes_for(res)]
    if figures and records:
        from rtvla.evaluation.figures import continuity_bars, local_trajectory, success_bars
        from rtvla.evaluation.trace_io import load_run

        fig_dir = out / "figures"
        fig_dir.mkdir(exist_ok=True)
        success_bars(res, fig_dir / "success.png")
        continuity_bars(res, fig_dir / "continuity.png")
        dim = len(records[0]["continuity"]["max_acc"])
        j = resolve_joint(cfg.joint, dim)
        for m in cfg.methods:
            rep = representative([r for r in records if r["method"] == m.label], j)
            if rep is None:
                continue
            local_trajectory(
                load_run(rep["trace_dir"]),
                j,
                joint_names(dim)[j],
                fig_dir / f"local_{m.label}.png",
                f"{m.label} ({rep['condition']} trial {rep['trial']})",
            )
    (out / "report.md").write_text(render(res, info, all_notes))
    return res


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(type(v).__name__)
