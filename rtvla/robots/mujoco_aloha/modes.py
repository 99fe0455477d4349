"""Multimodal expert variants: which demonstrated mode an episode follows, drawn from its seed.

The default variant set (`"default"`) is today's unimodal expert: no mode, the plan is exactly
what it was. The `"multimodal"` set gives each task two modes that succeed on their own but
move differently from the same observation, so the demonstrations are genuinely multimodal:
- transfer_cube: the handover height (the cube is carried to a low or a high meeting point);
- insertion: which arm moves first (the other waits at its start pose, then both meet).

The mode is drawn from its own stream of the episode seed (not the jitter stream), so turning
the variants on leaves every jitter draw as it was; datasets record it per episode.
"""

from __future__ import annotations

import numpy as np

VARIANT_SETS = ("default", "multimodal")

MODE_NAMES: dict[str, tuple[str, ...]] = {
    "transfer_cube": ("handover_low", "handover_high"),
    "insertion": ("left_first", "right_first"),
}


def mode_rng(seed: int) -> np.random.Generator:
    """The mode's own randomization stream for an episode seed (independent of the jitter)."""
    return np.random.default_rng([seed & 0xFFFFFFFF, 0x30DE])


def choose_mode(variants: str, task: str, seed: int, forced: int | None = None) -> int | None:
    """The mode episode `seed` follows: None for the default set, else uniform over the task's
    modes (or `forced`, to measure one mode on its own)."""
    if variants not in VARIANT_SETS:
        raise ValueError(f"unknown expert variant set {variants!r}; choose from {VARIANT_SETS}")
    if variants == "default":
        if forced is not None:
            raise ValueError("a forced mode needs the 'multimodal' variant set")
        return None
    names = MODE_NAMES.get(task)
    if names is None:
        raise ValueError(f"no multimodal expert variants for task {task!r}")
    if forced is not None:
        if not 0 <= forced < len(names):
            raise ValueError(f"mode {forced} is not a mode of {task!r} (0..{len(names) - 1})")
        return forced
    return int(mode_rng(seed).integers(len(names)))


def mode_name(task: str, mode: int | None) -> str:
    """A mode's name for the dataset ("default" for the unimodal expert)."""
    return "default" if mode is None else MODE_NAMES[task][mode]
