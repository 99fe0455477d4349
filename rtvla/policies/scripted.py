"""A scripted policy: deterministic smooth chunks computed from the observed state.

Joints move in pairs around circles in joint space. The policy reads each pair's phase from
the observed state and continues the circle from there, so a stale observation produces a
chunk that starts behind the robot: misalignment shows up in the trace as a jump at handover.
When a sampler is configured the chunk is produced by integrating the exact straight-path
velocity field v(x, t) = (x - target) / t from Gaussian noise, which every sampler
integrates exactly (a check of the sampler plumbing end to end).
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.types import PolicyReply, PolicyRequest
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.interfaces.sampler import Sampler


class ScriptedParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int = Field(50, ge=1)
    amplitude: float = Field(0.3, gt=0)
    frequency_hz: float = Field(0.25, gt=0)
    radius_tau_s: float = Field(0.5, gt=0)
    compute_ms: float = Field(
        0.0, ge=0, description="pure-Python busy time per call, holding the GIL (real clock)"
    )
    release_ms: float = Field(
        0.0,
        ge=0,
        description="time per call waiting with the GIL released, as a GPU policy waits on its "
        "kernels (real clock)",
    )


class ScriptedPolicy(PolicyBackend):
    Params = ScriptedParams

    def __init__(self, params: ScriptedParams, spec: PolicySpec, sampler: Sampler | None) -> None:
        super().__init__(params, spec, sampler)

    @property
    def horizon(self) -> int:
        return self.params.horizon

    def target_chunk(self, state: np.ndarray, start_offset_s: float | None = None) -> np.ndarray:
        """The circle continued from `state`; action i is for `start_offset_s + i * dt` after
        the observation (one period per action when no offset is given)."""
        p = self.params
        dt = self.spec.control_period
        state = np.asarray(state, dtype=np.float64)
        dim = self.spec.action_dim
        first = dt if start_offset_s is None else start_offset_s
        steps = first + np.arange(p.horizon) * dt
        chunk = np.repeat(state[None, :dim], p.horizon, axis=0)
        omega = 2 * math.pi * p.frequency_hz
        for j in range(0, dim - 1, 2):
            a, b = state[j], state[j + 1]
            phase = math.atan2(a, b)
            radius = math.hypot(a, b)
            r = p.amplitude + (radius - p.amplitude) * np.exp(-steps / p.radius_tau_s)
            chunk[:, j] = r * np.sin(phase + omega * steps)
            chunk[:, j + 1] = r * np.cos(phase + omega * steps)
        return chunk

    def infer(self, request: PolicyRequest) -> PolicyReply:
        start = time.perf_counter()
        target = self.target_chunk(request.state, request.start_offset_s)
        if self.sampler is not None:
            rng = np.random.default_rng(request.noise_seed)
            noise = rng.standard_normal(target.shape)

            def velocity(x, t, s):
                return (x - target) / max(t, 1e-6)

            actions = self.sampler.sample(velocity, noise)
        else:
            actions = target
        if self.params.release_ms > 0:  # stand-in for GPU compute: the GIL is free meanwhile
            time.sleep(self.params.release_ms / 1000.0)
        if self.params.compute_ms > 0:  # stand-in for Python pre/post-processing
            end = time.perf_counter() + self.params.compute_ms / 1000.0
            while time.perf_counter() < end:
                pass
        return PolicyReply(
            actions=np.asarray(actions, dtype=np.float64),
            timing={"model_s": time.perf_counter() - start, "pre_s": 0.0},
        )

    def metadata(self) -> dict:
        return {"policy": "scripted", "horizon": self.horizon}
