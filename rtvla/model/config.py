"""The model's shape. Stored in every checkpoint; a backend refuses a mismatched one."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class FlowModelConfig(BaseModel):
    """Sizes of the prefix encoder and the action expert.

    `cameras` empty gives the state-only variant; otherwise each listed camera's image is
    resized to `image_size` and cut into (image_size / patch_size)^2 tokens.
    """

    model_config = ConfigDict(extra="forbid")

    action_dim: int = Field(14, ge=1)
    state_dim: int = Field(14, ge=1)
    horizon: int = Field(50, ge=1, description="H, action tokens per chunk")
    cameras: list[str] = Field(default_factory=list)
    image_size: int = Field(64, ge=8)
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
        if self.image_size % self.patch_size:
            raise ValueError(
                f"image_size {self.image_size} must be a multiple of patch_size {self.patch_size}"
            )
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras has duplicates: {self.cameras}")
        return self

    @property
    def image_tokens(self) -> int:
        return (self.image_size // self.patch_size) ** 2

    def differences(self, other: FlowModelConfig) -> list[str]:
        """Human-readable `key: mine != theirs` lines (empty when the shapes agree)."""
        a, b = self.model_dump(), other.model_dump()
        return [f"{k}: {a[k]!r} != {b[k]!r}" for k in a if a[k] != b[k]]
