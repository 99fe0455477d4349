"""One integration loop for every flow sampler, with hooks for strategies.

Convention: t=1 is Gaussian noise, t=0 is the action; a step from t to t_next < t is
`x <- x + (t_next - t) * V(x, t -> s)`, where s is the target time of the velocity (s = t is
the local velocity, s < t a mean velocity to s, as in SnapFlow).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

VelocityFn = Callable[[Any, float, float], Any]


@dataclass(frozen=True)
class FlowStep:
    t: float
    s: float
    t_next: float

    @property
    def dt(self) -> float:
        return self.t_next - self.t

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.t, self.s, self.t_next)


def uniform_steps(n: int) -> list[FlowStep]:
    """n Euler steps on t_k = 1 - k/n, each with the local velocity (s = t)."""
    grid = [1.0 - k / n for k in range(n + 1)]
    return [FlowStep(grid[k], grid[k], grid[k + 1]) for k in range(n)]


class SamplerHooks:
    """Override to steer sampling: inpaint before a step, guide the velocity, anchor after."""

    def before_step(self, x: Any, step: FlowStep) -> Any:
        return x

    def velocity(self, x: Any, step: FlowStep, velocity: VelocityFn) -> Any:
        return velocity(x, step.t, step.s)

    def after_step(self, x: Any, step: FlowStep) -> Any:
        return x

    def finish(self, x: Any) -> Any:
        return x


def _clip(v: Any, c: float) -> Any:
    if hasattr(v, "clamp"):
        return v.clamp(-c, c)
    import numpy as np

    return np.clip(v, -c, c)


def integrate(
    velocity: VelocityFn,
    x1: Any,
    steps: list[FlowStep],
    hooks: SamplerHooks | None = None,
    clip: float | None = None,
) -> Any:
    """Integrate from x1 (noise) along `steps`; works on numpy arrays and torch tensors."""
    hooks = hooks or SamplerHooks()

    def clipped(x: Any, t: float, s: float) -> Any:
        v = velocity(x, t, s)
        return _clip(v, clip) if clip is not None else v

    x = x1
    for step in steps:
        x = hooks.before_step(x, step)
        v = hooks.velocity(x, step, clipped)
        x = x + step.dt * v
        x = hooks.after_step(x, step)
    return hooks.finish(x)
