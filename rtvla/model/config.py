"""The model's shape. Stored in every checkpoint; a backend refuses a mismatched one."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class FlowModelConfig(BaseModel):
    """Sizes of the prefix encoder and the action expert.

    `cameras` empty gives the state-only variant; otherwise each listed camera's image is
    resized to its size (`camera_sizes`, else `image_size`) and encoded by `image_encoder`:
    "patches" cuts it into (size / patch_size)^2 tokens; "keypoints" runs a small conv trunk
    and a spatial softmax, one token per keypoint (`keypoints` per camera), which localizes
    objects from few examples (robomimic, Diffusion Policy). `aux_dim` > 0 adds a training-only
    head that regresses e.g. the object pose from the keypoints (never an input).
    """

    model_config = ConfigDict(extra="forbid")

    action_dim: int = Field(14, ge=1)
    state_dim: int = Field(14, ge=1)
    horizon: int = Field(50, ge=1, description="H, action tokens per chunk")
    cameras: list[str] = Field(default_factory=list)
    image_size: int = Field(64, ge=8)
    camera_sizes: dict[str, int] = Field(
        default_factory=dict, description="per-camera image size overriding image_size"
    )
    image_encoder: Literal["patches", "keypoints"] = "patches"
    keypoints: int = Field(32, ge=1, description="keypoints per camera (keypoints encoder)")
    trunk_channels: int = Field(32, ge=4, description="conv trunk width (keypoints encoder)")
    aux_dim: int = Field(0, ge=0, description="training-only auxiliary regression outputs")
    aux_token: bool = Field(
        False,
        description="also give the policy the head's estimate (from the images, gradient "
        "stopped) as one prefix token, at inference too: what the head learned from rendered "
        "scenes reaches the policy directly instead of through a few hundred episode starts",
    )
    patch_size: int = Field(8, ge=4)
    prompt_tokens: int = Field(32, ge=2, description="prompt length in byte tokens (with BOS)")
    width: int = Field(128, ge=8)
    heads: int = Field(4, ge=1)
    prefix_layers: int = Field(2, ge=0)
    expert_layers: int = Field(4, ge=1)
    mlp_ratio: float = Field(4.0, gt=0)

    @model_validator(mode="after")
    def _check(self) -> FlowModelConfig:
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        if self.patch_size % 4:
            raise ValueError(f"patch_size {self.patch_size} must be a multiple of 4")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras has duplicates: {self.cameras}")
        unknown = sorted(set(self.camera_sizes) - set(self.cameras))
        if unknown:
            raise ValueError(f"camera_sizes names cameras not in cameras {self.cameras}: {unknown}")
        sizes = {cam: self.camera_size(cam) for cam in self.cameras}
        for cam, size in sizes.items():
            if size < 8:
                raise ValueError(f"camera_sizes[{cam!r}] = {size} is below 8 pixels")
            if self.image_encoder == "patches" and size % self.patch_size:
                raise ValueError(
                    f"image size {size} of camera {cam!r} must be a multiple of patch_size "
                    f"{self.patch_size}"
                )
        if self.image_encoder == "patches" and len(set(sizes.values())) > 1:
            raise ValueError(
                f"camera_sizes {self.camera_sizes}: the patches encoder needs one size for all "
                "cameras (the keypoints encoder takes a size per camera)"
            )
        if self.aux_dim and not (self.cameras and self.image_encoder == "keypoints"):
            raise ValueError("aux_dim needs cameras with image_encoder: keypoints")
        if self.aux_token and not self.aux_dim:
            raise ValueError("aux_token needs the auxiliary head (aux_dim > 0)")
        return self

    def camera_size(self, camera: str) -> int:
        """The side in pixels this camera's images are resized to."""
        return self.camera_sizes.get(camera, self.image_size)

    @property
    def image_tokens(self) -> int:
        """Prefix tokens one camera image becomes (the patches encoder has one size for all)."""
        if not self.cameras:
            return 0
        if self.image_encoder == "keypoints":
            return self.keypoints
        return (self.camera_size(self.cameras[0]) // self.patch_size) ** 2

    def differences(self, other: FlowModelConfig) -> list[str]:
        """Human-readable `key: mine != theirs` lines (empty when the shapes agree)."""
        a, b = self.model_dump(), other.model_dump()
        return [f"{k}: {a[k]!r} != {b[k]!r}" for k in a if a[k] != b[k]]
