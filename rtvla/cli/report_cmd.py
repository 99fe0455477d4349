"""`rtvla report RUN_DIR`: continuity metrics, Eq. 1 timing and Table 1 delays of a run."""

from __future__ import annotations

import argparse
from pathlib import Path

from rtvla.cli.common import fail


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="metrics and figures of a recorded run directory")
    p.add_argument("run_dir", type=Path, help="a run directory written by `rtvla run`")
    p.add_argument("--out", type=Path, metavar="DIR", help="output (default RUN_DIR/report)")
    p.add_argument("--joint", default="left_j3", help="joint of the tables (default left_j3)")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from rtvla.evaluation.run_report import report_run
    from rtvla.evaluation.trace_io import TraceFormatError

    try:
        doc = report_run(args.run_dir, args.out, args.joint)
    except (TraceFormatError, ValueError) as exc:
        return fail(str(exc))
    out = args.out or args.run_dir / "report"
    p = doc["pooled"]
    if p:
        tg = "undefined" if p["tail_gap"] is None else f"{p['tail_gap']:.4f}"
        sg = "undefined" if p["switch_gap"] is None else f"{p['switch_gap']:.4f}"
        print(
            f"{len(doc['episodes'])} episodes; {doc['joint']}: Tail Gap {tg} rad "
            f"(n(Omega) {p['n_omega']}), Switch Gap {sg} rad (n(B) {p['n_b']})"
        )
    rt = doc["eq1_ms"].get("T_roundtrip")
    if rt:
        print(f"round trip ms: median {rt['median']:.2f} p90 {rt['p90']:.2f} p99 {rt['p99']:.2f}")
    print(f"report: {out}/report.md, report.json")
    return 0
