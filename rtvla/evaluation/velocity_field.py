"""Stage heterogeneity of the velocity field (the report, sec. 4.1).

For N-NFE Euler sampling, with v_k the velocity of evaluation k (H x D, normalized action
space):  r_k = ||v_k||_F / sqrt(H D)  and  theta_k = angle(v_k, v_{k-1}) in degrees,
k = 2..N, each averaged over evaluation windows (fixed model, condition and initial noise per
window). `RecordingSampler` wraps any sampler and keeps the network velocities of each call.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rtvla.flow.integrate import FlowStep, SamplerHooks, VelocityFn
from rtvla.interfaces.sampler import Sampler


class RecordingSampler(Sampler):
    """Delegates to `inner` and records every velocity it is handed, per call.

    The recorded values are the network's velocities before any clip the sampler applies
    (the Euler sampler has none), taken from the first item of the batch.
    """

    def __init__(self, inner: Sampler) -> None:
        super().__init__(inner.params)
        self.inner = inner
        self.calls: list[list[np.ndarray]] = []

    def steps(self) -> list[FlowStep]:
        return self.inner.steps()

    @property
    def clip(self) -> float | None:
        return self.inner.clip

    def sample(self, velocity: VelocityFn, x1, hooks: SamplerHooks | None = None):
        record: list[np.ndarray] = []

        def recorded(x: Any, t: float, s: float) -> Any:
            v = velocity(x, t, s)
            arr = v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)
            record.append(np.asarray(arr[0] if arr.ndim == 3 else arr, dtype=np.float64))
            return v

        out = self.inner.sample(recorded, x1, hooks)
        self.calls.append(record)
        return out

    def describe(self) -> dict:
        return self.inner.describe()


def rms_and_angles(velocities: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """r_k for k = 1..N and theta_k (deg) for k = 2..N of one sampling trajectory."""
    if not velocities:
        raise ValueError("no velocities recorded")
    flat = np.stack([np.asarray(v, dtype=np.float64).reshape(-1) for v in velocities])
    norms = np.linalg.norm(flat, axis=1)
    rms = norms / np.sqrt(flat.shape[1])
    dots = (flat[1:] * flat[:-1]).sum(1)
    denom = norms[1:] * norms[:-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.where(denom > 0, dots / denom, np.nan)
    angles = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return rms, angles


def summarize(trajectories: list[list[np.ndarray]]) -> dict:
    """Mean and std over windows of r_k and theta_k; every trajectory must have N steps."""
    if not trajectories:
        raise ValueError("no sampling trajectories to summarize")
    lengths = {len(t) for t in trajectories}
    if len(lengths) != 1:
        raise ValueError(f"trajectories have different numbers of steps: {sorted(lengths)}")
    pairs = [rms_and_angles(t) for t in trajectories]
    r = np.stack([p[0] for p in pairs])
    theta = np.stack([p[1] for p in pairs])
    return {
        "steps": int(r.shape[1]),
        "windows": int(r.shape[0]),
        "r_mean": r.mean(0).tolist(),
        "r_std": r.std(0).tolist(),
        "theta_deg_mean": np.nanmean(theta, 0).tolist() if theta.shape[1] else [],
        "theta_deg_std": np.nanstd(theta, 0).tolist() if theta.shape[1] else [],
    }


def plot(summary: dict, path: str | Path, title: str = "") -> Path:
    """r_k (left) and theta_k (right) against the evaluation index k, mean +- std band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = summary["steps"]
    k = np.arange(1, n + 1)
    r_mean, r_std = np.asarray(summary["r_mean"]), np.asarray(summary["r_std"])
    th_mean = np.asarray(summary["theta_deg_mean"])
    th_std = np.asarray(summary["theta_deg_std"])
    fig, (ax_r, ax_t) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    ax_r.plot(k, r_mean, "o-", color="tab:blue")
    ax_r.fill_between(k, r_mean - r_std, r_mean + r_std, color="tab:blue", alpha=0.2)
    ax_r.set_xlabel("evaluation k")
    ax_r.set_ylabel("velocity RMS $r_k$")
    ax_r.set_xticks(k)
    ax_r.grid(alpha=0.3)
    if len(th_mean):
        kt = k[1:]
        ax_t.plot(kt, th_mean, "o-", color="tab:orange")
        ax_t.fill_between(kt, th_mean - th_std, th_mean + th_std, color="tab:orange", alpha=0.2)
        ax_t.set_xticks(kt)
    ax_t.set_xlabel("evaluation k")
    ax_t.set_ylabel(r"angle $\theta_k$ to $v_{k-1}$ (deg)")
    ax_t.grid(alpha=0.3)
    fig.suptitle(title or f"velocity field, {n}-NFE Euler, {summary['windows']} windows")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def format_side_by_side(summaries: dict[str, dict]) -> list[str]:
    """r_k and theta_k of several models' summaries in one table, a column pair per model
    (the report's premise: a fine-tuned VLA's field turns sharply at the last steps)."""
    if not summaries:
        raise ValueError("no velocity-field summaries to compare")
    steps = {s["steps"] for s in summaries.values()}
    if len(steps) != 1:
        raise ValueError(f"the summaries have different step counts: {sorted(steps)}")
    n = steps.pop()
    names = list(summaries)
    width = max(max(len(x) for x in names), 15)
    lines = [
        f"velocity field, {n}-NFE Euler (normalized action space), mean over windows: "
        + ", ".join(f"{k} {s['windows']} windows" for k, s in summaries.items()),
        "  k  " + "  ".join(f"{name:>{width}}" for name in names),
        "     " + "  ".join(f"{'r_k   theta_k':>{width}}" for _ in names),
    ]
    for i in range(n):
        cells = []
        for s in summaries.values():
            theta = f"{s['theta_deg_mean'][i - 1]:7.2f}" if i > 0 else "      -"
            cells.append(f"{s['r_mean'][i]:.3f} {theta}".rjust(width))
        lines.append(f"  {i + 1:<3d}" + "  ".join(cells))
    return lines
