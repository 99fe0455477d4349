"""`rtvla config CONFIG`: print the resolved config (defaults and plugin params filled in)."""

from __future__ import annotations

import argparse

import yaml

from rtvla.cli.common import ConfigError, add_config_args, fail, load


def add_parser(sub) -> None:
    p = sub.add_parser("config", help="print the resolved config")
    add_config_args(p)
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    try:
        config = load(args)
    except ConfigError as exc:
        return fail(str(exc))
    print(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False), end="")
    return 0
