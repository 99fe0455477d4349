"""PNG figures of the report's kind: a local trajectory per method, success and continuity bars.

The local-trajectory plot (the report's Figs. local_*): position, velocity and acceleration of
one joint over a window; each published chunk in its own colour, the previous chunk's predicted
tail dotted black, inference intervals (request sent -> reply) shaded grey, handovers as dashed
vertical lines.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rtvla.evaluation.continuity import derivatives, handovers
from rtvla.evaluation.trace_io import RunTrace


def pick_window(times: np.ndarray, acc: np.ndarray, seconds: float) -> tuple[float, float]:
    """The window centred on the largest |acceleration|, kept inside the episode."""
    if times.size == 0:
        return (0.0, seconds)
    finite = np.where(np.isnan(acc), -np.inf, np.abs(acc))
    centre = times[int(np.argmax(finite))] if np.isfinite(finite).any() else times[0]
    lo = max(times[0], centre - seconds / 2)
    hi = min(times[-1], lo + seconds)
    lo = max(times[0], hi - seconds)
    return (float(lo), float(hi))


def local_trajectory(
    trace: RunTrace, joint: int, joint_name: str, out: Path, title: str, seconds: float = 5.0
) -> Path:
    (ep,) = list(trace.episodes.values())[:1]
    h = handovers(ep)
    period = trace.period
    t = h.ticks * period
    vel, acc = derivatives(h.ticks, h.values, period)
    lo, hi = pick_window(t, acc[:, joint], seconds)
    sel = (t >= lo) & (t <= hi)
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    series = (h.values[:, joint], vel[:, joint], acc[:, joint])
    ylabels = ("position rad", "velocity rad/s", "acceleration rad/s^2")
    cmap = plt.get_cmap("tab10")
    chunk_ids = sorted({c for c in h.current if c is not None})
    colour = {c: cmap(i % 10) for i, c in enumerate(chunk_ids)}
    cur = np.array([-1 if c is None else c for c in h.current])
    for ax, y, lab in zip(axes, series, ylabels, strict=True):
        ax.plot(t[sel], y[sel], color="0.8", lw=0.8, zorder=1)
        for c in chunk_ids:
            mask = sel & (cur == c)
            if mask.any():
                ax.plot(t[mask], y[mask], ".-", ms=2, lw=1.2, color=colour[c], zorder=2)
        ax.set_ylabel(lab)
        for r in ep.requests:
            s, e = r.get("sent"), r.get("received")
            if s is not None and e is not None and e >= lo and s <= hi:
                ax.axvspan(max(s, lo), min(e, hi), color="0.85", zorder=0)
        for k in h.ticks[sel & h.in_b]:
            ax.axvline(k * period, color="k", ls="--", lw=0.7, zorder=3)
    tail = h.tail[:, joint]
    mask = sel & ~np.isnan(tail)
    axes[0].plot(t[mask], tail[mask], "k:", lw=1.2, label="previous chunk's tail", zorder=4)
    if mask.any():
        axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(f"{title}: {joint_name}, {lo:.1f}-{hi:.1f} s")
    axes[-1].set_xlabel("time s")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def success_bars(res: dict, out: Path) -> Path:
    labels = [m["label"] for m in res["methods"]]
    rate = np.array([m["rate"] or 0.0 for m in res["methods"]])
    lo = np.array([m["wilson"][0] for m in res["methods"]])
    hi = np.array([m["wilson"][1] for m in res["methods"]])
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(labels)), 4))
    err = np.clip([rate - lo, hi - rate], 0.0, None)  # float rounding at 0 and 1
    ax.bar(labels, rate, yerr=err, capsize=4, color="tab:blue")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95% Wilson)")
    ax.set_title(f"{res['name']}: success")
    ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def continuity_bars(res: dict, out: Path) -> Path:
    labels = [m["label"] for m in res["methods"]]

    def get(m: dict, key: str) -> float:
        c = m["continuity"].get("report_joint") if m["continuity"] else None
        if c is None:
            return np.nan
        v = c["max_acc"]["median_trial"] if key == "max_acc" else c[key]
        return np.nan if v is None else v

    fig, axes = plt.subplots(1, 3, figsize=(max(10, 2.4 * len(labels)), 4))
    for ax, key, name in zip(
        axes,
        ("tail_gap", "switch_gap", "max_acc"),
        ("Tail Gap rad", "Switch Gap rad", "max |acc| rad/s^2 (median trial)"),
        strict=True,
    ):
        vals = np.array([get(m, key) for m in res["methods"]])
        ax.bar(labels, np.nan_to_num(vals), color="tab:orange")
        for i, v in enumerate(vals):
            if np.isnan(v):
                ax.text(i, 0, "undef.", ha="center", va="bottom", fontsize=7, rotation=90)
        ax.set_title(f"{name}, {res['joint']}")
        ax.tick_params(axis="x", rotation=40)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
