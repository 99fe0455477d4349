"""Inference-time RTC guidance (Black et al. 2025), as sampler hooks for any step grid.

Per step from t, with Y the previous plan at the new chunk's ticks and the soft mask W:

    x0_hat = x_t - t v(x_t, t -> s)             (the one-step estimate of the chunk)
    e      = (Y - x0_hat) * W                   (W over positions, broadcast over dims)
    g      = e^T d x0_hat / d x_t               (guidance: vjp, one vector-Jacobian product,
                                                 as Physical-Intelligence/real-time-chunking-
                                                 kinetix); guidance: identity takes g = e
                                                 (LeRobot 0.6.1's policies/rtc, which calls the
                                                 model before enabling gradients, so its
                                                 Jacobian is the identity: no backward pass)
    w      = min(beta, (t^2 + (1-t)^2) / (t (1-t)))   (beta at t = 0 or 1)
    v      <- v - w g;   x <- x + dt v          (dt < 0: t runs from 1, noise, to 0)

Soft mask with start = d and end = H - s: W_i = 1 for i < d; for d <= i < end,
c_i = (end - i)/(end - d + 1) clipped to [0, 1] and W_i = c_i (e^c_i - 1)/(e - 1) ("exp"),
c_i ("linear"); W_i = 0 for i >= end; "ones": 1 for i < end; "zeros": 1 for i < d only.
(d is cut to end, as the reference does.) Positions where Y holds nothing get W = 0.

Naming: rtvla's d and s are the reference's inference_delay and execute horizon.
LeRobot's `RTCConfig.execution_horizon` is the mask's END index, i.e. rtvla's H - s (not s);
its `max_guidance_weight` is beta (LeRobot's default 10; the reference's and rtvla's 5).
`beta = 0` gives plain sampling exactly.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.context import HookContext
from rtvla.flow.integrate import FlowStep, SamplerHooks, VelocityFn

Schedule = Literal["exp", "linear", "ones", "zeros"]


def soft_mask(chunk: int, delay: int, horizon: int, schedule: Schedule = "exp") -> torch.Tensor:
    """W (H,) for start = d, end = H - s (the kinetix reference's get_prefix_weights)."""
    end = chunk - horizon
    if not 0 <= end <= chunk or delay < 0:
        raise ValueError(
            f"RTC mask needs 0 <= s <= H and d >= 0: H={chunk}, d={delay}, s={horizon}"
        )
    start = min(delay, end)
    i = torch.arange(chunk, dtype=torch.float64)
    if schedule == "ones":
        w = torch.ones(chunk, dtype=torch.float64)
    elif schedule == "zeros":
        w = (i < start).to(torch.float64)
    elif schedule in ("linear", "exp"):
        w = ((end - i) / (end - start + 1)).clamp(0, 1)
        if schedule == "exp":
            w = w * torch.expm1(w) / (math.e - 1)
    else:
        raise ValueError(f"unknown RTC schedule {schedule!r}; use exp, linear, ones or zeros")
    return torch.where(i >= end, torch.zeros(()), w).float()


def guidance_weight(t: float, beta: float) -> float:
    """min(beta, (t^2 + (1-t)^2) / (t (1-t))), beta where t is 0 or 1."""
    if t <= 0.0 or t >= 1.0:
        return float(beta)
    return float(min(beta, (t * t + (1 - t) ** 2) / (t * (1 - t))))


class RTCParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    schedule: Schedule = "exp"
    beta: float = Field(5.0, ge=0, description="guidance cap (reference 5; LeRobot 10)")
    guidance: Literal["vjp", "identity"] = Field(
        "vjp", description="vjp: the reference's e^T dx0/dx; identity: LeRobot's g = e"
    )


class RTCGuidanceHooks(SamplerHooks):
    Params = RTCParams
    feature: ClassVar[str] = "rtc_guidance"

    def __init__(self, params: RTCParams, ctx: HookContext) -> None:
        self.params = params
        self.prefix = ctx.prefix
        h = ctx.chunk_length
        if ctx.prefix is None:
            self.weights = torch.zeros(h)
        else:
            w = soft_mask(h, int(ctx.delay), int(ctx.horizon), params.schedule)
            if ctx.prefix_valid is not None:
                w = w * ctx.prefix_valid.to(w.dtype)
            self.weights = w
        self.active = ctx.prefix is not None and params.beta > 0 and bool(self.weights.any())
        self.last_weight: float | None = None  # for tests and traces

    def velocity(self, x, step: FlowStep, velocity: VelocityFn):
        if not self.active:
            return velocity(x, step.t, step.s)
        t = step.t
        w = guidance_weight(t, self.params.beta)
        self.last_weight = w
        mask = self.weights.to(x).view(1, -1, 1)
        y = self.prefix.to(x)
        if self.params.guidance == "identity":
            v = velocity(x, step.t, step.s)
            x0_hat = x - t * v
            g = (y - x0_hat) * mask
        else:
            with torch.enable_grad():  # the backend samples under no_grad
                xg = x.detach().requires_grad_(True)
                vg = velocity(xg, step.t, step.s)
                x0_hat = xg - t * vg
                e = ((y - x0_hat) * mask).detach()
                (g,) = torch.autograd.grad(x0_hat, xg, grad_outputs=e)
            v = vg.detach()
        return v - w * g
