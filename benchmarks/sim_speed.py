"""MuJoCo ALOHA robot: virtual-time speed and real-time physics lag, against baselines.

1. Virtual time: simulated seconds per wall second of `rtvla run` with the expert policy on
   transfer_cube, cameras off and with three 224x224 cameras, next to the kinematic test robot
   in the same agent (the baseline: the runtime's own cost).
2. Real time: physics lag (wall time minus sim time) and publish lateness with three cameras,
   idle and under CPU load (busy processes), next to the kinematic robot's publish lateness
   under the same load (does the physics thread or rendering hurt publication?).

    python benchmarks/sim_speed.py [--real-seconds 6] [--load 1]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from pathlib import Path

import yaml

from rtvla import logs
from rtvla.config.loading import validate
from rtvla.runtime.agent import Agent

ROOT = Path(__file__).resolve().parents[1]


def config(
    robot: str,
    cameras: list[str],
    clock: str,
    seconds: float,
    policy: str = "scripted",
    render_processes: int = 0,
) -> dict:
    raw = yaml.safe_load((ROOT / "configs" / "sim_transfer_cube.yaml").read_text())
    raw.update({"episodes": None, "duration_s": seconds})
    raw["clock"]["kind"] = clock
    raw["trace"] = {"enabled": False}
    raw["status"] = {"enabled": False}
    raw["log"] = {"level": "warning"}
    raw["robot"]["params"]["cameras"] = cameras
    raw["robot"]["params"]["conditions"] = ["medium_red"]
    raw["robot"]["params"]["time_limit_s"] = seconds + 1
    raw["robot"]["params"]["render_processes"] = render_processes
    if policy == "scripted":  # the same cheap policy for every robot: a fair baseline
        raw["policy"] = {"name": "scripted", "params": {"horizon": 50, "amplitude": 0.1}}
    if clock == "real":  # policy compute in a subprocess: what is left is the robot's cost
        raw["executor"] = {"kind": "process"}
    if robot == "kinematic":
        raw["robot"] = {"name": "kinematic", "params": {"dof": 14}}
    return raw


def run(raw: dict) -> tuple[dict, float, Agent]:
    agent = Agent(validate(raw))
    start = time.perf_counter()
    result = agent.run()
    return result.summary, time.perf_counter() - start, agent


def busy(stop) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def virtual_table(seconds: float) -> None:
    print(f"\nvirtual time, {seconds:.0f} s simulated per run")
    print(f"  {'robot':<28} {'wall s':>7} {'sim s / wall s':>15} {'vs kinematic':>13}")
    cams3 = ["top", "left_wrist", "right_wrist"]
    pool = max(1, (mp.cpu_count() or 2) - 1)
    rows = [
        ("kinematic (baseline)", "kinematic", [], "scripted", 0),
        ("mujoco_aloha, cameras off", "mujoco_aloha", [], "scripted", 0),
        ("mujoco_aloha, 3 x 224x224", "mujoco_aloha", cams3, "scripted", 0),
        (f"  rendered ahead, {pool} procs", "mujoco_aloha", cams3, "scripted", pool),
        ("  + expert policy (IK plan)", "mujoco_aloha", [], "expert", 0),
    ]
    base = None
    for label, robot, cams, policy, procs in rows:
        summary, wall, _ = run(config(robot, cams, "virtual", seconds, policy, procs))
        speed = summary["clock_time_s"] / wall
        base = base or speed
        print(f"  {label:<28} {wall:>7.2f} {speed:>15.1f} {speed / base:>12.2f}x")


def real_table(seconds: float, load: int) -> None:
    print(f"\nreal time, {seconds:.0f} s per run, 224x224 cameras, policy in a subprocess, ms")
    head = f"  {'robot':<14} {'load':>4} {'lag p50':>8} {'lag p99':>8} {'lag max':>8}"
    print(head + f" {'late p50':>9} {'late p99':>9} {'late max':>9} {'missed':>7} {'r-late':>7}")
    cams = ["top", "left_wrist", "right_wrist"]
    for n_load in (0, load):
        stop = mp.Event()
        procs = [mp.Process(target=busy, args=(stop,), daemon=True) for _ in range(n_load)]
        for p in procs:
            p.start()
        try:
            for robot, cameras in (
                ("kinematic", []),
                ("mujoco_aloha", []),
                ("mujoco_aloha", cams),
            ):
                summary, _, agent = run(config(robot, cameras, "real", seconds))
                late = summary["publish_lateness_ms"]
                info = agent.robot.describe()
                lag = info.get("physics_lag", {})

                def f(v):
                    return "-" if v is None else f"{v:.2f}"

                label = robot if robot == "kinematic" else f"mujoco {len(cameras)} cams"
                print(
                    f"  {label:<14} {n_load:>4} {f(lag.get('p50_ms')):>8} "
                    f"{f(lag.get('p99_ms')):>8} {f(lag.get('max_ms')):>8} {f(late['p50']):>9} "
                    f"{f(late['p99']):>9} {f(late['max']):>9} {summary['missed_ticks']:>7}"
                    f" {info.get('render_late', '-'):>7}"
                )
        finally:
            stop.set()
            for p in procs:
                p.join()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--virtual-seconds", type=float, default=8.0)
    ap.add_argument("--real-seconds", type=float, default=6.0)
    ap.add_argument("--load", type=int, default=1, help="busy processes in the loaded runs")
    args = ap.parse_args()
    logs.configure("console", "warning")
    print(f"cpus: {mp.cpu_count()}")
    if args.virtual_seconds > 0:
        virtual_table(args.virtual_seconds)
    if args.real_seconds > 0:
        real_table(args.real_seconds, args.load)


if __name__ == "__main__":
    main()
