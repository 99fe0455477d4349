"""The auxiliary head's loss and held-out error (`model.aux_dim`, `TrainConfig.auxiliary`).

The head regresses a training-only target (the simulator's object poses) from the image
keypoints, so the image pathway learns where objects are even when the flow loss alone gives
it little signal. Its prediction rides on the prefix cache the objective's own `encode` made
(`FlowPolicyModel.capture_encodes`), so training encodes each batch once.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from rtvla.model.policy import FlowPolicyModel, PrefixCache
from rtvla.training.data import AuxStats, TrainBatch


def auxiliary_loss(caches: list[PrefixCache], batch: TrainBatch) -> torch.Tensor:
    """MSE (normalized units) of the first cache of this batch that carries a prediction."""
    if batch.aux_target is None:
        raise ValueError("the batch has no auxiliary target (no auxiliary features loaded)")
    for cache in caches:
        if cache.aux is not None and cache.batch_size == batch.batch_size:
            return F.mse_loss(cache.aux, batch.aux_target)
    raise RuntimeError(
        "the objective encoded no prefix with an auxiliary prediction for this batch "
        "(the model must be in training mode and model.aux_dim > 0)"
    )


@torch.no_grad()
def auxiliary_errors(
    model: FlowPolicyModel, batches: list[TrainBatch], stats: AuxStats | None
) -> dict[str, float]:
    """Held-out auxiliary error: `val_aux_mse` (normalized) and `val_aux_mae` (mean absolute
    error in the features' own units, e.g. metres for positions), in training mode with no
    gradients (the head only runs there; no dropout or batch statistics change)."""
    if stats is None:
        raise ValueError("no auxiliary statistics: the sampler loaded no auxiliary features")
    was_training = model.training
    model.train()
    se, ae, n = 0.0, 0.0, 0
    try:
        for batch in batches:
            pred = model.encode(batch.prefix).aux
            if pred is None or batch.aux_target is None:
                raise RuntimeError("no auxiliary prediction or target in a validation batch")
            se += float(((pred - batch.aux_target) ** 2).sum())
            ae += float(((pred - batch.aux_target).abs() * stats.std).sum())
            n += pred.numel()
    finally:
        model.train(was_training)
    return {"val_aux_mse": se / max(n, 1), "val_aux_mae": ae / max(n, 1)}
