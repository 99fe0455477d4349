"""`rtvla offline CONFIG`: per-sampler action errors on held-out demonstrations."""

from __future__ import annotations

import argparse
from pathlib import Path

from rtvla.cli.common import ConfigError, add_config_args, fail, flag_overrides, load_model
from rtvla.interfaces.base import ParamsError
from rtvla.plugins.registry import PluginError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "offline",
        help="offline action error per sampler on held-out demonstrations",
        description="Joint MAE/RMSE/P95/max, gripper MAE, TCP errors and inference time per "
        "sampler, and the velocity-field analysis of Euler sampling; optionally (config blocks "
        "integration, modes) each sampler's error against the model's own Euler-100 solution "
        "and mode coverage on multimodal data; writes a JSON file and a PNG plot to out_dir.",
    )
    add_config_args(p, "offline config (see configs/offline_transfer_cube.yaml)", "windows=64")
    p.add_argument("--checkpoint", metavar="CKPT", help="override checkpoint")
    p.add_argument("--dataset", metavar="DIR", help="override dataset")
    p.add_argument("--out", type=Path, metavar="DIR", help="override out_dir")
    p.add_argument("--windows", type=int, metavar="N", help="override windows")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


FLAGS = {"checkpoint": "checkpoint", "dataset": "dataset", "out": "out_dir", "windows": "windows"}


def _overrides(args: argparse.Namespace) -> list[str]:
    return flag_overrides(args, FLAGS) + (["progress=false"] if args.no_progress else [])


def handle(args: argparse.Namespace) -> int:
    from rtvla.evaluation.config import OfflineConfig
    from rtvla.model.checkpoint import CheckpointError

    try:
        config = load_model(args, OfflineConfig, _overrides(args))
    except ConfigError as exc:
        return fail(str(exc))
    from rtvla.cli.recipes import with_recipe
    from rtvla.evaluation.offline import OfflineEvaluator, format_table

    try:
        evaluator = OfflineEvaluator(config)
    except (
        CheckpointError,
        PluginError,
        ParamsError,
        ValueError,
        KeyError,
        FileNotFoundError,
    ) as exc:
        return fail(with_recipe(str(exc), config.dataset, config.checkpoint))
    try:
        result = evaluator.run()
    except (ValueError, KeyError) as exc:  # e.g. the dataset lacks what the checkpoint reads
        return fail(str(exc))
    print(format_table(result.report))
    print(f"json: {result.json_path}")
    if result.plot_path is not None:
        print(f"plot: {result.plot_path}")
    return 0
