"""Time per policy call for Euler N = 1, 2, 5, 10 and the two-stage sampler, and the cost of
an inference-time RTC guided step (rtc_guidance hooks, `vjp` and `identity`) against a plain one.

Same model, same request, calls interleaved across samplers in a shuffled order each round
(so load drift on a shared machine hits all of them alike), median of many calls. Fits
T(N) = T_cond + N T_step on the Euler points and compares with the report (RTX 4090 D, pi0.5
in JAX: T_cond 12.06 ms, T_step 4.95 ms, 10 NFE 61.557 ms, two-stage 21.956 ms, 2.804x).
RTC: a guided step costs (T_rtc(10) - T_cond) / (T(10) - T_cond) plain steps (vjp adds a
backward pass); T_rtc(10) / T(10) is the factor by which RTC's modelled 10-NFE latency in
virtual time must be scaled.

    python benchmarks/sampler_cost.py                       # default model, random weights
    python benchmarks/sampler_cost.py --checkpoint ckpt.pt --device cuda --calls 200
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.model.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import FlowPolicyModel
from rtvla.plugins.factory import build_policy, build_sampler

REPORT = {"T_cond": 12.06, "T_step": 4.95, "euler10": 61.557, "two_stage": 21.956, "ratio": 2.804}
SAMPLERS = [
    ("euler N=1", "euler", {"steps": 1}, None),
    ("euler N=2", "euler", {"steps": 2}, None),
    ("euler N=5", "euler", {"steps": 5}, None),
    ("euler N=10", "euler", {"steps": 10}, None),
    ("uniform2", "uniform2", {}, None),
    ("two_stage", "two_stage", {}, None),
    ("rtc vjp N=10", "euler", {"steps": 10}, {"name": "rtc_guidance"}),
    (
        "rtc id N=10",
        "euler",
        {"steps": 10},
        {"name": "rtc_guidance", "params": {"guidance": "identity"}},
    ),
]


def random_checkpoint(path: Path, config: FlowModelConfig, seed: int) -> Path:
    torch.manual_seed(seed)
    model = FlowPolicyModel(config)
    with torch.no_grad():  # adaLN-zero starts at v = 0; timing does not care, but be honest
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.02)
    norm = Normalizer.identity(config.state_dim, config.action_dim)
    return save_checkpoint(path, Checkpoint(config, norm, model.state_dict()))


def make_request(
    config: FlowModelConfig, size: int, hooks: dict | None = None, needs: frozenset = frozenset()
) -> PolicyRequest:
    """A request; with `hooks`, an RTC-shaped plan (prefix Y, d = 4, s = 10) that uses them.
    A checkpoint whose state input includes the object pose (`needs` has extra:object_poses)
    gets the joint state and the pose separately, as the robot sends them."""
    rng = np.random.default_rng(0)
    state_dim, extras = config.state_dim, {}
    if "extra:object_poses" in needs:
        state_dim = config.action_dim
        extras = {"object_poses": rng.normal(0, 0.1, (1, config.state_dim - state_dim))}
    plan = RequestPlan(delay=0, horizon=config.horizon)
    if hooks is not None:
        prefix = rng.normal(0, 0.3, (config.horizon, config.action_dim))
        plan = RequestPlan(delay=4, horizon=10, prefix=prefix, extra={"sampler_hooks": hooks})
    return PolicyRequest(
        request_id=0,
        state=rng.normal(0, 0.3, state_dim),
        images={c: rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for c in config.cameras},
        prompt="pick up the cube and hand it over",
        plan=plan,
        noise_seed=1,
        extras=extras,
    )


def fit_linear(ns: list[int], ts: list[float]) -> tuple[float, float]:
    slope, intercept = np.polyfit(np.asarray(ns, float), np.asarray(ts, float), 1)
    return float(intercept), float(slope)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", help="a trained checkpoint (default: random weights)")
    ap.add_argument(
        "--variant",
        choices=["state", "images"],
        default="images",
        help="without --checkpoint: state-only or three 224x224 cameras",
    )
    ap.add_argument("--calls", type=int, default=60, help="timed calls per sampler")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        if args.checkpoint:
            path = Path(args.checkpoint)
            config = load_checkpoint(path).model_config
        else:
            cams = ["top", "left_wrist", "right_wrist"] if args.variant == "images" else []
            config = FlowModelConfig(cameras=cams)
            path = random_checkpoint(Path(tmp) / "random.pt", config, 0)
        spec = PolicySpec(config.action_dim, config.state_dim, 0.02, tuple(config.cameras))
        backend = build_policy(
            "flow", {"checkpoint": str(path), "device": args.device}, "euler", {"steps": 10}, spec
        )
    samplers = {label: build_sampler(name, params) for label, name, params, _ in SAMPLERS}
    needs = backend.required_inputs
    requests = {label: make_request(config, 224, hooks, needs) for label, _, _, hooks in SAMPLERS}
    times: dict[str, list[float]] = {label: [] for label in samplers}
    cond: list[float] = []
    order = np.random.default_rng(0)
    labels = list(samplers)
    for rnd in range(args.warmup + args.calls):
        for i in order.permutation(len(labels)):  # no sampler always follows the same one
            label, sampler = labels[i], samplers[labels[i]]
            backend.sampler = sampler
            t0 = time.perf_counter()
            reply = backend.infer(requests[label])
            dt = time.perf_counter() - t0
            assert reply.info["nfe"] == sampler.nfe
            if rnd >= args.warmup:
                times[label].append(dt * 1000)
                cond.append(reply.timing["cond_s"] * 1000)

    med = {k: statistics.median(v) for k, v in times.items()}
    euler = [(int(label.split("=")[1]), med[label]) for label in med if label.startswith("euler")]
    t_cond, t_step = fit_linear([n for n, _ in euler], [t for _, t in euler])

    gpu = torch.cuda.get_device_name() if backend.device.type == "cuda" else "cpu"
    params_m = backend.model.num_parameters() / 1e6
    print(
        f"device {backend.device} ({gpu}), torch threads {torch.get_num_threads()}, "
        f"model {params_m:.2f} M params, cameras {list(config.cameras) or 'none'}, "
        f"H={config.horizon}, D={config.action_dim}, {args.calls} calls per sampler"
    )
    print(f"{'sampler':<12}{'NFE':>4}{'median ms':>11}{'p10':>9}{'p90':>9}{'fit ms':>9}")
    for label, sampler in samplers.items():
        v = np.asarray(times[label])
        fit = t_cond + sampler.nfe * t_step
        print(
            f"{label:<12}{sampler.nfe:>4}{med[label]:>11.3f}{np.percentile(v, 10):>9.3f}"
            f"{np.percentile(v, 90):>9.3f}{fit:>9.3f}"
        )
    print(
        f"fit T(N) = T_cond + N*T_step: T_cond {t_cond:.3f} ms, T_step {t_step:.3f} ms "
        f"(measured prefix encoding, median {statistics.median(cond):.3f} ms); "
        f"report: T_cond {REPORT['T_cond']} ms, T_step {REPORT['T_step']} ms"
    )
    ratio_2 = med["two_stage"] / med["euler N=2"]
    within = abs(ratio_2 - 1) <= 0.03
    print(f"two_stage / euler N=2: {ratio_2:.4f} ({'within' if within else 'OUTSIDE'} 3%)")
    speedup = med["euler N=10"] / med["two_stage"]
    print(f"T(10) / T(two_stage): {speedup:.3f}x   (report: {REPORT['ratio']}x)")
    plain10 = med["euler N=10"]
    for label, kind in (("rtc vjp N=10", "vjp"), ("rtc id N=10", "identity")):
        per_step = (med[label] - t_cond) / (plain10 - t_cond)
        print(
            f"RTC guidance {kind}: a guided step = {per_step:.2f} plain steps; "
            f"T_rtc(10) / T(10) = {med[label] / plain10:.3f} (scale RTC's modelled latency by it)"
        )
    return 0 if within else 1


if __name__ == "__main__":
    sys.exit(main())
