"""Z-score normalization of state and actions with dataset statistics, kept with the weights."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

STD_FLOOR = 1e-3  # a constant joint (e.g. an unused gripper) must not blow up to inf


class Normalizer:
    """Maps robot units to the model's space (`x - mean) / std` and back."""

    def __init__(
        self,
        state_mean: np.ndarray,
        state_std: np.ndarray,
        action_mean: np.ndarray,
        action_std: np.ndarray,
    ) -> None:
        self.state_mean = torch.as_tensor(np.asarray(state_mean), dtype=torch.float32)
        self.state_std = torch.as_tensor(np.asarray(state_std), dtype=torch.float32).clamp_min(
            STD_FLOOR
        )
        self.action_mean = torch.as_tensor(np.asarray(action_mean), dtype=torch.float32)
        self.action_std = torch.as_tensor(np.asarray(action_std), dtype=torch.float32).clamp_min(
            STD_FLOOR
        )
        for name in ("state_mean", "state_std", "action_mean", "action_std"):
            value = getattr(self, name)
            if value.ndim != 1 or not torch.isfinite(value).all():
                raise ValueError(f"normalizer {name} must be a finite 1-D vector, got {value}")
        if self.state_mean.shape != self.state_std.shape:
            raise ValueError("normalizer state_mean and state_std differ in shape")
        if self.action_mean.shape != self.action_std.shape:
            raise ValueError("normalizer action_mean and action_std differ in shape")

    @classmethod
    def from_stats(cls, stats: Mapping[str, Mapping[str, np.ndarray]]) -> Normalizer:
        """From LeRobot-style stats: {"observation.state": {"mean", "std"}, "action": {...}}."""
        for key in ("observation.state", "action"):
            if key not in stats or "mean" not in stats[key] or "std" not in stats[key]:
                raise ValueError(f"dataset stats lack {key!r} mean/std (have {sorted(stats)})")
        s, a = stats["observation.state"], stats["action"]
        return cls(s["mean"], s["std"], a["mean"], a["std"])

    @classmethod
    def identity(cls, state_dim: int, action_dim: int) -> Normalizer:
        return cls(
            np.zeros(state_dim), np.ones(state_dim), np.zeros(action_dim), np.ones(action_dim)
        )

    @property
    def state_dim(self) -> int:
        return int(self.state_mean.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.action_mean.shape[0])

    def _on(self, t: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return v.to(device=t.device, dtype=t.dtype)

    def state(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self._on(x, self.state_mean)) / self._on(x, self.state_std)

    def action(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self._on(x, self.action_mean)) / self._on(x, self.action_std)

    def unaction(self, x: torch.Tensor) -> torch.Tensor:
        return x * self._on(x, self.action_std) + self._on(x, self.action_mean)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            "state_mean": self.state_mean.clone(),
            "state_std": self.state_std.clone(),
            "action_mean": self.action_mean.clone(),
            "action_std": self.action_std.clone(),
        }

    @classmethod
    def from_state_dict(cls, d: Mapping[str, torch.Tensor]) -> Normalizer:
        missing = {"state_mean", "state_std", "action_mean", "action_std"} - set(d)
        if missing:
            raise ValueError(f"normalization is missing {sorted(missing)}")
        return cls(
            *(np.asarray(d[k]) for k in ("state_mean", "state_std", "action_mean", "action_std"))
        )
