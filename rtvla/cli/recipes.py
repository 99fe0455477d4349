"""The one command that makes a missing dataset or checkpoint, from the shipped configs.

A fresh clone has no `data/` and no training outputs. When a command needs one of them, its
error should say how to make it: the `rtvla collect ... --out DIR` line a
`configs/collect_*.yaml` documents for that directory, or `rtvla train CONFIG` for the train
config whose `out_dir` holds the checkpoint. Paths are compared resolved, relative to the
current directory (where configs name them from).
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

_COLLECT_LINE = re.compile(r"#\s*(rtvla collect \S+.*--out\s+(\S+).*)$")


def _same(a: str | Path, b: str | Path) -> bool:
    return Path(a).resolve() == Path(b).resolve()


def dataset_recipe(path: str | Path, configs: Path = Path("configs")) -> str | None:
    """`rtvla collect ...` that writes the dataset at `path`, if a collect config says so."""
    for cfg in sorted(configs.glob("collect_*.yaml")):
        for line in cfg.read_text().splitlines():
            m = _COLLECT_LINE.search(line.strip())
            if m and _same(m.group(2), path):
                return m.group(1).strip()
    return None


def checkpoint_recipe(path: str | Path, configs: Path = Path("configs")) -> str | None:
    """`rtvla train CONFIG` whose out_dir holds the checkpoint at `path`."""
    for cfg in sorted(configs.glob("train_*.yaml")):
        try:
            raw = yaml.safe_load(cfg.read_text()) or {}
        except yaml.YAMLError:
            continue
        out_dir = raw.get("out_dir") if isinstance(raw, dict) else None
        if out_dir and _same(out_dir, Path(path).parent):
            return f"rtvla train {cfg.as_posix()}"
    return None


def with_recipe(message: str, dataset: str | Path | None, checkpoint: str | Path | None) -> str:
    """`message`, plus the command that makes whichever of `dataset` / `checkpoint` is
    missing (dataset first: the checkpoint's training needs it)."""
    if dataset is not None and not Path(dataset).exists():
        cmd = dataset_recipe(dataset)
        if cmd:
            return f"{message}\n  make the dataset with: {cmd}"
    if checkpoint is not None and not Path(checkpoint).exists():
        cmd = checkpoint_recipe(checkpoint)
        if cmd:
            return f"{message}\n  make the checkpoint with: {cmd}"
    return message
