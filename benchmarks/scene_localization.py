"""Can the keypoint image pathway learn where the object is, from which examples?

Trains the camera policy's top-camera keypoint stem (`KeypointStem` + a small head, the
model's auxiliary head on one camera) alone to regress the object positions, once on the
demonstrations' own early frames (frames 0-57, every third, of the training episodes) and
once on rendered start scenes (`auxiliary.scenes`), and prints the median position error
on the held-out episodes' first frame (decoded from the dataset's video, as training sees
it) every `--every` steps. One torch thread.

    python benchmarks/scene_localization.py transfer_cube
    python benchmarks/scene_localization.py insertion --size 128
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from rtvla.model.config import FlowModelConfig
from rtvla.model.prefix import KeypointStem, prepare_images
from rtvla.training.augment import random_shift
from rtvla.training.config import ENVIRONMENT_STATE, SceneRenderConfig
from rtvla.training.data import open_dataset
from rtvla.training.scenes import render_scenes

EARLY_FRAMES = list(range(0, 60, 3))


def demo_frames(root: str, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(E, F, 3, s, s) early top-camera frames and (E, F, objects * 3) positions."""
    source = open_dataset(root, ["top"], extra_features=[ENVIRONMENT_STATE])
    images, positions = [], []
    for i in source.episode_indices:
        ep = source.episode(i)
        frames = torch.as_tensor(np.asarray(ep["observation.images.top"])[EARLY_FRAMES])
        images.append(prepare_images(frames, size))
        poses = np.asarray(ep[ENVIRONMENT_STATE], dtype=np.float32)[EARLY_FRAMES]
        positions.append(torch.as_tensor(poses.reshape(len(poses), -1, 7)[..., :3]))
    return torch.stack(images), torch.stack(positions).flatten(2)


def train_stem(
    images: torch.Tensor,
    targets: torch.Tensor,
    test_images: torch.Tensor,
    test_targets: torch.Tensor,
    steps: int,
    every: int,
    shift: float,
) -> list[tuple[int, float]]:
    """Train a fresh stem + head on (images, targets); (step, held-out median error m)."""
    torch.manual_seed(0)
    mean, std = targets.mean(0), targets.std(0).clamp_min(1e-3)
    stem = KeypointStem(16, 32)
    head = nn.Sequential(nn.Linear(32, 256), nn.GELU(), nn.Linear(256, targets.shape[1]))
    opt = torch.optim.AdamW([*stem.parameters(), *head.parameters()], lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    curve = []
    for step in range(1, steps + 1):
        index = torch.randint(0, len(images), (32,), generator=gen)
        batch = random_shift(images[index], shift, gen)
        loss = ((head(stem(batch).flatten(1)) - (targets[index] - mean) / std) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % every == 0:
            with torch.no_grad():
                pred = head(stem(test_images).flatten(1)) * std + mean
            err = (pred - test_targets).view(len(pred), -1, 3).norm(dim=-1)
            curve.append((step, float(err.median())))
    return curve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task", choices=["transfer_cube", "insertion"])
    ap.add_argument("--root", default=None, help="default: data/cameras_TASK")
    ap.add_argument("--size", type=int, default=96, help="top camera side (px)")
    ap.add_argument("--scenes", type=int, default=5000)
    ap.add_argument("--held-out", type=int, default=24, help="last N episodes")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--every", type=int, default=250)
    ap.add_argument("--shift", type=float, default=0.05)
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    images, positions = demo_frames(args.root or f"data/cameras_{args.task}", args.size)
    n = len(images) - args.held_out
    test_images, test_targets = images[n:, 0], positions[n:, 0]
    print(f"{len(images)} episodes loaded ({time.perf_counter() - t0:.0f} s), {n} to train on")
    objects = positions.shape[2] // 3
    model = FlowModelConfig(
        cameras=["top"], image_size=args.size, image_encoder="keypoints", aux_dim=7 * objects
    )
    scene_config = SceneRenderConfig(task=args.task, count=args.scenes)
    t1 = time.perf_counter()
    scenes = render_scenes(scene_config, model)
    print(f"{args.scenes} scenes rendered ({time.perf_counter() - t1:.0f} s)")
    scene_positions = scenes.poses.view(len(scenes), objects, 7)[..., :3].flatten(1)
    guess = (test_targets - positions[:n, 0].mean(0)).view(-1, objects, 3).norm(dim=-1)
    print(f"held-out frame 0, guessing the training mean: {100 * float(guess.median()):.2f} cm")
    runs = {
        f"{n} demonstrations, frames 0-57": (images[:n].flatten(0, 1), positions[:n].flatten(0, 1)),
        f"{args.scenes} rendered scenes": (scenes.images["top"], scene_positions),
    }
    curves = {}
    for label, (x, y) in runs.items():
        t = time.perf_counter()
        curves[label] = train_stem(
            x, y, test_images, test_targets, args.steps, args.every, args.shift
        )
        print(f"{label}: trained {args.steps} steps in {time.perf_counter() - t:.0f} s")
    print("\nmedian position error on held-out frame 0 (cm), by training step")
    print("| step | " + " | ".join(curves) + " |")
    print("|---" * (len(curves) + 1) + "|")
    for k, (step, _) in enumerate(next(iter(curves.values()))):
        row = " | ".join(f"{100 * c[k][1]:.2f}" for c in curves.values())
        print(f"| {step} | {row} |")


if __name__ == "__main__":
    main()
