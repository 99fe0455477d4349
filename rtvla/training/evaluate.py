"""Held-out metrics: a reproducible flow-matching loss and sampled-chunk action error."""

from __future__ import annotations

from collections.abc import Callable

import torch

from rtvla.interfaces.sampler import Sampler
from rtvla.model.policy import FlowPolicyModel, PrefixCache
from rtvla.training.data import TrainBatch


def _masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    w = mask.to(pred.dtype).unsqueeze(-1)
    return ((pred - target) ** 2 * w).sum() / (w.sum() * pred.shape[-1]).clamp_min(1.0)


@torch.no_grad()
def _masked_mean_over(
    model: FlowPolicyModel,
    batches: list[TrainBatch],
    seed: int,
    pair: Callable[[TrainBatch, PrefixCache, torch.Generator], tuple[torch.Tensor, torch.Tensor]],
) -> float:
    """Mean masked MSE of `pair`'s (prediction, target) over all valid action tokens, in eval
    mode with one seeded generator, so every call draws the same noise."""
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    total, weight = 0.0, 0.0
    try:
        for batch in batches:
            pred, target = pair(batch, model.encode(batch.prefix), gen)
            n = float(batch.action_mask.sum())
            total += float(_masked_mse(pred, target, batch.action_mask)) * n
            weight += n
    finally:
        model.train(was_training)
    return total / max(weight, 1.0)


def validation_loss(model: FlowPolicyModel, batches: list[TrainBatch], seed: int) -> float:
    """Flow-matching MSE with t ~ U(0, 1) and noise from `seed`: the same draws every call,
    so values from different steps (and objectives) compare."""

    def pair(batch, cache, gen):
        x0 = batch.actions
        x1 = torch.randn(x0.shape, generator=gen).to(x0.device)
        t = torch.rand(x0.shape[0], generator=gen).to(x0.device)
        tb = t.view(-1, 1, 1)
        return model.velocity(cache, (1 - tb) * x0 + tb * x1, t, t), x1 - x0

    return _masked_mean_over(model, batches, seed, pair)


def sampled_action_mse(
    model: FlowPolicyModel, batches: list[TrainBatch], sampler: Sampler, seed: int
) -> float:
    """MSE (normalized action space) between sampled chunks and the recorded ones."""

    def pair(batch, cache, gen):
        x0 = batch.actions
        x1 = torch.randn(x0.shape, generator=gen).to(x0.device)
        pred = sampler.sample(lambda x, t, s: model.velocity(cache, x, t, s), x1)
        return pred, x0

    return _masked_mean_over(model, batches, seed, pair)
