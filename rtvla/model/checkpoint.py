"""Checkpoints: weights with everything needed to use them correctly.

One file holds the model config, normalization statistics, the training config, the git
revision of the code that trained it, the step, and (for resuming) optimizer and generator
state. Loading checks the format and, when asked, that the model config is the expected one.
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import FlowPolicyModel

FORMAT = "rtvla-flow-checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, or for another model shape."""


def git_revision(path: Path | None = None) -> str | None:
    """The commit of the code (with "-dirty" if tracked files changed), None outside git."""
    cwd = str(path or Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=5,
        )
        suffix = "-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else ""
        return rev.stdout.strip() + suffix
    except (OSError, subprocess.SubprocessError):
        return None


@dataclass
class Checkpoint:
    model_config: FlowModelConfig
    normalizer: Normalizer
    model_state: dict[str, torch.Tensor]
    train_config: dict[str, Any] = field(default_factory=dict)
    git_revision: str | None = None
    step: int = 0
    optimizer_state: dict[str, Any] | None = None
    generator_state: torch.Tensor | None = None
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def state_features(self) -> list[str]:
        """The dataset features concatenated into the model's state input, in order."""
        dataset = self.train_config.get("dataset") or {}
        return list(dataset.get("state_features") or ["observation.state"])

    def build_model(self, device: str | torch.device = "cpu") -> FlowPolicyModel:
        model = FlowPolicyModel(self.model_config)
        result = model.load_state_dict(self.model_state, strict=False)
        if result.missing_keys or result.unexpected_keys:
            raise CheckpointError(
                "checkpoint weights do not fit its model config: "
                f"missing {result.missing_keys[:5]}, unexpected {result.unexpected_keys[:5]}"
            )
        return model.to(device).eval()


def save_checkpoint(path: str | Path, ckpt: Checkpoint) -> Path:
    """Write atomically (temp file then rename): a crash never leaves half a checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": ckpt.model_config.model_dump(mode="json"),
        "normalization": ckpt.normalizer.state_dict(),
        "train_config": ckpt.train_config,
        "git_revision": ckpt.git_revision,
        "step": ckpt.step,
        "model": {k: v.detach().cpu() for k, v in ckpt.model_state.items()},
        "optimizer": ckpt.optimizer_state,
        "generator": ckpt.generator_state,
        "metrics": ckpt.metrics,
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path, expect: FlowModelConfig | None = None) -> Checkpoint:
    """Load a checkpoint; with `expect`, any difference in model config is an error."""
    path = Path(path)
    if not path.is_file():
        where = "" if path.is_absolute() else f" (relative to the current directory {Path.cwd()})"
        raise CheckpointError(f"checkpoint not found: {path}{where}")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint: {exc}") from exc
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an rtvla flow checkpoint")
    if raw.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {raw.get('version')}, need {VERSION}")
    try:
        config = FlowModelConfig.model_validate(raw["model_config"])
    except Exception as exc:
        raise CheckpointError(f"{path}: invalid model config: {exc}") from exc
    if expect is not None:
        diff = config.differences(expect)
        if diff:
            raise CheckpointError(
                f"{path}: model config does not match (checkpoint != expected): " + "; ".join(diff)
            )
    normalizer = Normalizer.from_state_dict(raw["normalization"])
    if normalizer.state_dim != config.state_dim or normalizer.action_dim != config.action_dim:
        raise CheckpointError(f"{path}: normalization dims do not match the model config")
    return Checkpoint(
        model_config=config,
        normalizer=normalizer,
        model_state=raw["model"],
        train_config=raw.get("train_config") or {},
        git_revision=raw.get("git_revision"),
        step=int(raw.get("step", 0)),
        optimizer_state=raw.get("optimizer"),
        generator_state=raw.get("generator"),
        metrics=raw.get("metrics") or {},
    )
