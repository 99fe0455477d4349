"""Options and loading shared by the subcommands that take a YAML config."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from rtvla.config.loading import ConfigError, apply_overrides, load_raw, validate
from rtvla.config.models import RunConfig
from rtvla.interfaces.base import format_validation_error

M = TypeVar("M", bound=BaseModel)


def add_config_args(
    p: argparse.ArgumentParser, what: str = "config", example: str = "rates.publish_hz=100"
) -> None:
    p.add_argument("config", help=f"YAML {what} file")
    add_overrides_arg(p, example)


def add_overrides_arg(p: argparse.ArgumentParser, example: str = "rates.publish_hz=100") -> None:
    """`--set KEY=VALUE` (repeatable), collected in `args.overrides`."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a config value, e.g. --set {example} (repeatable)",
    )


def flag_overrides(args: argparse.Namespace, flags: dict[str, str]) -> list[str]:
    """`key=value` overrides for the CLI flags that stand for config keys ({attr: key})."""
    return [
        f"{key}={getattr(args, attr)}"
        for attr, key in flags.items()
        if getattr(args, attr, None) is not None
    ]


def fail(message: str, code: int = 2) -> int:
    print(f"rtvla: error: {message}", file=sys.stderr)
    return code


def load(args: argparse.Namespace, extra: Iterable[str] = ()) -> RunConfig:
    """The run config: YAML, `--set` overrides, then `extra`; plugin params validated."""
    raw = apply_overrides(load_raw(args.config), [*args.overrides, *extra])
    return validate(raw)


def load_model(args: argparse.Namespace, model: type[M], extra: Iterable[str] = ()) -> M:
    """Any other config model (training, offline), with the same overrides and errors."""
    raw = apply_overrides(load_raw(args.config), [*args.overrides, *extra])
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, "")) from exc


__all__ = ["ConfigError", "add_config_args", "fail", "flag_overrides", "load", "load_model"]
