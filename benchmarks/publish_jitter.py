"""Publication lateness while a torch model infers back-to-back on the CPU.

Conditions, each in its own fresh process, interleaved round-robin in the same run:
- floor: a bare `time.sleep` deadline loop in an otherwise idle process (the noise floor);
- baseline: a publisher thread using `time.sleep` beside a torch inference thread in the same
  process (the design of the report's client);
- rtvla-thread / rtvla-process / rtvla-pinned: rtvla's agent (uvloop, timerfd publisher,
  trace on) with the flow policy computing in a worker thread, in a worker process, or in a
  worker process pinned to the last CPU with one torch thread;
- rtvla-rt: as rtvla-pinned, with the worker at nice 10 and the event loop thread under
  SCHED_FIFO (`realtime.priority: 50`; needs root or CAP_SYS_NICE).
- baseline-gil / rtvla-thread-gil / rtvla-process-gil: the same three designs with a policy
  that holds the GIL for a share of each call, as real policy code does (openpi-style input
  transforms, tokenization, image decoding, post-processing in Python): the `scripted` policy
  with `--call-ms` per call, `--gil-share` of it pure-Python work and the rest a GIL-free wait
  (a GPU kernel's). The torch model above releases the GIL in every op, which hides the
  difference between the designs; this condition shows it.

Every condition publishes the same number of ticks at each rate (so p99 at 50 Hz is not two
samples), and the torch conditions run the same model (the `flow` policy, 10 Euler NFE). The
machine pauses processes at times, so the targets are ratios within one run: rtvla's p99
lateness and missed ticks at most 1.2x the floor's and at most half the baseline's. Each run
also reports the VM's steal time (from /proc/stat): the pauses no scheduling in the guest can
remove, which grow when the guest's CPUs are busy.

    python benchmarks/publish_jitter.py [--ticks 1000] [--repeats 5] [--rates 50 200 500]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

CONDITIONS = [
    "floor",
    "baseline",
    "rtvla-thread",
    "rtvla-process",
    "rtvla-pinned",
    "rtvla-rt",
    "baseline-gil",
    "rtvla-thread-gil",
    "rtvla-process-gil",
]
DEFAULT_CONDITIONS = ["floor", "baseline", "rtvla-thread", "rtvla-rt"]
GIL_CONDITIONS = ["floor", "baseline-gil", "rtvla-thread-gil", "rtvla-process-gil"]


def steal_seconds() -> float:
    """The VM's cumulative steal time over all CPUs (/proc/stat), 0 where not reported."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


# --- the model --------------------------------------------------------------------------


def make_checkpoint(path: Path, width: int, layers: int) -> Path:
    import torch

    from rtvla.model.checkpoint import Checkpoint, save_checkpoint
    from rtvla.model.config import FlowModelConfig
    from rtvla.model.normalize import Normalizer
    from rtvla.model.policy import FlowPolicyModel

    torch.manual_seed(0)
    cfg = FlowModelConfig(width=width, expert_layers=layers)
    model = FlowPolicyModel(cfg)
    return save_checkpoint(path, Checkpoint(cfg, Normalizer.identity(14, 14), model.state_dict()))


def build_flow_policy(checkpoint: Path, torch_threads: int | None = None):
    from rtvla.interfaces.policy import PolicySpec
    from rtvla.plugins.factory import build_policy

    params = {"checkpoint": str(checkpoint), "torch_threads": torch_threads}
    return build_policy("flow", params, "euler", {"steps": 10}, PolicySpec(14, 14, 0.02))


def a_request(i: int):
    from rtvla.core.types import PolicyRequest, RequestPlan

    state = np.sin(np.arange(14) + i * 0.1)
    return PolicyRequest(i, state, {}, "transfer the cube", RequestPlan(0, 50), noise_seed=i)


# --- the workers (each runs in its own process) -----------------------------------------


def deadline_loop(rate: float, seconds: float, stop: threading.Event | None = None):
    """A `time.sleep` publisher to absolute deadlines; returns lateness (s) and missed ticks."""
    period = 1.0 / rate
    t0 = time.monotonic() + 0.05
    n_ticks = int(seconds * rate)
    lateness, missed, k = [], 0, 0
    while k < n_ticks:
        due = t0 + k * period
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        now = time.monotonic()
        latest = int((now - t0) / period)
        if latest > k:  # woke past the next tick: skip the passed ones
            missed += min(latest, n_ticks) - k
            k = latest
            if k >= n_ticks:
                break
            due = t0 + k * period
        lateness.append(now - due)
        k += 1
    return lateness, missed


def worker_floor(rate: float, seconds: float, checkpoint: Path) -> dict:
    lateness, missed = deadline_loop(rate, seconds)
    return {"lateness": lateness, "missed": missed, "inferences": 0}


def gil_policy_params(call_ms: float, gil_share: float) -> dict:
    """A scripted policy whose call holds the GIL for `gil_share` of `call_ms`."""
    held = call_ms * gil_share
    return {"horizon": 50, "compute_ms": held, "release_ms": call_ms - held}


def build_gil_policy(call_ms: float, gil_share: float):
    from rtvla.interfaces.policy import PolicySpec
    from rtvla.plugins.factory import build_policy

    params = gil_policy_params(call_ms, gil_share)
    return build_policy("scripted", params, None, None, PolicySpec(14, 14, 0.02))


def worker_baseline(rate: float, seconds: float, checkpoint: Path, policy=None) -> dict:
    policy = policy or build_flow_policy(checkpoint)
    policy.infer(a_request(0))  # warm up
    stop = threading.Event()
    count = [0]

    def infer_forever():
        i = 0
        while not stop.is_set():
            policy.infer(a_request(i))
            i += 1
            count[0] += 1

    thread = threading.Thread(target=infer_forever, daemon=True)
    thread.start()
    lateness, missed = deadline_loop(rate, seconds)
    stop.set()
    thread.join()
    return {"lateness": lateness, "missed": missed, "inferences": count[0]}


def worker_rtvla(
    rate: float,
    seconds: float,
    checkpoint: Path,
    executor: dict,
    realtime: dict,
    policy: dict | None = None,
) -> dict:
    from rtvla.config.loading import validate
    from rtvla.runtime.agent import Agent

    with tempfile.TemporaryDirectory() as tmp:
        config = validate(
            {
                "name": "jitter",
                "duration_s": seconds,
                "clock": {"kind": "real", "start_delay_s": 0.05},
                "rates": {"observation_hz": 30, "inference_hz": None, "publish_hz": rate},
                "robot": {"name": "kinematic", "params": {"dof": 14}},
                "policy": policy or {"name": "flow", "params": {"checkpoint": str(checkpoint)}},
                "strategy": {"name": "naive_async"},
                "sampler": None if policy else {"name": "euler", "params": {"steps": 10}},
                "executor": executor,
                "realtime": realtime,
                "status": {"enabled": False},
                "log": {"level": "warning"},
            }
        )
        agent = Agent(config, run_dir=Path(tmp) / "run")
        result = agent.run()
    s = agent.stats
    return {
        "lateness": list(s.publish_lateness),
        "missed": s.missed_ticks,
        "inferences": s.chunks_received,
        "stop": result.stop_reason,
    }


def run_worker(
    condition: str, rate: float, seconds: float, checkpoint: Path, call_ms: float, gil_share: float
) -> dict:
    last_cpu = max(os.sched_getaffinity(0))
    pinned = {"kind": "process", "torch_threads": 1, "cpus": [last_cpu]}
    if condition == "floor":
        return worker_floor(rate, seconds, checkpoint)
    if condition == "baseline":
        return worker_baseline(rate, seconds, checkpoint)
    if condition == "baseline-gil":
        return worker_baseline(rate, seconds, checkpoint, build_gil_policy(call_ms, gil_share))
    if condition.endswith("-gil"):
        policy = {"name": "scripted", "params": gil_policy_params(call_ms, gil_share)}
        if condition == "rtvla-thread-gil":
            return worker_rtvla(rate, seconds, checkpoint, {"kind": "thread"}, {}, policy)
        return worker_rtvla(
            rate, seconds, checkpoint, {**pinned, "nice": 10}, {"priority": 50}, policy
        )
    setups = {
        "rtvla-thread": ({"kind": "thread"}, {}),
        "rtvla-process": ({"kind": "process"}, {}),
        "rtvla-pinned": (pinned, {}),
        "rtvla-rt": ({**pinned, "nice": 10}, {"priority": 50}),
    }
    executor, realtime = setups[condition]
    return worker_rtvla(rate, seconds, checkpoint, executor, realtime)


# --- the driver -------------------------------------------------------------------------


def stats(lateness: list[float], missed: int) -> dict:
    arr = np.asarray(lateness) * 1000.0
    return {
        "p50_ms": float(np.percentile(arr, 50)),
        "p99_ms": float(np.percentile(arr, 99)),
        "max_ms": float(arr.max()),
        "missed": int(missed),
        "ticks": int(arr.size),
    }


def spawn(
    condition: str, rate: float, seconds: float, checkpoint: Path, gil: tuple[float, float]
) -> dict:
    """Run one condition in a fresh process; adds the VM steal time seen while it ran."""
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        condition,
        "--rate",
        str(rate),
        "--seconds",
        str(seconds),
        "--checkpoint",
        str(checkpoint),
        "--call-ms",
        str(gil[0]),
        "--gil-share",
        str(gil[1]),
    ]
    steal_before = steal_seconds()
    out = subprocess.run(
        cmd, capture_output=True, text=True, check=False, timeout=seconds * 10 + 60
    )
    if out.returncode != 0:
        raise RuntimeError(f"{condition} at {rate} Hz failed:\n{out.stderr[-3000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["steal_s"] = steal_seconds() - steal_before
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ticks", type=int, default=1000, help="ticks per run, at every rate")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0, 200.0, 500.0])
    ap.add_argument("--conditions", nargs="+", default=None, choices=CONDITIONS)
    ap.add_argument(
        "--gil",
        action="store_true",
        help=f"run the GIL-holding conditions ({' '.join(GIL_CONDITIONS)})",
    )
    ap.add_argument("--call-ms", type=float, default=60.0, help="GIL conditions: ms per call")
    ap.add_argument(
        "--gil-share", type=float, default=0.2, help="GIL conditions: share of a call in Python"
    )
    ap.add_argument("--seconds", type=float, help=argparse.SUPPRESS)  # worker: run length
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--layers", type=int, default=4)
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--rate", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--checkpoint", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.conditions is None:
        args.conditions = GIL_CONDITIONS if args.gil else DEFAULT_CONDITIONS

    if args.worker:
        result = run_worker(
            args.worker, args.rate, args.seconds, args.checkpoint, args.call_ms, args.gil_share
        )
        print(json.dumps(result))
        return 0

    with tempfile.TemporaryDirectory() as tmp:
        ckpt = make_checkpoint(Path(tmp) / "bench.pt", args.width, args.layers)
        policy = build_flow_policy(ckpt, torch_threads=1)
        policy.infer(a_request(0))
        times = []
        for i in range(10):
            t = time.perf_counter()
            policy.infer(a_request(i))
            times.append(time.perf_counter() - t)
        print(
            f"model: flow width {args.width} x {args.layers} expert layers, 10 NFE, "
            f"{np.median(times) * 1e3:.1f} ms per call alone; CPUs {os.cpu_count()}"
        )
        if any(c.endswith("-gil") for c in args.conditions):
            print(
                f"GIL conditions: scripted policy, {args.call_ms:.0f} ms per call, "
                f"{args.gil_share:.0%} of it pure-Python work holding the GIL "
                f"({args.call_ms * args.gil_share:.1f} ms), the rest a GIL-free wait"
            )
        runs: dict[tuple[float, str], list[dict]] = {}
        for rep in range(args.repeats):
            for rate in args.rates:
                seconds = args.ticks / rate
                for cond in args.conditions:
                    r = spawn(cond, rate, seconds, ckpt, (args.call_ms, args.gil_share))
                    s = stats(r["lateness"], r["missed"])
                    s["infer_per_s"] = r["inferences"] / seconds
                    s["steal_ms_per_s"] = r["steal_s"] * 1e3 / seconds
                    runs.setdefault((rate, cond), []).append(s)
                    print(
                        f"  rep {rep} {rate:>5.0f} Hz {cond:<14} p99 {s['p99_ms']:7.3f} ms "
                        f"missed {s['missed']} steal {s['steal_ms_per_s']:.0f} ms/s",
                        flush=True,
                    )

    # Each figure is the median over the repeats (the machine's pauses come in bursts).
    rows = []
    header = (
        f"{'rate':>6} {'condition':<14} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} "
        f"{'missed':>7} {'infer/s':>8} {'p99/floor':>10} {'p99/base':>9} "
        f"{'miss/floor':>10} {'miss/base':>9} {'steal ms/s':>10}"
    )
    print(f"\nmedians over {args.repeats} repeats of {args.ticks} ticks\n" + header)
    print("-" * len(header))
    for rate in args.rates:
        med = {cond: _median_row(runs[(rate, cond)]) for cond in args.conditions}
        floor, base = med.get("floor"), med.get("baseline") or med.get("baseline-gil")
        for cond in args.conditions:
            m = med[cond]
            m["p99_vs_floor"] = _div(m["p99_ms"], floor and floor["p99_ms"])
            m["p99_vs_baseline"] = _div(m["p99_ms"], base and base["p99_ms"])
            m["missed_vs_floor"] = _div(m["missed"], floor and floor["missed"])
            m["missed_vs_baseline"] = _div(m["missed"], base and base["missed"])
            rows.append({"rate_hz": rate, "condition": cond, **m, "runs": runs[(rate, cond)]})
            print(
                f"{rate:>6.0f} {cond:<14} {m['p50_ms']:8.3f} {m['p99_ms']:8.3f} "
                f"{m['max_ms']:8.2f} {m['missed']:7.1f} {m['infer_per_s']:8.1f} "
                f"{_ratio(m['p99_vs_floor']):>10} {_ratio(m['p99_vs_baseline']):>9} "
                f"{_ratio(m['missed_vs_floor']):>10} {_ratio(m['missed_vs_baseline']):>9} "
                f"{m['steal_ms_per_s']:10.1f}"
            )
    print("\ntargets: rtvla p99 and missed <= 1.2x floor and <= 0.5x baseline")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


def _median_row(runs: list[dict]) -> dict:
    keys = ("p50_ms", "p99_ms", "max_ms", "missed", "infer_per_s", "steal_ms_per_s")
    return {k: float(np.median([r[k] for r in runs])) for k in keys}


def _div(a: float, b: float | None) -> float | None:
    if b is None:
        return None
    if b == 0:
        return 0.0 if a == 0 else float("inf")
    return a / b


def _ratio(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}x"


if __name__ == "__main__":
    sys.exit(main())
