"""Offline action error of a trained checkpoint per sampler, on held-out episodes.

The report's protocol (sec. 6.2, App. D): each frame uses its recorded observation; the
chunk's first action is compared with the recorded action (joint MAE and RMSE, robot units).
The whole chunk's MAE (padding past an episode's end excluded) is printed too. Noise is
drawn from fixed seeds, the same for every sampler.

    python benchmarks/two_stage_accuracy.py --checkpoint checkpoints/train_state/last.pt
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from rtvla.runtime.factory import build_sampler
from rtvla.training.checkpoint import load_checkpoint
from rtvla.training.config import TrainConfig
from rtvla.training.data import WindowSampler, open_dataset, split_episodes
from rtvla.training.trainer import build_source

SAMPLERS = [
    ("euler N=10", "euler", {"steps": 10}),
    ("euler N=5", "euler", {"steps": 5}),
    ("uniform2", "uniform2", {}),
    ("two_stage", "two_stage", {}),
]


@torch.no_grad()
def errors(model, norm, batches, sampler, seed: int) -> dict[str, float]:
    gen = torch.Generator().manual_seed(seed)
    first_abs, first_sq, chunk_abs, chunk_n = [], [], 0.0, 0.0
    for batch in batches:
        cache = model.encode(batch.prefix)
        x1 = torch.randn(batch.actions.shape, generator=gen)
        pred = sampler.sample(lambda x, t, s, c=cache: model.velocity(c, x, t, s), x1)
        err = norm.unaction(pred) - norm.unaction(batch.actions)
        first_abs.append(err[:, 0].abs())
        first_sq.append(err[:, 0] ** 2)
        w = batch.action_mask.unsqueeze(-1).to(err.dtype)
        chunk_abs += float((err.abs() * w).sum())
        chunk_n += float(w.sum()) * err.shape[-1]
    fa, fs = torch.cat(first_abs), torch.cat(first_sq)
    return {
        "mae": float(fa.mean()),
        "rmse": float(fs.mean().sqrt()),
        "p95": float(torch.quantile(fa.flatten(), 0.95)),
        "chunk_mae": chunk_abs / chunk_n,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--dataset", help="LeRobot dataset (default: the one it was trained on)")
    ap.add_argument("--windows", type=int, default=512, help="held-out windows evaluated")
    ap.add_argument("--seeds", type=int, default=3, help="noise seeds averaged")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    ckpt = load_checkpoint(args.checkpoint)
    train = TrainConfig.model_validate(ckpt.train_config)
    source = (
        open_dataset(args.dataset, ckpt.model_config.cameras)
        if args.dataset
        else build_source(train)
    )
    _, val_eps = split_episodes(source.num_episodes, train.dataset.val_episodes)
    data = WindowSampler(source, val_eps, ckpt.model_config, ckpt.normalizer)
    batches = data.fixed_batches(args.windows, 64)
    model = ckpt.build_model()
    print(
        f"checkpoint {args.checkpoint} (step {ckpt.step}, git {ckpt.git_revision}), "
        f"held-out episodes {val_eps}, {min(args.windows, len(data))} windows, {args.seeds} seeds"
    )
    print(
        f"{'sampler':<12}{'NFE':>4}{'MAE':>10}{'RMSE':>10}{'P95':>10}{'chunk MAE':>11}"
        f"{'MAE/E10':>9}"
    )
    base = None
    for label, name, params in SAMPLERS:
        sampler = build_sampler(name, params)
        runs = [errors(model, ckpt.normalizer, batches, sampler, s) for s in range(args.seeds)]
        m = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
        base = base or m["mae"]
        print(
            f"{label:<12}{sampler.nfe:>4}{m['mae']:>10.5f}{m['rmse']:>10.5f}{m['p95']:>10.5f}"
            f"{m['chunk_mae']:>11.5f}{m['mae'] / base:>9.3f}"
        )
    print(
        "report (real robot, pi0.5): first-action joint MAE 0.008525 (10 NFE) vs 0.008396 "
        "(two-stage) rad on sequence I"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
