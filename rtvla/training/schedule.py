"""Learning rate as a pure function of the step, so a resumed run continues exactly."""

from __future__ import annotations

import math

from rtvla.training.config import OptimizerConfig


def learning_rate(step: int, config: OptimizerConfig, total_steps: int) -> float:
    """Linear warm-up to the peak over `warmup_steps`, then cosine to `end_lr`."""
    c = config
    if step < c.warmup_steps:
        return c.lr * (step + 1) / c.warmup_steps
    decay = (c.decay_steps or total_steps) - c.warmup_steps
    if decay <= 0:
        return c.lr
    progress = min(1.0, (step - c.warmup_steps) / decay)
    return c.end_lr + (c.lr - c.end_lr) * 0.5 * (1 + math.cos(math.pi * progress))
