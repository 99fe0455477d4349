"""Integration error: how far each sampler's chunk lies from the model's own ODE solution.

Error against the recorded actions mixes two things: how well the model learned the data, and
how well a sampler integrates the model's velocity field. A few-step sampler can score a lower
data error by collapsing towards the conditional mean. This analysis isolates the second part:
for the same initial noise, each sampler's chunk is compared with a high-NFE Euler solution of
the same model (Euler-100 by default; Euler-200 from the same noise checks that the reference
itself has converged). Errors are in the model's normalized action units (each action
dimension divided by the checkpoint's action std), the mean absolute difference over the whole
chunk, per frame (averaged over the draws) and overall.

`LocalVelocityGrid` is the ablation of the report's two-stage sampler: the same 1 -> tau -> 0
grid with the plain local velocity (s = t) at the second step instead of the learned jump to
s = 0, so the learned shortcut's contribution is the difference between the two rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.integrate import FlowStep
from rtvla.interfaces.sampler import Sampler


class IntegrationConfig(BaseModel):
    """Which frames and draws the integration-error analysis runs on."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = False
    reference_steps: int = Field(100, ge=2, description="Euler NFE of the reference solution")
    check_steps: int | None = Field(
        200, ge=2, description="a finer Euler solution from the same noise (None: no check)"
    )
    windows: int = Field(64, ge=1, description="evenly spaced among the evaluated windows")
    draws: int = Field(4, ge=1, description="noise seeds per frame")
    local_ablation: bool = Field(
        True, description="add each two_stage row's grid with the plain local velocity"
    )


def integration_seed(seed: int, window: int, draw: int) -> int:
    """Noise per (frame, draw), apart from the main evaluation's and the spread analysis'."""
    return (2**41 + seed * 1_000_003 + window * 1_013 + draw) % (2**63)


class LocalGridParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    tau: float = Field(0.3, gt=0, lt=1)
    clip: float | None = Field(20.0, gt=0)


class LocalVelocityGrid(Sampler):
    """The two-stage grid 1 -> tau -> 0 with the local velocity at both steps (2 NFE)."""

    Params = LocalGridParams

    def steps(self) -> list[FlowStep]:
        tau = self.params.tau
        return [FlowStep(1.0, 1.0, tau), FlowStep(tau, tau, 0.0)]

    @property
    def clip(self) -> float | None:
        return self.params.clip


def chunk_error(chunk: np.ndarray, reference: np.ndarray, scale: np.ndarray) -> float:
    """Mean |chunk - reference| / scale over every action of the chunk and every dimension."""
    chunk, reference = np.asarray(chunk, dtype=np.float64), np.asarray(reference, np.float64)
    if chunk.shape != reference.shape or chunk.ndim != 2:
        raise ValueError(f"chunk {chunk.shape} and reference {reference.shape} must be (H, D)")
    if scale.shape != (chunk.shape[1],) or np.any(scale <= 0):
        raise ValueError(f"scale must be {chunk.shape[1]} positive values, got {scale.shape}")
    return float(np.mean(np.abs(chunk - reference) / scale))


@dataclass
class IntegrationAccumulator:
    """Per-frame errors of each sampler against the reference solution of the same noise."""

    scale: np.ndarray  # (D,) action std: errors in normalized units
    reference: str
    per_frame: dict[str, list[float]] = field(default_factory=dict)
    frames: list[int] = field(default_factory=list)

    def add(self, window: int, chunks: dict[str, np.ndarray], reference: np.ndarray) -> None:
        """`chunks[label]` (K, H, D): K draws; `reference` (K, H, D): the reference's draws
        from the same K noise samples."""
        self.frames.append(int(window))
        for label, draws in chunks.items():
            if draws.shape != reference.shape:
                raise ValueError(f"{label}: draws {draws.shape} != reference {reference.shape}")
            err = [chunk_error(d, r, self.scale) for d, r in zip(draws, reference, strict=True)]
            self.per_frame.setdefault(label, []).append(float(np.mean(err)))

    def summarize(self, draws: int) -> dict[str, Any]:
        rows = {}
        for label, errs in self.per_frame.items():
            e = np.asarray(errs)
            rows[label] = {
                "mean": float(e.mean()),
                "median": float(np.median(e)),
                "p95": float(np.percentile(e, 95)),
                "max": float(e.max()),
                "per_frame": [float(x) for x in e],
            }
        return {
            "reference": self.reference,
            "units": "normalized action units (x / action std), mean |.| over the chunk",
            "windows": len(self.frames),
            "draws": draws,
            "frames": list(self.frames),
            "samplers": rows,
        }


def format_integration(summary: dict[str, Any]) -> list[str]:
    """Console rows: each sampler's mean/median/P95/max error against the reference."""
    rows = summary["samplers"]
    width = max(len(k) for k in rows) if rows else 7
    lines = [
        f"integration error vs {summary['reference']} from the same noise, "
        f"{summary['windows']} frames x {summary['draws']} draws ({summary['units']}):",
        f"  {'sampler':<{width}}  {'mean':>8}  {'median':>8}  {'P95':>8}  {'max':>8}",
    ]
    for label, m in rows.items():
        lines.append(
            f"  {label:<{width}}  {m['mean']:8.5f}  {m['median']:8.5f}  {m['p95']:8.5f}  "
            f"{m['max']:8.5f}"
        )
    return lines
