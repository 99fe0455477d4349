"""`rtvla <command>`: dispatch to the subcommand modules."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from rtvla import __version__
from rtvla.cli import (
    collect_cmd,
    config_cmd,
    offline_cmd,
    plugins_cmd,
    run_cmd,
    serve_cmd,  # the policy server
    train_cmd,
)

COMMANDS = [run_cmd, config_cmd, plugins_cmd, train_cmd, offline_cmd, collect_cmd, serve_cmd]

from rtvla.cli import calibrate_cmd, eval_cmd, report_cmd  # noqa: E402  (evaluation)

COMMANDS += [eval_cmd, report_cmd, calibrate_cmd]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rtvla", description=__doc__)
    parser.add_argument("--version", action="version", version=f"rtvla {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.handler(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
