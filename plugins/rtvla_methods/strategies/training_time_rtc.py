"""Training-time RTC (Black et al., arXiv 2512.05964): the committed prefix Y[:d] is painted
into the chunk with token time 0 before every step (`prefix_inpaint` hooks; no VJP), for a
checkpoint trained with random delay prefixes (objective `training_time_rtc`)."""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

from rtvla_methods.strategies.prefix import PrefixStrategy


class TrainingTimeRTCParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="s reported (None: H minus the prefix)")
    max_delay: int | None = Field(None, ge=0, description="cap on d (e.g. the trained maximum)")


class TrainingTimeRTCStrategy(PrefixStrategy):
    Params = TrainingTimeRTCParams
    hook = "prefix_inpaint"
    requires: ClassVar[frozenset[str]] = frozenset({"prefix_inpainting"})

    def hook_params(self) -> dict:
        return {"max_delay": self.params.max_delay}
