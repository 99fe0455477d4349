"""Legato (arXiv 2602.12978): anchored sampling towards the previous plan A = Y.

The strategy plans A (the committed prefix) and d from the planning context; the
`legato_anchor` hooks build omega (1 for i < d, a ramp down over r positions, then 0), feed it
to the network as its extra per-token input, and anchor every step. Needs a checkpoint trained
with the `legato` objective (omega is an input the default checkpoint never saw).
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

from rtvla_methods.strategies.prefix import PrefixStrategy


class LegatoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ramp: int = Field(10, ge=0, description="r: positions over which omega falls to 0 after d")
    max_delay: int | None = Field(None, ge=0, description="cap on d")
    horizon: int | None = Field(None, ge=1, description="s reported (None: H minus the prefix)")


class LegatoStrategy(PrefixStrategy):
    Params = LegatoParams
    hook = "legato_anchor"
    requires: ClassVar[frozenset[str]] = frozenset({"legato_anchor"})

    def hook_params(self) -> dict:
        return {"ramp": self.params.ramp, "max_delay": self.params.max_delay}
