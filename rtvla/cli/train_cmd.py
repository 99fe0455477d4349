"""`rtvla train CONFIG`: train the flow policy and write checkpoints."""

from __future__ import annotations

import argparse
from pathlib import Path

from rtvla import logs
from rtvla.cli.common import ConfigError, add_config_args, fail, flag_overrides, load_model
from rtvla.interfaces.base import ParamsError
from rtvla.plugins.registry import PluginError


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train the flow policy")
    add_config_args(p, "training config (see configs/train_*.yaml)", "optimizer.lr=1e-4")
    p.add_argument("--steps", type=int, help="override steps")
    p.add_argument("--out", type=Path, metavar="DIR", help="override out_dir")
    p.add_argument("--dataset", metavar="DIR", help="train on this LeRobot dataset")
    p.add_argument(
        "--resume",
        metavar="CKPT",
        help="continue from a checkpoint ('auto': OUT_DIR/last.pt if it exists)",
    )
    p.add_argument(
        "--fine-tune",
        action="store_true",
        help="with --resume: continue although the data or run-defining config changed "
        "(deliberate fine-tuning; new data gets its own normalization stats)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


def _overrides(args: argparse.Namespace) -> list[str]:
    extra = flag_overrides(args, {"steps": "steps", "out": "out_dir"})
    if args.dataset is not None:
        extra += ["dataset.kind=lerobot", f"dataset.root={args.dataset}"]
    if args.no_progress:
        extra.append("progress=false")
    return extra


def handle(args: argparse.Namespace) -> int:
    from rtvla.model.checkpoint import CheckpointError
    from rtvla.training.config import TrainConfig

    try:
        config = load_model(args, TrainConfig, _overrides(args))
    except ConfigError as exc:
        return fail(str(exc))
    logs.configure("console", "info")
    from rtvla.training.trainer import Trainer

    resume = args.resume
    if args.fine_tune and resume is None:
        return fail("--fine-tune needs --resume CKPT (to start from weights, set init_from)")
    if resume == "auto":
        last = Path(config.out_dir) / "last.pt"
        resume = last if last.exists() else None
    try:
        trainer = Trainer(config, resume=resume, fine_tune=args.fine_tune)
    except (CheckpointError, PluginError, ParamsError, ValueError, FileNotFoundError) as exc:
        from rtvla.cli.recipes import with_recipe

        root = config.dataset.root if config.dataset.kind == "lerobot" else None
        return fail(with_recipe(str(exc), root, resume or config.init_from))
    print(
        f"train {config.name}: {trainer.model.num_parameters() / 1e6:.2f} M parameters, "
        f"{len(trainer.train_data)} training frames, objective {config.objective.name}, "
        f"steps {trainer.step}..{config.steps}"
    )
    result = trainer.run()
    last = result.history[-1] if result.history else {}
    metrics = ", ".join(f"{k} {v:.4f}" for k, v in last.items() if k not in ("step",))
    print(f"done: step {result.step}, {result.steps_per_s:.2f} steps/s; {metrics}")
    print(f"checkpoint: {result.checkpoint}")
    return 0
