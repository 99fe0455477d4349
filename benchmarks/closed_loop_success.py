"""Closed-loop success of a flow checkpoint on the MuJoCo robot, per condition and sampler.

Runs `configs/demo.yaml` (transfer_cube, synchronous execution, latency chain off, model
latency 0, virtual clock) with the given checkpoint, N episodes per condition from seed
`--seed` (held-out scenes: the default demonstrations used seeds 0..299), once per sampler,
and prints success per condition with 95% Wilson intervals and the mean completion time of
the successful episodes. Conditions run in parallel worker processes (`--jobs`).

    python benchmarks/closed_loop_success.py                        # Euler-10, 50 per condition
    python benchmarks/closed_loop_success.py --samplers euler10 two_stage --episodes 50
    python benchmarks/closed_loop_success.py --config configs/demo_cameras.yaml \
        --checkpoint checkpoints/default/transfer_cube_cameras.pt
    python benchmarks/closed_loop_success.py --config configs/demo_multimodal_insertion.yaml \
        --checkpoint runs/two_stage_multimodal_long/ts_finetune/model.pt --conditions default \
        --samplers two_stage euler10 euler2 --jobs 1        # insertion: one condition
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from rtvla.cli.common import add_overrides_arg

SAMPLERS = {
    "euler10": ("euler", {"steps": 10}),
    "euler5": ("euler", {"steps": 5}),
    "euler2": ("euler", {"steps": 2}),
    "uniform2": ("uniform2", {}),
    "two_stage": ("two_stage", {}),
}
CONDITIONS = ["small_purple", "large_pink", "medium_red"]


def run_condition(
    config: str,
    checkpoint: str,
    sampler: str,
    condition: str,
    episodes: int,
    seed: int,
    overrides: list[str],
) -> dict:
    """One agent run in virtual time: `episodes` episodes of one condition."""
    import structlog

    from rtvla import logs
    from rtvla.config.loading import apply_overrides, load_raw, validate
    from rtvla.runtime.agent import Agent

    name, params = SAMPLERS[sampler]
    raw = apply_overrides(
        load_raw(config),
        [
            f"seed={seed}",
            f"episodes={episodes}",
            f"robot.params.conditions=[{condition}]",
            f"policy.params.checkpoint={checkpoint}",
            f"sampler.name={name}",
            "status.enabled=false",
            "trace.enabled=false",
            *overrides,
        ],
    )
    raw["sampler"]["params"] = params
    cfg = validate(raw)
    logs.configure("console", "warning")
    start = time.perf_counter()
    result = Agent(cfg).run()
    structlog.reset_defaults()
    s = result.summary
    if result.error:
        raise RuntimeError(f"{sampler}/{condition}: run stopped by an error: {result.error}")
    times = [e["elapsed_s"] for e in s["episode_results"] if e["success"]]
    return {
        "sampler": sampler,
        "condition": condition,
        "successes": int(s["successes"]),
        "episodes": int(s["episodes"]),
        "mean_time_s": sum(times) / len(times) if times else None,
        # stage reward (0 no touch .. 4 success) each episode reached: where failures stop
        "rewards": [e["reward"] for e in s["episode_results"]],
        "wall_s": time.perf_counter() - start,
    }


def main() -> None:
    from rtvla.evaluation.success import wilson

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/demo.yaml")
    p.add_argument("--checkpoint", default="checkpoints/default/transfer_cube_state.pt")
    p.add_argument("--samplers", nargs="+", default=["euler10"], choices=sorted(SAMPLERS))
    p.add_argument("--conditions", nargs="+", default=CONDITIONS)
    p.add_argument("--episodes", type=int, default=50, help="episodes per condition")
    p.add_argument("--seed", type=int, default=1000, help="seed of each condition's first episode")
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--json", type=Path, help="also write the rows here")
    add_overrides_arg(p, example="clock.model_latency.ms=60")
    args = p.parse_args()
    if not Path(args.checkpoint).is_file():
        p.error(f"checkpoint not found: {args.checkpoint}")

    jobs = [(s, c) for s in args.samplers for c in args.conditions]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [
            pool.submit(
                run_condition,
                args.config,
                args.checkpoint,
                s,
                c,
                args.episodes,
                args.seed,
                args.overrides,
            )
            for s, c in jobs
        ]
        rows = [f.result() for f in futures]
    wall = time.perf_counter() - start

    print(
        f"closed-loop success, {args.checkpoint}, {args.config} (sync, no latency, virtual "
        f"clock), seeds {args.seed}..{args.seed + args.episodes - 1} per condition"
    )
    print(
        f"  {'sampler':<10} {'condition':<14} {'success':>9} {'rate':>6}  {'95% CI':>14}  "
        f"{'time':>7}  failures by stage reached (0 1 2 3)"
    )
    for sampler in args.samplers:
        mine = [r for r in rows if r["sampler"] == sampler]
        total = {
            "condition": "all",
            "successes": 0,
            "episodes": 0,
            "mean_time_s": None,
            "rewards": [],
        }
        for r in mine:
            total["successes"] += r["successes"]
            total["episodes"] += r["episodes"]
            total["rewards"] += r["rewards"]
        for r in [*mine, total]:
            ok, n = r["successes"], r["episodes"]
            lo, hi = wilson(ok, n)
            t = "-" if r["mean_time_s"] is None else f"{r['mean_time_s']:.2f} s"
            stages = " ".join(str(sum(int(x) == k for x in r["rewards"])) for k in range(4))
            print(
                f"  {sampler:<10} {r['condition']:<14} {ok:>4}/{n:<4} {ok / n:>6.1%}  "
                f"[{lo:.3f}, {hi:.3f}]  {t:>7}  {stages}"
            )
    print(f"  {sum(r['episodes'] for r in rows)} episodes in {wall:.0f} s wall, {args.jobs} jobs")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
