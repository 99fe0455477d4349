"""Offline joint MAE of two-stage 2 NFE vs Euler 10 NFE and uniform 2-step Euler (issue 4).

Collects scripted-expert transfer-cube demonstrations in MuJoCo (or takes a LeRobot dataset),
trains two models on the same episodes with the same seed, steps and optimizer, one with the
report's two-stage SnapFlow objective and one with plain flow matching, then runs
`rtvla offline`'s evaluator on the held-out episodes for each and prints the ratios the
targets name. The method under test is the two-stage sampler on the two-stage-trained model;
each baseline sampler runs on both models:

    two-stage / Euler-10 joint MAE   <= 1.05    (Euler-10 on either model)
    two-stage / uniform-2 joint MAE  <= 0.80    (uniform-2 on either model)

The flow-matching model's own two-stage row is printed too, for information: that model never
learned the shortcut (s < t) the second stage asks for.

    python benchmarks/offline_samplers.py           # ~25 min on a shared 2-core CPU box
    python benchmarks/offline_samplers.py --episodes 40 --steps 6000 --device cuda
    python benchmarks/offline_samplers.py --dataset data/transfer_cube --cameras top
    # the shipped recipe: both models fine-tune the same flow-matching phase-1 checkpoint
    python benchmarks/offline_samplers.py --train-config configs/train_default_finetune.yaml \
        --dataset data/transfer_cube_default --steps 3000 --val-episodes 10

Everything lands in --out (dataset, checkpoints, offline.json and PNG per model); a second run
with the same arguments reuses the dataset and finished checkpoints.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from rtvla.evaluation.config import OfflineConfig
from rtvla.evaluation.offline import OfflineEvaluator, format_table, json_safe
from rtvla.model.checkpoint import load_checkpoint
from rtvla.training.config import TrainConfig
from rtvla.training.trainer import Trainer

TARGET_VS_EULER10 = 1.05
TARGET_VS_UNIFORM2 = 0.80
OBJECTIVES = ("two_stage", "flow_matching")


def collect(root: Path, episodes: int, cameras: list[str], size: int, seed: int) -> Path:
    """Scripted-expert transfer-cube episodes (successful or not) as a LeRobot dataset."""
    from rtvla.datasets import LeRobotDataset, LeRobotWriter
    from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams
    from rtvla.robots.mujoco_aloha.rollout import run_episodes

    if (root / "meta" / "info.json").exists():
        ds = LeRobotDataset(root)
        if ds.num_episodes == episodes:
            print(f"dataset: reusing {root} ({ds.num_episodes} episodes, {ds.num_frames} frames)")
            return root
        raise SystemExit(f"{root} holds {ds.num_episodes} episodes, not {episodes}: remove it")
    off = {"kind": "off"}  # as configs/collect_transfer_cube.yaml: a demonstration is the plan
    params = MujocoAlohaParams(
        task="transfer_cube",
        cameras=cameras,
        width=size,
        height=size,
        latency={"camera_offset": off, "camera_readout": off, "proprio": off, "command": off},
    )
    writer = LeRobotWriter(
        root,
        fps=50,
        robot_type="aloha_sim",
        features={"observation.state": (14,), "action": (14,)},
        cameras=cameras,
        image_shape=(size, size, 3),
    )
    start, successes = time.perf_counter(), 0
    seeds = [seed * 10_000 + i for i in range(episodes)]
    for ep in run_episodes(params, seeds, keep_images=bool(cameras)):
        frames = {"observation.state": ep.states, "action": ep.actions}
        frames.update({f"observation.images.{k}": v for k, v in ep.images.items()})
        writer.add_episode(frames=frames, task=ep.prompt, metadata={"success": ep.success})
        successes += int(ep.success)
    writer.finalize()
    print(
        f"dataset: collected {episodes} expert episodes ({successes} successful) in "
        f"{time.perf_counter() - start:.0f} s -> {root}"
    )
    return root


def train(args: argparse.Namespace, dataset: Path, objective: str) -> Path:
    out = Path(args.out) / objective
    last = out / "last.pt"
    if last.exists() and load_checkpoint(last).step == args.steps:
        print(f"{objective}: reusing {last}")
        return last
    (out / "metrics.jsonl").unlink(missing_ok=True)  # a fresh run, not appended to a stale one
    if args.train_config:
        config = from_train_config(args, dataset, objective, out)
    else:
        config = scratch_config(args, dataset, objective, out)
    start = time.perf_counter()
    result = Trainer(config).run()
    print(
        f"{objective}: {result.step} steps in {time.perf_counter() - start:.0f} s "
        f"({result.steps_per_s:.1f} steps/s), val_loss {result.history[-1]['val_loss']:.4f}"
    )
    return result.checkpoint


def scratch_config(
    args: argparse.Namespace, dataset: Path, objective: str, out: Path
) -> TrainConfig:
    """A model trained from scratch with the benchmark's own flags."""
    return TrainConfig.model_validate(
        {
            "name": objective,
            "seed": args.seed,
            "out_dir": str(out),
            "steps": args.steps,
            "batch_size": args.batch_size,
            "device": args.device,
            "torch_threads": args.threads,
            "progress": not args.no_progress,
            "dataset": {
                "kind": "lerobot",
                "root": str(dataset),
                "val_episodes": args.val_episodes,
            },
            "model": {
                "action_dim": 14,
                "state_dim": 14,
                "horizon": args.horizon,
                "cameras": args.cameras,
                "image_size": args.image_size,
                "patch_size": args.patch_size,
                "width": args.width,
                "heads": 4,
                "prefix_layers": 2,
                "expert_layers": 4,
            },
            "objective": {"name": objective},
            "optimizer": {
                "lr": args.lr,
                "end_lr": args.lr / 10,
                "warmup_steps": min(200, args.steps // 10),
            },
            "validation": {"every": max(1, args.steps // 4), "windows": 128},
            "checkpoint_every": max(1, args.steps // 4),
        }
    )


def from_train_config(
    args: argparse.Namespace, dataset: Path, objective: str, out: Path
) -> TrainConfig:
    """A training YAML (e.g. the shipped fine-tune recipe) with only the objective changed."""
    from rtvla.config.loading import load_raw

    raw = load_raw(args.train_config)
    raw.update(name=objective, out_dir=str(out), steps=args.steps, seed=args.seed)
    raw["progress"] = not args.no_progress
    raw["objective"] = {"name": objective}  # each objective's defaults (Algorithm 1's values)
    raw["dataset"]["root"] = str(dataset)
    raw["dataset"]["val_episodes"] = args.val_episodes
    return TrainConfig.model_validate(raw)


def evaluate(args: argparse.Namespace, dataset: Path, ckpt: Path, objective: str) -> dict:
    config = OfflineConfig.model_validate(
        {
            "name": f"{objective} model",
            "checkpoint": str(ckpt),
            "dataset": str(dataset),
            "held_out": args.val_episodes,
            "windows": args.windows,
            "samplers": [
                {"name": "euler", "params": {"steps": 10}, "label": "euler10"},
                {"name": "uniform2"},
                {"name": "two_stage"},
            ],
            "velocity_field": {"steps": 10, "windows": 32},
            "spread": {"enabled": True, "draws": 8, "windows": 64},
            "seed": args.seed,
            "device": args.device,
            "torch_threads": args.threads,
            "out_dir": str(Path(args.out) / objective / "offline"),
            "progress": not args.no_progress,
        }
    )
    result = OfflineEvaluator(config).run()
    print(format_table(result.report))
    return result.report


def summary(reports: dict[str, dict], args: argparse.Namespace, frames: str) -> str:
    """The target ratios: two-stage on the two-stage model over each baseline on each model."""
    method = reports["two_stage"]["samplers"]["two_stage"]["joint_mae"]
    lines = [
        "",
        f"Offline joint MAE (12 arm joints, rad), held-out episodes; data: {frames}; "
        f"training: {args.steps} steps, batch {args.batch_size}, same seed and data per model",
        f"method: two-stage 2 NFE on the two-stage model, joint MAE {method:.5f}",
        f"{'baseline model':<16}{'euler10':>10}{'uniform2':>10}{'(its two_stage)':>16}"
        f"{'ts/e10':>9}{'<=1.05':>8}{'ts/u2':>8}{'<=0.80':>8}",
    ]
    for objective, rep in reports.items():
        s = rep["samplers"]
        e10, u2, own = (s[k]["joint_mae"] for k in ("euler10", "uniform2", "two_stage"))
        r1, r2 = method / e10, method / u2
        lines.append(
            f"{objective:<16}{e10:>10.5f}{u2:>10.5f}{own:>16.5f}{r1:>9.3f}"
            f"{'yes' if r1 <= TARGET_VS_EULER10 else 'NO':>8}{r2:>8.3f}"
            f"{'yes' if r2 <= TARGET_VS_UNIFORM2 else 'NO':>8}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--dataset", help="use this LeRobot dataset instead of collecting one")
    p.add_argument("--episodes", type=int, default=30, help="episodes to collect")
    p.add_argument("--val-episodes", type=int, default=3, help="held out (the last ones)")
    p.add_argument("--cameras", nargs="*", default=["top"], help="cameras ([] = state only)")
    p.add_argument("--camera-size", type=int, default=64, help="rendered image size")
    p.add_argument("--image-size", type=int, default=64, help="model input image size")
    p.add_argument("--patch-size", type=int, default=8)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument(
        "--train-config",
        help="train both models from this YAML, objective swapped (model flags then unused)",
    )
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--windows", type=int, default=256, help="evaluated held-out frames")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads (more thrash on a busy box)"
    )
    p.add_argument("--out", default="runs/bench_offline_samplers")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.dataset:
        dataset = Path(args.dataset)
    else:
        dataset = collect(out / "data", args.episodes, args.cameras, args.camera_size, args.seed)
    from rtvla.datasets import LeRobotDataset

    ds = LeRobotDataset(dataset)
    frames = (
        f"{ds.num_episodes} episodes / {ds.num_frames} frames "
        f"({args.val_episodes} held out), "
        + (
            f"trained from {args.train_config}"
            if args.train_config
            else f"cameras {args.cameras or 'none'}"
        )
    )
    reports = {}
    for objective in OBJECTIVES:
        ckpt = train(args, dataset, objective)
        reports[objective] = evaluate(args, dataset, ckpt, objective)
    text = summary(reports, args, frames)
    print(text)
    (out / "summary.txt").write_text(text + "\n")
    (out / "summary.json").write_text(
        json.dumps(json_safe({"args": vars(args), "reports": reports}), indent=2)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
