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

At the report's scale (`--preset pi05`: pi0.5's shape, 3.35 B parameters, bf16, random
weights; see pi05_shape.py), timed at the model level, eager and with the fixed-shape call
captured as CUDA graphs and replayed (static_call.py):

    python benchmarks/sampler_cost.py --preset pi05 --device cuda --cuda-graphs
    python benchmarks/sampler_cost.py --preset pi05 --size tiny --calls 5   # same code, CPU

T_cond against image tokens for rtvla's own flow model (issue 15: cameras x tokens per camera,
swept over FlowModelConfig fields, fitted T_cond = a + b * tokens), beside the state-only model:

    python benchmarks/sampler_cost.py --image-sweep
    python benchmarks/sampler_cost.py --image-sweep --sweep cameras=1,3 --sweep image_size=64,96
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.model.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import FlowPolicyModel
from rtvla.plugins.factory import build_policy, build_sampler

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the helper modules beside this one
import pi05_shape
from model_cost import (
    CAMERA_NAMES,
    STATS,
    call_cost,
    cond_sweep,
    fit_line,
    least_squares,
    parse_axis,
    sweep_configs,
)
from pi05_shape import SIZES
from static_call import CudaGraphsUnavailable, Grid, require_cuda

DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16, "fp32": torch.float32}
# what --preset times: the report's two samplers, and Euler-2 (same NFE as two-stage) as a check
PRESET_SAMPLERS = {
    "euler10": ("euler", {"steps": 10}),
    "two_stage": ("two_stage", {}),
    "euler2": ("euler", {"steps": 2}),
}
DEFAULT_SWEEP = ["cameras=1,2,3", "image_size=32,64,96,128"]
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


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", help="a trained checkpoint (default: random weights)")
    ap.add_argument(
        "--variant",
        choices=["state", "images"],
        default="images",
        help="without --checkpoint: state-only or three 224x224 cameras",
    )
    ap.add_argument("--calls", type=int, default=60, help="timed calls (rounds) per measurement")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    ap.add_argument(
        "--preset",
        choices=["pi05"],
        help="time a model of this shape at the model level (random weights) instead",
    )
    ap.add_argument("--size", choices=sorted(SIZES), default="full", help="with --preset")
    ap.add_argument("--dtype", choices=sorted(DTYPES), default="bf16", help="with --preset")
    ap.add_argument(
        "--cuda-graphs",
        action="store_true",
        help="with --preset: also time the call captured as CUDA graphs (needs --device cuda)",
    )
    ap.add_argument(
        "--image-sweep",
        action="store_true",
        help="T_cond of rtvla's flow model against image tokens, fitted by a line",
    )
    ap.add_argument(
        "--sweep",
        action="append",
        metavar="FIELD=V1,V2",
        help=f"with --image-sweep: a FlowModelConfig field's values (repeatable; default "
        f"{' '.join(DEFAULT_SWEEP)}); cameras=N is the first N of {CAMERA_NAMES[:3]}...",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=V",
        help="with --image-sweep: change the base config (the checkpoint's, or the default)",
    )
    ap.add_argument(
        "--config",
        help="with --image-sweep: the base model from a training config's model: section "
        "(or use --checkpoint); the base itself is timed too when it has cameras",
    )
    ap.add_argument(
        "--stat",
        choices=sorted(STATS),
        default="median",
        help="with --image-sweep: each point's figure over its rounds (p10 or min where a "
        "shared machine throttles some rounds)",
    )
    ap.add_argument("--json", help="also write the figures to this JSON file")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.calls < 1 or args.warmup < 0:
        ap.error(f"--calls must be >= 1 and --warmup >= 0 (got {args.calls}, {args.warmup})")
    if args.preset and args.image_sweep:
        ap.error("--preset and --image-sweep are separate benchmarks: give one")
    if args.cuda_graphs and not args.preset:
        ap.error("--cuda-graphs times the model-level call: use it with --preset pi05")
    if (args.sweep or args.set or args.config or args.stat != "median") and not args.image_sweep:
        ap.error(
            "--sweep, --set, --config and --stat shape the image sweep: use them with --image-sweep"
        )
    try:
        device = torch.device(args.device)
    except RuntimeError as e:
        ap.error(f"--device {args.device!r}: {e}")
    if device.type == "cuda" and not torch.cuda.is_available():
        ap.error(f"--device {args.device}: torch.cuda.is_available() is False on this machine")
    if args.cuda_graphs:
        try:
            require_cuda(device)
        except CudaGraphsUnavailable as e:
            ap.error(f"--cuda-graphs: {e}")
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.preset:
        return run_preset(args, device)
    if args.image_sweep:
        try:
            return run_sweep(args, device)
        except ValueError as e:
            ap.error(str(e))
    return run_backend(args)


def run_preset(args: argparse.Namespace, device: torch.device) -> int:
    """T_cond, T_step, T(10 NFE), T(two-stage) of the pi0.5-shaped model, eager and graphed."""
    t0 = time.perf_counter()
    model = pi05_shape.build(args.size, device, DTYPES[args.dtype])
    built_s = time.perf_counter() - t0
    shape = model.shape
    inputs = pi05_shape.example_inputs(shape, 1, device)
    g = torch.Generator().manual_seed(1)
    noise = torch.randn(1, shape.horizon, shape.action_dim, generator=g).to(
        device, model.embed.weight.dtype
    )
    grids = {name: Grid.of(build_sampler(n, p)) for name, (n, p) in PRESET_SAMPLERS.items()}
    counts = model.parameter_counts()
    gpu = f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else ""
    m = {k: _millions(v) for k, v in counts.items()}
    print(
        f"pi05-shaped policy, size {args.size}, {args.dtype}, device {device}{gpu}, "
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, built in {built_s:.1f} s"
    )
    print(
        f"parameters: vision {m['vision']}, prefix {m['prefix']} (embedding "
        f"{m['prefix_embedding']}), expert {m['expert']} "
        f"({_millions(counts['expert'] - counts['expert_adarms'])} without adaRMS "
        f"{m['expert_adarms']}), total {m['total']}"
    )
    print(
        f"shape: {shape.views} views x {shape.image_tokens} tokens + {shape.prompt_tokens} prompt "
        f"= {shape.prefix_tokens} prefix tokens; {shape.layers} layers; "
        f"H={shape.horizon} x D={shape.action_dim}; {args.calls} rounds after {args.warmup} warm-up"
    )
    work = shape.work()
    print(
        f"work: encode {work['encode_flop'] / 1e12:.3f} TFLOP (matmuls), a velocity call "
        f"{work['step_flop'] / 1e9:.2f} GFLOP reading {work['step_weight_bytes'] / 1e9:.3f} GB "
        f"of weights; the report's T_cond {REPORT['T_cond']} ms would be "
        f"{work['encode_flop'] / REPORT['T_cond'] / 1e9:.0f} TFLOP/s at this shape"
    )
    costs, diff, failure = [], None, None
    for mode in ["eager", "cuda graphs"] if args.cuda_graphs else ["eager"]:
        try:
            cost, d = call_cost(model, inputs, noise, grids, args.calls, args.warmup, mode)
        except RuntimeError as e:  # a capture that fails still leaves the eager figures
            if mode == "eager":
                raise
            failure = f"{type(e).__name__}: {e}"
            print(f"cuda graphs failed ({failure}); the eager figures stand")
            continue
        costs.append(cost)
        diff = d if d is not None else diff
    print_table(costs)
    if diff is not None:
        print(f"graph replay vs eager call, same noise: max |actions difference| {diff:.3g}")
    if args.json:
        write_json(
            args.json,
            {
                "benchmark": "sampler_cost --preset pi05",
                "size": args.size,
                "dtype": args.dtype,
                "device": str(device) + gpu,
                "torch": torch.__version__,
                "parameters": counts,
                "work": work,
                "prefix_tokens": shape.prefix_tokens,
                "rounds": args.calls,
                "rows_ms": [c.row() for c in costs],
                "report_ms": REPORT,
                "graph_vs_eager_max_abs_diff": diff,
                "cuda_graphs_failure": failure,
            },
        )
    return 1 if failure else 0


def print_table(costs: list) -> None:
    cols = f"{'T_cond':>9}{'T_step':>9}{'T(10 NFE)':>11}{'T(two-st)':>11}{'T10/T2s':>9}"
    print(f"{'ms, median':<22}{cols}{'T2s/E2':>8}")
    r = REPORT
    print(
        f"{'report (4090 D, JAX)':<22}{r['T_cond']:>9.2f}{r['T_step']:>9.2f}{r['euler10']:>11.3f}"
        f"{r['two_stage']:>11.3f}{r['ratio']:>8.3f}x{'':>8}"
    )
    for c in costs:
        v = c.median
        print(
            f"{c.mode:<22}{v['T_cond']:>9.3f}{v['T_step']:>9.3f}{v['euler10']:>11.3f}"
            f"{v['two_stage']:>11.3f}{c.ratio:>8.3f}x{v['two_stage'] / v['euler2']:>8.3f}"
        )
    for c in costs:
        v = c.median
        print(
            f"{c.mode}: T_cond + 10 T_step = {v['T_cond'] + 10 * v['T_step']:.3f} ms, "
            f"T_cond + 2 T_step = {v['T_cond'] + 2 * v['T_step']:.3f} ms; p10-p90 T(10 NFE) "
            f"{c.p10['euler10']:.3f}-{c.p90['euler10']:.3f}, T(two-stage) "
            f"{c.p10['two_stage']:.3f}-{c.p90['two_stage']:.3f}"
        )
    if len(costs) == 2:
        e, g = costs[0].median, costs[1].median
        print(
            f"graphs / eager: T(10 NFE) {g['euler10'] / e['euler10']:.3f}, "
            f"T(two-stage) {g['two_stage'] / e['two_stage']:.3f}, "
            f"T_step {g['T_step'] / e['T_step']:.3f}"
        )


def run_sweep(args: argparse.Namespace, device: torch.device) -> int:
    """T_cond against image tokens, fitted T_cond = a + b * tokens, beside the state-only model."""
    if args.checkpoint and args.config:
        raise ValueError("give the base model as --checkpoint or --config, not both")
    if args.checkpoint:
        base = load_checkpoint(Path(args.checkpoint)).model_config
    elif args.config:
        base = model_config_of(Path(args.config))
    else:
        base = FlowModelConfig()
    if args.set:
        base = sweep_configs(base, [(f, vals[:1]) for f, vals in map(parse_axis, args.set)])[0]
    axes = [parse_axis(a) for a in (args.sweep or DEFAULT_SWEEP)]
    points, bare, own = cond_sweep(base, axes, args.calls, args.warmup, device, args.stat)
    print(
        f"T_cond of rtvla's flow model (random weights, {device}, threads "
        f"{torch.get_num_threads()}, {args.calls} rounds): width {base.width}, "
        f"{base.prefix_layers} prefix layers, heads {base.heads}, "
        f"prompt {base.prompt_tokens} tokens"
    )
    names = [f for f, _ in axes]
    labels = [", ".join(f"{k}={_short(p.update[k])}" for k in names) for p in points]
    w = max(len(x) for x in [*labels, "base (the config)"]) + 2
    print(
        f"{'point':<{w}}{'tokens':>7}{'pixels':>8}{'T_cond':>9}{'p10':>8}{'p90':>8}"
        f"{'T_step':>8}{'T(10)':>9}{'T(2)':>8}   (ms, {args.stat}; T(N) = T_cond + N T_step)"
    )
    rows = [("state only", bare), *([("base (the config)", own)] if own else [])]
    for label, p in [*rows, *zip(labels, points, strict=True)]:
        print(
            f"{label:<{w}}{p.image_tokens:>7}{p.pixels:>8}{p.t_cond:>9.3f}{p.p10:>8.3f}"
            f"{p.p90:>8.3f}{p.t_step:>8.3f}{p.call_ms(10):>9.3f}{p.call_ms(2):>8.3f}"
        )
    result = {
        "benchmark": "sampler_cost --image-sweep",
        "device": str(device),
        "threads": torch.get_num_threads(),
        "rounds": args.calls,
        "stat": args.stat,
        "base": base.model_dump(),
        "points": [
            {
                "update": p.update,
                "image_tokens": p.image_tokens,
                "pixels": p.pixels,
                "t_cond_ms": p.t_cond,
                "t_step_ms": p.t_step,
            }
            for p in points
        ],
        "state_only": {"t_cond_ms": bare.t_cond, "t_step_ms": bare.t_step},
    }
    if own:
        result["base_point"] = {
            "image_tokens": own.image_tokens,
            "pixels": own.pixels,
            "t_cond_ms": own.t_cond,
            "t_step_ms": own.t_step,
        }
    tokens = [p.image_tokens for p in points]
    if len(set(tokens)) >= 2 and len(tokens) >= 3:
        a, b, r2 = fit_line(tokens, [p.t_cond for p in points])
        print(
            f"fit T_cond = a + b * image_tokens: a {a:.3f} ms, b {b * 1000:.2f} us/token "
            f"({b * 100:.3f} ms per 100 tokens), R^2 {r2:.4f} over {len(points)} points"
        )
        sa, sb, sr2 = fit_line(tokens, [p.t_step for p in points])
        print(
            f"fit T_step = a + b * image_tokens: a {sa:.3f} ms, b {sb * 1000:.2f} us/token, "
            f"R^2 {sr2:.4f} (the expert's cross-attention reads every prefix token)"
        )
        result["fit"] = {"a_ms": a, "b_ms_per_token": b, "r2": r2}
        result["fit_t_step"] = {"a_ms": sa, "b_ms_per_token": sb, "r2": sr2}
        try:  # attention over the whole prefix grows with its square
            (qa, qb, qc), qr2 = least_squares(
                [tokens, [t * t for t in tokens]], [p.t_cond for p in points]
            )
            print(
                f"fit T_cond = a + b * tokens + c * tokens^2: a {qa:.3f} ms, b {qb * 1000:.2f} "
                f"us/token, c {qc * 1e6:.3f} ns/token^2, R^2 {qr2:.4f}"
            )
            result["fit_quadratic"] = {
                "a_ms": qa,
                "b_ms_per_token": qb,
                "c_ms_per_token2": qc,
                "r2": qr2,
            }
        except ValueError as e:
            print(f"(no quadratic fit: {e})")
        try:  # where tokens and pixels vary apart (a keypoint encoder), split the two costs
            (a2, bt, bp), r2p = least_squares(
                [tokens, [p.pixels for p in points]], [p.t_cond for p in points]
            )
            print(
                f"fit T_cond = a + b * tokens + c * pixels: a {a2:.3f} ms, b {bt * 1000:.2f} "
                f"us/token, c {bp * 1e6:.3f} ns/pixel, R^2 {r2p:.4f}"
            )
            result["fit_tokens_pixels"] = {
                "a_ms": a2,
                "b_ms_per_token": bt,
                "c_ms_per_pixel": bp,
                "r2": r2p,
            }
        except ValueError:
            print("(tokens and pixels do not vary apart here: no separate pixel cost to fit)")
    else:
        print("fit: needs three points and two distinct image-token counts")
    print(
        f"state-only model (no cameras): T_cond {bare.t_cond:.3f} ms, T_step {bare.t_step:.3f} ms"
    )
    if own:
        print(
            f"the base config ({own.image_tokens} image tokens): T_cond {own.t_cond:.3f} ms "
            f"= {own.t_cond / bare.t_cond:.2f}x the state-only model's; a call at 10 NFE "
            f"{own.call_ms(10):.3f} ms vs {bare.call_ms(10):.3f} ms, at 2 NFE "
            f"{own.call_ms(2):.3f} ms vs {bare.call_ms(2):.3f} ms"
        )
    if args.json:
        write_json(args.json, result)
    return 0


def _millions(n: int) -> str:
    return f"{n / 1e6:.1f} M" if n >= 1e5 else f"{n / 1e3:.1f} k"


def _short(v) -> str:
    """A sweep value for the table: a camera list as its count when it is CAMERA_NAMES'
    first n (as `cameras=n` sets it), else joined by +."""
    if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        return str(len(v)) if v == CAMERA_NAMES[: len(v)] else "+".join(v)
    return str(v)


def model_config_of(path: Path) -> FlowModelConfig:
    """The `model:` mapping of a training config (or a YAML that is only that mapping)."""
    if not path.is_file():
        raise ValueError(f"--config {path}: no such file")
    data = yaml.safe_load(path.read_text())
    if isinstance(data, dict) and isinstance(data.get("model"), dict):
        data = data["model"]
    if not isinstance(data, dict):
        raise ValueError(f"--config {path}: expected a mapping with a model: section")
    try:
        return FlowModelConfig.model_validate(data)
    except ValueError as e:
        raise ValueError(f"--config {path}: its model section is not a FlowModelConfig: {e}") from e


def write_json(path: str, data: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=2, default=str) + "\n")
    print(f"wrote {path}")


def run_backend(args: argparse.Namespace) -> int:
    """The flow backend's whole call (request conversion included) for every sampler."""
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
