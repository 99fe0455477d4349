"""`rtvla offline CONFIG`: per-sampler action errors on held-out demonstrations."""

from __future__ import annotations

import argparse
from pathlib import Path

from pydantic import ValidationError

from rtvla.cli.common import fail
from rtvla.config.loading import ConfigError, apply_overrides, load_raw
from rtvla.interfaces.base import ParamsError, format_validation_error
from rtvla.plugins.registry import PluginError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "offline",
        help="offline action error per sampler on held-out demonstrations",
        description="Joint MAE/RMSE/P95/max, gripper MAE, TCP errors and inference time per "
        "sampler, and the velocity-field analysis of Euler sampling; writes a JSON file and a "
        "PNG plot to out_dir.",
    )
    p.add_argument("config", help="YAML offline config (see configs/offline_transfer_cube.yaml)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set windows=64 (repeatable)",
    )
    p.add_argument("--checkpoint", metavar="CKPT", help="override checkpoint")
    p.add_argument("--dataset", metavar="DIR", help="override dataset")
    p.add_argument("--out", type=Path, metavar="DIR", help="override out_dir")
    p.add_argument("--windows", type=int, metavar="N", help="override windows")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


def _overrides(args: argparse.Namespace) -> list[str]:
    extra = list(args.overrides)
    if args.checkpoint is not None:
        extra.append(f"checkpoint={args.checkpoint}")
    if args.dataset is not None:
        extra.append(f"dataset={args.dataset}")
    if args.out is not None:
        extra.append(f"out_dir={args.out}")
    if args.windows is not None:
        extra.append(f"windows={args.windows}")
    if args.no_progress:
        extra.append("progress=false")
    return extra


def handle(args: argparse.Namespace) -> int:
    from rtvla.evaluation.config import OfflineConfig
    from rtvla.training.checkpoint import CheckpointError

    try:
        raw = apply_overrides(load_raw(args.config), _overrides(args))
        config = OfflineConfig.model_validate(raw)
    except ConfigError as exc:
        return fail(str(exc))
    except ValidationError as exc:
        return fail(format_validation_error(exc, ""))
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
        return fail(str(exc))
    result = evaluator.run()
    print(format_table(result.report))
    print(f"json: {result.json_path}")
    if result.plot_path is not None:
        print(f"plot: {result.plot_path}")
    return 0
