"""Legato's omega-anchored sampling (arXiv 2602.12978) and the algebra its objective shares.

Per chunk position i an anchor weight omega_i: 1 for i < d, a ramp 1 - (i - d + 1)/r over
the next r positions, then 0. With A the previous plan at the new chunk's ticks (Y):

    y = (1 - omega) eps + omega A                      (before the first step)
    x = y + dt * f(y, t -> s, omega);  y = (1 - omega) x + omega A   (every step)

omega also goes to the network as its extra per-token input channel. This works on any
sampler's grid (Euler-N, two-stage): the hook only mixes before the first and after every step.

Training (`rtvla_methods.objectives.legato`) puts y on the anchored interpolant
`y_t = (1 - omega) x_t + omega A` with x_t = (1 - t) a + t eps and A = a (the recorded chunk),
and asks for the velocity after which the anchored step lands on the interpolant of the next
grid time: `f = (x_{t_next} - y_t) / (t_next - t)`. Then (1 - omega) x + omega a = y_{t_next},
so the anchored sampler fed this f reproduces a exactly at t = 0, for any omega and any grid;
f depends on the step (t, t_next), so it is derived for the grid that will be deployed.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.context import HookContext
from rtvla.flow.integrate import FlowStep, SamplerHooks
from rtvla_methods.samplers.inpaint import leading_valid


def anchor_weights(
    delay: torch.Tensor | int, ramp: torch.Tensor | int, horizon: int
) -> torch.Tensor:
    """omega (B, H) for per-example d and r ((B,) or scalars): 1 for i < d, then
    1 - (i - d + 1)/r while positive (r = 0: no ramp), then 0."""
    d = torch.as_tensor(delay, dtype=torch.float32).reshape(-1, 1)
    r = torch.as_tensor(ramp, dtype=torch.float32).reshape(-1, 1)
    if (d < 0).any() or (r < 0).any():
        raise ValueError(f"Legato's d and r must be >= 0, got d={delay}, r={ramp}")
    i = torch.arange(horizon, dtype=torch.float32).view(1, -1)
    ramp_w = torch.where(r > 0, 1 - (i - d + 1) / r.clamp_min(1), torch.zeros(()))
    return torch.where(i < d, torch.ones(()), ramp_w.clamp(0, 1))


def _w(omega: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return omega.to(like).reshape(*omega.shape, 1)


def anchored_state(
    a: torch.Tensor, eps: torch.Tensor, omega: torch.Tensor, t: torch.Tensor | float
) -> torch.Tensor:
    """y_t = (1 - omega) ((1 - t) a + t eps) + omega a, t scalar or per example (B,)."""
    tb = torch.as_tensor(t, dtype=a.dtype, device=a.device).reshape(-1, 1, 1)
    w = _w(omega, a)
    return (1 - w) * ((1 - tb) * a + tb * eps) + w * a


def anchored_target(
    a: torch.Tensor,
    eps: torch.Tensor,
    omega: torch.Tensor,
    t: torch.Tensor | float,
    t_next: torch.Tensor | float,
) -> torch.Tensor:
    """f with which one anchored step from y_t lands on y_{t_next} (and on a at t = 0)."""
    tn = torch.as_tensor(t_next, dtype=a.dtype, device=a.device).reshape(-1, 1, 1)
    tb = torch.as_tensor(t, dtype=a.dtype, device=a.device).reshape(-1, 1, 1)
    x_next = (1 - tn) * a + tn * eps
    return (x_next - anchored_state(a, eps, omega, t)) / (tn - tb)


class LegatoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ramp: int = Field(
        10, ge=0, description="r: positions over which omega falls from 1 to 0 after d"
    )
    max_delay: int | None = Field(None, ge=0, description="cap on d (None: the plan's delay)")


class LegatoAnchorHooks(SamplerHooks):
    """Anchor every step to the previous plan A = Y with weights omega (ramp from the plan's
    delay d, cut to the leading valid part of Y; omega = 0 wherever Y holds nothing)."""

    Params = LegatoParams
    feature: ClassVar[str] = "legato_anchor"

    def __init__(self, params: LegatoParams, ctx: HookContext) -> None:
        h = ctx.chunk_length
        self.prefix = ctx.prefix
        if ctx.prefix is None:
            self.omega = torch.zeros(h)
            self.d = 0
        else:
            d = min(int(ctx.delay), h, leading_valid(ctx.prefix_valid))
            if params.max_delay is not None:
                d = min(d, params.max_delay)
            self.d = d
            omega = anchor_weights(d, params.ramp, h)[0]
            if ctx.prefix_valid is not None:
                omega = omega * ctx.prefix_valid.to(omega.dtype)
            self.omega = omega
        ctx.conditioning.channel = self.omega  # Legato's extra per-token input, even if all 0
        self._first = True

    def _mix(self, x: torch.Tensor) -> torch.Tensor:
        if self.prefix is None:
            return x
        w = self.omega.to(x).view(1, -1, 1)
        return (1 - w) * x + w * self.prefix.to(x)

    def before_step(self, x, step: FlowStep):
        if self._first:  # y = (1 - omega) eps + omega A
            self._first = False
            return self._mix(x)
        return x

    def after_step(self, x, step: FlowStep):
        return self._mix(x)
