"""The schema of `rtvla offline CONFIG`. Unknown keys are errors everywhere."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from rtvla.evaluation.distribution_distance import DistanceConfig
from rtvla.evaluation.fk import DEFAULT_SCENE
from rtvla.evaluation.integration_error import IntegrationConfig
from rtvla.evaluation.metrics import ALOHA, ActionLayout
from rtvla.evaluation.mode_coverage import ModeCoverageConfig


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SamplerEntry(Strict):
    """One sampler to compare: an `rtvla.samplers` plugin, its params, a label for tables."""

    name: str
    params: dict[str, Any] = Field(default_factory=dict)
    label: str | None = Field(None, description="row name (default: name and params)")

    @property
    def display(self) -> str:
        if self.label:
            return self.label
        if not self.params:
            return self.name
        return self.name + "(" + ",".join(f"{k}={v}" for k, v in self.params.items()) + ")"


class VelocityFieldConfig(Strict):
    """The report's sec. 4.1 analysis: r_k and theta_k of N-NFE Euler sampling."""

    enabled: bool = True
    steps: int = Field(10, ge=2, description="Euler NFE (the report: 10)")
    windows: int = Field(32, ge=1, description="evenly spaced among the evaluated windows")


class SpreadConfig(Strict):
    """Several noise draws per frame: a sampler's error split into bias and sampling spread."""

    enabled: bool = False
    draws: int = Field(8, ge=2, description="noise seeds per frame")
    windows: int = Field(64, ge=1, description="evenly spaced among the evaluated windows")


class FKConfig(Strict):
    """ALOHA forward kinematics for TCP errors (needs 14-D ALOHA actions)."""

    scene: str = Field(DEFAULT_SCENE, description="gym-aloha scene file the arms come from")


class LayoutConfig(Strict):
    arm_joints: list[int] = Field(default_factory=lambda: list(ALOHA.arm_joints))
    grippers: dict[str, int] = Field(default_factory=lambda: dict(ALOHA.grippers))

    def layout(self) -> ActionLayout:
        return ActionLayout(tuple(self.arm_joints), dict(self.grippers))


class OfflineConfig(Strict):
    name: str = "offline"
    checkpoint: str = Field(description="checkpoint written by `rtvla train`")
    dataset: str = Field(description="LeRobot dataset directory (v3.0 or v2.1)")
    episodes: list[int] | None = Field(None, description="held-out episode indices to evaluate")
    held_out: int | None = Field(
        None,
        ge=1,
        description="evaluate the last N episodes (default: the checkpoint's val_episodes)",
    )
    windows: int | None = Field(
        256, ge=1, description="evenly spaced frames over the held-out episodes (None: all)"
    )
    start_frames: int | None = Field(
        None,
        ge=1,
        description="evaluate the first N frames of every held-out episode instead of `windows` "
        "evenly spaced ones (where a multimodal expert's mode is not yet visible in the state)",
    )
    actions_per_window: int = Field(
        1, ge=1, description="chunk actions compared per frame (1: the report's chunk[0])"
    )
    samplers: list[SamplerEntry] = Field(min_length=1)
    reference: str | None = Field(None, description="label ratios refer to (default: first)")
    velocity_field: VelocityFieldConfig = Field(default_factory=VelocityFieldConfig)
    spread: SpreadConfig = Field(default_factory=SpreadConfig)
    integration: IntegrationConfig = Field(default_factory=IntegrationConfig)
    modes: ModeCoverageConfig = Field(default_factory=ModeCoverageConfig)
    distance: DistanceConfig = Field(default_factory=DistanceConfig)
    fk: FKConfig | None = Field(default_factory=FKConfig, description="null: no TCP metrics")
    layout: LayoutConfig = Field(default_factory=LayoutConfig)
    seed: int = Field(0, ge=0, description="noise seed; every sampler gets the same noise")
    device: str = "cpu"
    torch_threads: int | None = Field(None, ge=1)
    out_dir: str = "runs/offline"
    progress: bool = True

    @model_validator(mode="after")
    def _check(self) -> OfflineConfig:
        if self.episodes is not None and self.held_out is not None:
            raise ValueError("set either episodes or held_out, not both")
        if self.episodes is not None and not self.episodes:
            raise ValueError("episodes is empty")
        labels = [s.display for s in self.samplers]
        dupes = sorted({x for x in labels if labels.count(x) > 1})
        if dupes:
            raise ValueError(f"samplers have duplicate labels {dupes}; give each a label")
        if self.reference is not None and self.reference not in labels:
            raise ValueError(f"reference {self.reference!r} is not a sampler label {labels}")
        return self

    @property
    def reference_label(self) -> str:
        return self.reference or self.samplers[0].display
