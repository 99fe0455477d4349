"""Options shared by subcommands that take a config."""

from __future__ import annotations

import argparse
import sys

from rtvla.config.loading import ConfigError, apply_overrides, load_raw, validate
from rtvla.config.models import RunConfig


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="YAML config file")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set rates.publish_hz=100 (repeatable)",
    )


def fail(message: str) -> int:
    print(f"rtvla: error: {message}", file=sys.stderr)
    return 2


def load(args: argparse.Namespace, extra: list[str] | None = None) -> RunConfig:
    raw = apply_overrides(load_raw(args.config), [*args.overrides, *(extra or [])])
    return validate(raw)


__all__ = ["ConfigError", "add_config_args", "fail", "load"]
