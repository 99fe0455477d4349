"""Stage heterogeneity of the learned velocity field (the report's sec. 4.1, its figure on
velocity RMS and angles): Euler-10 from fixed noise on held-out windows, recording every
velocity v_k, then per step the RMS r_k = ||v_k||_F / sqrt(H D) and the angle theta_k between
v_k and v_{k-1} (degrees), next to the RMS of the flow-matching target x_1 - x_0.

    python benchmarks/velocity_field.py --checkpoint checkpoints/train_state/last.pt
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import torch

from rtvla.flow.integrate import SamplerHooks
from rtvla.runtime.factory import build_sampler
from rtvla.training.checkpoint import load_checkpoint
from rtvla.training.config import TrainConfig
from rtvla.training.data import WindowSampler, open_dataset, split_episodes
from rtvla.training.trainer import build_source


class Recorder(SamplerHooks):
    """Keeps every velocity the sampler integrates (after the sampler's clip)."""

    def __init__(self) -> None:
        self.velocities: list[torch.Tensor] = []

    def velocity(self, x, step, velocity):
        v = velocity(x, step.t, step.s)
        self.velocities.append(v.detach().clone())
        return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--dataset", help="LeRobot dataset (default: the one it was trained on)")
    ap.add_argument("--windows", type=int, default=64)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    ckpt = load_checkpoint(args.checkpoint)
    train = TrainConfig.model_validate(ckpt.train_config)
    source = (
        open_dataset(args.dataset, ckpt.model_config.cameras)
        if args.dataset
        else build_source(train)
    )
    _, val_eps = split_episodes(source.num_episodes, train.dataset.val_episodes)
    data = WindowSampler(source, val_eps, ckpt.model_config, ckpt.normalizer)
    (batch,) = data.fixed_batches(args.windows, args.windows)
    model = ckpt.build_model()
    sampler = build_sampler("euler", {"steps": args.steps})
    gen = torch.Generator().manual_seed(args.seed)
    x1 = torch.randn(batch.actions.shape, generator=gen)
    rec = Recorder()
    with torch.no_grad():
        cache = model.encode(batch.prefix)
        sampler.sample(lambda x, t, s: model.velocity(cache, x, t, s), x1, rec)
    v = torch.stack(rec.velocities)  # (K, B, H, D)
    k, b = v.shape[0], v.shape[1]
    flat = v.reshape(k, b, -1)
    rms = flat.norm(dim=-1) / math.sqrt(flat.shape[-1])  # (K, B)
    target_rms = float(((x1 - batch.actions).reshape(b, -1).norm(dim=-1)).mean()) / math.sqrt(
        flat.shape[-1]
    )
    cos = torch.nn.functional.cosine_similarity(flat[1:], flat[:-1], dim=-1).clamp(-1, 1)
    angle = torch.rad2deg(torch.arccos(cos))  # (K-1, B)
    print(
        f"checkpoint {args.checkpoint} (step {ckpt.step}); {b} held-out windows, Euler-{k}; "
        f"target RMS |x1 - x0| {target_rms:.4f}"
    )
    print(f"{'k':>3}{'t':>7}{'RMS mean':>10}{'RMS std':>9}{'angle mean':>12}{'angle max':>11}")
    for i in range(k):
        t = sampler.steps()[i].t
        ang = (
            ""
            if i == 0
            else f"{float(angle[i - 1].mean()):>12.3f}{float(angle[i - 1].max()):>11.3f}"
        )
        print(f"{i + 1:>3}{t:>7.2f}{float(rms[i].mean()):>10.4f}{float(rms[i].std()):>9.4f}{ang}")
    late = float(angle[-1].mean())
    early = float(np.mean([float(a.mean()) for a in angle[:-1]]))
    print(f"last-step angle {late:.3f} deg vs mean of earlier steps {early:.3f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
