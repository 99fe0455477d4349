"""`rtvla eval CONFIG`: methods x conditions x trials in virtual time, paired, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from rtvla.cli.common import ConfigError, add_config_args, fail, flag_overrides, load_model


def add_parser(sub) -> None:
    p = sub.add_parser("eval", help="evaluate methods: the report's tables and figures")
    add_config_args(p, "eval config", example="trials=1")
    p.add_argument("--workers", type=int, metavar="N", help="override workers")
    p.add_argument("--backend", choices=["local", "ray"], help="override backend")
    p.add_argument("--ray-address", help="Ray cluster address (backend ray)")
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory (resumes there)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


FLAGS = {"workers": "workers", "backend": "backend", "ray_address": "ray_address"}


def handle(args: argparse.Namespace) -> int:
    from rtvla.evaluation.eval_config import EvalConfig
    from rtvla.evaluation.eval_outputs import write_outputs
    from rtvla.evaluation.harness import run_eval

    extra = flag_overrides(args, FLAGS)
    if args.out is not None:
        extra.append(f"out_dir={args.out}")
    if args.no_progress:
        extra.append("progress=false")
    try:
        cfg = load_model(args, EvalConfig, extra)
    except ConfigError as exc:
        return fail(str(exc))
    out = cfg.out_path()
    bar = None
    successes = {"n": 0}

    def on_start(total: int, reused: int) -> None:
        nonlocal bar
        if reused:
            print(f"resuming in {out}: {reused} finished trials kept, {total} to run")
        if cfg.progress and total:
            from tqdm import tqdm

            bar = tqdm(total=total, unit="trial", desc=cfg.name)

    def on_record(rec: dict, done: int, total: int) -> None:
        successes["n"] += int(rec["success"])
        if bar is not None:
            bar.set_postfix(successes=f"{successes['n']}/{done}")
            bar.update(1)

    try:
        records, info = run_eval(cfg, out, Path.cwd(), on_record, on_start)
    except ConfigError as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished trials are kept in {out}/trials; rerun to resume")
        return 130
    finally:
        if bar is not None:
            bar.close()
    res = write_outputs(cfg, records, info, out, figures=not args.no_figures)
    for m in res["methods"]:
        lo, hi = m["wilson"]
        t = "-" if m["mean_time_s"] is None else f"{m['mean_time_s']:.2f} s"
        print(f"  {m['label']:<22} {m['successes']:>3}/{m['n']:<3} [{lo:.2f}, {hi:.2f}]  mean {t}")
    print(
        f"{info['trials']} trials ({info['ran']} run, {info['reused']} reused) in "
        f"{info['wall_s']:.1f} s wall, backend {info['backend']}, {info['workers']} workers"
    )
    print(f"results: {out}/results.json, results.csv, report.md")
    return 0
