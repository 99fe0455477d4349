"""`rtvla calibrate CONFIG`: the report's latency calibration (sec. 3.1) against a robot."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rtvla.cli.common import ConfigError, add_config_args, fail, load_model


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="estimate camera, feedback and command delays")
    add_config_args(p, "calibration config", example="amplitude_rad=0.1")
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory")
    p.add_argument(
        "--no-servo-reference",
        action="store_true",
        help="skip the second session that measures the joint servo's own response",
    )
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from rtvla.evaluation.calibrate import (
        CalibrateConfig,
        calibrate,
        comparison,
        render_table,
        servo_reference,
        truth_lag_ms,
        write_result,
    )

    extra = [] if args.out is None else [f"out_dir={args.out}"]
    try:
        cfg = load_model(args, CalibrateConfig, extra)
    except ConfigError as exc:
        return fail(str(exc))
    start = time.perf_counter()
    try:
        # truth: the simulator's joint angle is recorded beside, for the 'injected' column
        # only; the estimate reads images and reported stamps
        result, rec = calibrate(cfg, truth=True)
        servo = None if args.no_servo_reference else servo_reference(cfg)
    except ValueError as exc:
        return fail(str(exc))
    rows = comparison(result, cfg, servo, truth_lag_ms(rec, cfg))
    result["comparison"] = rows
    result["wall_s"] = time.perf_counter() - start
    path = write_result(result, cfg.out_dir)
    table = render_table(rows)
    (path.parent / "calibration.md").write_text(f"# Calibration `{cfg.name}`\n\n{table}\n")
    print(table)
    print(f"offsets_ms: {json.dumps(result['offsets_ms'])}")
    print(f"written: {path} ({result['wall_s']:.0f} s)")
    return 0
