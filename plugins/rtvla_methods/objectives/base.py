"""The plain objectives a method objective wraps (training-time RTC, VLASH), chosen by name,
so a method checkpoint keeps serving both Euler-N and the two-stage sampler."""

from __future__ import annotations

from typing import Any, Literal

from rtvla.interfaces.base import validate_params
from rtvla.interfaces.objective import Objective
from rtvla_methods.objectives.flow_matching import FlowMatchingObjective
from rtvla_methods.objectives.two_stage import TwoStageObjective

BaseName = Literal["flow_matching", "two_stage"]
BASES: dict[str, type[Objective]] = {
    "flow_matching": FlowMatchingObjective,
    "two_stage": TwoStageObjective,
}


def build_base(name: str, params: dict[str, Any]) -> Objective:
    """The named base objective with its params validated (errors name base_params.KEY)."""
    if name not in BASES:
        raise ValueError(f"unknown base objective {name!r}; use one of {sorted(BASES)}")
    cls = BASES[name]
    return cls(validate_params(cls, params, "objective.params.base_params"))
