"""Checkpoints: weights with everything needed to use them correctly.

One file holds the model config, normalization statistics, the training config, the git
revision of the code that trained it, the step, and (for resuming) optimizer and generator
state. Loading checks the format and, when asked, that the model config is the expected one.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import subprocess
import zipfile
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


def _git(cwd: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, timeout=10)


def git_revision(path: Path | None = None) -> str | None:
    """The commit of the code; with uncommitted changes, `<commit>+diff.<hash>`: a hash of
    the diff of tracked files and of the untracked Python files, so two runs with the same
    revision string ran the same code. None outside git."""
    cwd = str(path or Path(__file__).resolve().parent)
    try:
        rev = _git(cwd, "rev-parse", "HEAD")
        if rev.returncode != 0:
            return None
        commit = rev.stdout.decode().strip()
        diff = _git(cwd, "diff", "HEAD", "--binary", "--no-color", "--no-ext-diff")
        top = _git(cwd, "rev-parse", "--show-toplevel").stdout.decode().strip()
        others = _git(top or cwd, "ls-files", "--others", "--exclude-standard", "-z", "--", "*.py")
        untracked = sorted(p for p in others.stdout.decode().split("\0") if p)
        if diff.returncode != 0 or (not diff.stdout.strip() and not untracked):
            return commit
        h = hashlib.sha256(diff.stdout)
        for rel in untracked:
            h.update(rel.encode() + b"\0")
            try:
                h.update((Path(top) / rel).read_bytes())
            except OSError:
                continue
        return f"{commit}+diff.{h.hexdigest()[:16]}"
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
    data_fingerprint: str | None = None  # hash of the raw training + validation frames
    held_out_episodes: list[int] | None = None  # the validation episodes (dataset indices)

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
        "data_fingerprint": ckpt.data_fingerprint,
        "held_out_episodes": ckpt.held_out_episodes,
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
        raise CheckpointError(f"{path}: not a readable checkpoint: {describe_file(path)}") from exc
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an rtvla flow checkpoint: {describe_payload(raw)}")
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
        data_fingerprint=raw.get("data_fingerprint"),
        held_out_episodes=raw.get("held_out_episodes"),
    )


def describe_file(path: Path) -> str:
    """What a file torch cannot load safely is, in words (not torch's `weights_only` advice:
    rtvla never unpickles arbitrary objects)."""
    with open(path, "rb") as f:
        head = f.read(8)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
        if any(n.endswith("data.pkl") for n in names):
            return (
                "a torch.save file holding Python objects other than tensors and plain "
                "containers (e.g. a whole pickled model or optimizer), not an rtvla checkpoint"
            )
        return f"a zip archive ({len(names)} entries), not a torch checkpoint"
    if head[:1] == b"\x80" and head[1:2] and head[1] <= pickle.HIGHEST_PROTOCOL:
        return "a legacy pickle file, not an rtvla checkpoint"
    if head.startswith(b"PK") or not head:
        return "an empty or truncated file"
    if head.startswith(b"\x89HDF"):
        return "an HDF5 file (e.g. a Keras model), not a torch checkpoint"
    if head[:8].isascii() and b"\0" not in head:
        return f"a text file starting {head.decode(errors='replace')!r}, not a torch checkpoint"
    return "not a torch checkpoint (unrecognized contents)"


def describe_payload(raw: Any) -> str:
    """What a torch file that loaded holds instead of an rtvla checkpoint."""
    if isinstance(raw, dict):
        if raw and all(isinstance(v, torch.Tensor) for v in raw.values()):
            return f"a bare state dict of {len(raw)} tensors (no model config or normalization)"
        keys = sorted(str(k) for k in raw)[:8]
        fmt = raw.get("format")
        return f"a dict with keys {keys}" + (f", format {fmt!r}" if fmt is not None else "")
    return f"a {type(raw).__name__}"
