"""Inference-time RTC (Black et al. 2025): guided denoising towards the committed prefix.

The strategy plans Y, d and s; the `rtc_guidance` sampler hooks do the guidance (one
vector-Jacobian product per step, `guidance: vjp`, the kinetix reference; or LeRobot's
`guidance: identity`), with the soft mask from start = d to end = H - s and the cap beta.
Naming: d and s are the reference's; LeRobot's `execution_horizon` is the mask's end, H - s.
s defaults to what Y leaves uncovered, so the mask's end is the end of the old plan.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from rtvla_methods.strategies.prefix import PrefixStrategy


class RTCParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="s (None: H minus the valid prefix)")
    schedule: Literal["exp", "linear", "ones", "zeros"] = "exp"
    beta: float = Field(5.0, ge=0, description="guidance cap (reference 5; LeRobot 10)")
    guidance: Literal["vjp", "identity"] = "vjp"


class RTCStrategy(PrefixStrategy):
    Params = RTCParams
    hook = "rtc_guidance"
    requires: ClassVar[frozenset[str]] = frozenset({"rtc_guidance"})

    def hook_params(self) -> dict:
        p = self.params
        return {"schedule": p.schedule, "beta": p.beta, "guidance": p.guidance}
