"""The schema of a serve config (`rtvla serve CONFIG`). Unknown keys are errors."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from rtvla.config.models import PluginRef, Strict


class RobotShape(Strict):
    """What the served backend is built against (the `PolicySpec` of the robots it serves)."""

    action_dim: int = Field(14, ge=1)
    state_dim: int = Field(14, ge=1)
    control_period: float = Field(0.02, gt=0, description="seconds between robot commands")


class BatchingConfig(Strict):
    """Requests arriving within `window_ms` of the first waiting one share one forward pass.

    The window is cut short as soon as every connected client has a request waiting, so a
    lone client never waits for it.
    """

    enabled: bool = True
    window_ms: float = Field(2.0, ge=0)
    max_batch: int = Field(8, ge=1)
    inline_below_ms: float = Field(
        0.5,
        ge=0,
        description="run a batch on the event loop when recent batches took less than this "
        "(a thread hand-off costs ~0.1 ms; a real model runs in the worker thread)",
    )


class ServeConfig(Strict):
    name: str = "serve"
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535, description="0: any free port")
    api_key: str | None = Field(None, description="require `Authorization: Api-Key <key>`")
    shm: str | None = Field(None, description="also serve shm://<name> (same-host transport)")
    max_frame_bytes: int = Field(16 * 2**20, ge=1024, description="larger frames are refused")
    websocket_server: Literal["websockets", "aiohttp"] = Field(
        "websockets", description="library serving ws:// (websockets measured faster)"
    )
    policy: PluginRef
    sampler: PluginRef | None = None
    robot: RobotShape = Field(default_factory=RobotShape)
    cameras: dict[str, str] = Field(
        default_factory=dict,
        description="request camera name -> policy camera (several names may map to one)",
    )
    extras: dict[str, str] = Field(
        default_factory=dict,
        description="request key -> Observation.extras key (e.g. object_poses: object_poses)",
    )
    image_layout: str = Field("any", pattern="^(any|chw|hwc)$")
    batching: BatchingConfig = Field(default_factory=BatchingConfig)
    metadata: dict = Field(default_factory=dict, description="added to the metadata frame")

    @field_validator("cameras")
    @classmethod
    def _no_empty_names(cls, v: dict[str, str]) -> dict[str, str]:
        bad = [k for k, cam in v.items() if not k or not cam]
        if bad:
            raise ValueError(f"camera names must be non-empty: {bad}")
        return v

    @model_validator(mode="after")
    def _batch_size(self) -> ServeConfig:
        if not self.batching.enabled:
            self.batching.max_batch = 1
        return self
