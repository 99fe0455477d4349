"""Model-level cost of a policy call (no backend, no request conversion): T_cond, T_step,
T(10 NFE), T(two-stage), eager or as replayed CUDA graphs; and T_cond against the number of
image tokens for rtvla's own flow model, fitted by a line.

Measurements are interleaved: each round runs every measured thing once, in a shuffled
order, so load drift on a shared machine hits all of them alike; medians over rounds. On CUDA
every timed call is bracketed by torch.cuda.synchronize (kernels run asynchronously).
"""

from __future__ import annotations

import itertools
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from static_call import FlowNet, Grid, StaticCall, plain_call

from rtvla.model.config import FlowModelConfig
from rtvla.model.policy import FlowPolicyModel, PrefixInputs
from rtvla.model.tokenizer import ByteTokenizer

CAMERA_NAMES = ["top", "left_wrist", "right_wrist", "front", "back", "side"]
# the FlowModelConfig fields a state-only model keeps from the one it stands beside: the
# transformer and the action shape; every image field (present or added later) takes its default
STATE_ONLY_FIELDS = (
    "action_dim",
    "state_dim",
    "horizon",
    "prompt_tokens",
    "width",
    "heads",
    "prefix_layers",
    "expert_layers",
    "mlp_ratio",
)


def interleaved_times(
    fns: dict[str, Callable[[], object]],
    rounds: int,
    warmup: int,
    sync: Callable[[], None] | None = None,
    seed: int = 0,
) -> dict[str, list[float]]:
    """Milliseconds per call of each fn over `rounds` shuffled rounds (after `warmup` rounds)."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    sync = sync or (lambda: None)
    order = np.random.default_rng(seed)
    labels = list(fns)
    times: dict[str, list[float]] = {k: [] for k in labels}
    for rnd in range(warmup + rounds):
        for i in order.permutation(len(labels)):
            sync()
            t0 = time.perf_counter()
            fns[labels[i]]()
            sync()
            if rnd >= warmup:
                times[labels[i]].append((time.perf_counter() - t0) * 1000)
    return times


def synchronizer(device: torch.device) -> Callable[[], None] | None:
    return (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else None


# --- the four figures of a policy call ----------------------------------------------------------


@dataclass
class CallCost:
    """Medians in ms of one mode (eager or graphs), with p10/p90 of each."""

    mode: str
    median: dict[str, float]
    p10: dict[str, float]
    p90: dict[str, float]

    @property
    def ratio(self) -> float:
        return self.median["euler10"] / self.median["two_stage"]

    def row(self) -> dict:
        return {"mode": self.mode, **self.median, "ratio": self.ratio}


def _summary(mode: str, times: dict[str, list[float]]) -> CallCost:
    return CallCost(
        mode,
        {k: statistics.median(v) for k, v in times.items()},
        {k: float(np.percentile(v, 10)) for k, v in times.items()},
        {k: float(np.percentile(v, 90)) for k, v in times.items()},
    )


MODES = ("eager", "static", "cuda graphs")


def call_cost(
    model: FlowNet,
    inputs: tuple,
    noise: torch.Tensor,
    grids: dict[str, Grid],
    rounds: int,
    warmup: int,
    mode: str = "eager",
) -> tuple[CallCost, float | None]:
    """T_cond (encode), T_step (one velocity), and a whole call (encode + loop) per grid.

    "eager": the plain call. "cuda graphs": a StaticCall captured once, calls replayed
    (inputs copied into its buffers each call, as a server would). "static": the same
    StaticCall run eagerly (the graph path minus the capture; it runs on a CPU). Returns the
    cost and, for the static modes, the largest |difference| between its actions and the
    plain call's (same inputs and noise).
    """
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} is not one of {MODES}")
    device = noise.device
    sync = synchronizer(device)
    fns: dict[str, Callable[[], object]]
    diff = None
    with torch.no_grad():
        if mode == "eager":
            cache = model.encode(*inputs)
            one = torch.ones(noise.shape[0], dtype=torch.float32, device=device)
            fns = {
                "T_cond": lambda: model.encode(*inputs),
                "T_step": lambda: model.velocity(cache, noise, one, one),
            }
            for name, grid in grids.items():
                fns[name] = lambda g=grid: plain_call(model, inputs, noise, g)
        else:
            static = StaticCall(model, inputs, noise, grids)
            if mode == "cuda graphs":
                static.capture()
            fns = {"T_cond": static.encode, "T_step": static.step}
            for name in grids:
                fns[name] = lambda n=name: static.call(n, inputs, noise)
            diff = max(
                _max_diff(static.call(n, inputs, noise), plain_call(model, inputs, noise, g))
                for n, g in grids.items()
            )
        times = interleaved_times(fns, rounds, warmup, sync)
    return _summary(mode, times), diff


def _max_diff(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.float() - b.float()).abs().max())


# --- T_cond against image tokens (rtvla's own flow model) ----------------------------------------


def parse_value(field: str, raw: str):
    """A sweep value: JSON if it parses (3, 0.5, "x", [..]), else the raw string; for
    `cameras` an integer n means the first n of CAMERA_NAMES and a+b means ["a", "b"]."""
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    if field == "cameras":
        if isinstance(value, int):
            if not 0 <= value <= len(CAMERA_NAMES):
                raise ValueError(f"cameras={value}: give 0..{len(CAMERA_NAMES)} or names a+b")
            return CAMERA_NAMES[:value]
        if isinstance(value, str):
            return [c for c in value.split("+") if c]
    return value


def parse_axis(text: str) -> tuple[str, list]:
    """'FIELD=V1,V2,...' -> (FIELD, [values]); FIELD must be a FlowModelConfig field."""
    field, sep, rest = text.partition("=")
    field = field.strip()
    if not sep or not field or not rest.strip():
        raise ValueError(f"sweep axis {text!r} is not FIELD=V1,V2,...")
    if field not in FlowModelConfig.model_fields:
        raise ValueError(
            f"sweep axis {field!r} is not a FlowModelConfig field "
            f"(fields: {', '.join(FlowModelConfig.model_fields)})"
        )
    return field, [parse_value(field, v.strip()) for v in rest.split(",")]


def sweep_configs(base: FlowModelConfig, axes: list[tuple[str, list]]) -> list[FlowModelConfig]:
    """Every combination of the axes' values applied to `base` (validated: a bad combination
    is an error naming it)."""
    out = []
    names = [f for f, _ in axes]
    for combo in itertools.product(*(vals for _, vals in axes)):
        update = dict(zip(names, combo, strict=True))
        try:
            out.append(FlowModelConfig.model_validate({**base.model_dump(), **update}))
        except ValueError as e:
            raise ValueError(f"sweep point {update} is not a valid FlowModelConfig: {e}") from e
    return out


def state_only(config: FlowModelConfig) -> FlowModelConfig:
    """The same transformer without cameras (what image tokens are counted against)."""
    dump = config.model_dump()
    return FlowModelConfig(**{k: dump[k] for k in STATE_ONLY_FIELDS if k in dump})


def _camera_size(config: FlowModelConfig, camera: str) -> int:
    size_of = getattr(config, "camera_size", None)  # per-camera sizes, where the config has them
    return size_of(camera) if size_of else config.image_size


def flow_inputs(config: FlowModelConfig, device: torch.device | str = "cpu") -> PrefixInputs:
    """A random request's prefix inputs, shaped as rtvla.policies.flow prepares them."""
    g = torch.Generator().manual_seed(0)
    ids, mask = ByteTokenizer(config.prompt_tokens).encode("pick up the cube and hand it over")
    images = {
        cam: torch.randint(0, 256, (1, 3, s, s), generator=g, dtype=torch.uint8)
        for cam in config.cameras
        for s in [_camera_size(config, cam)]
    }
    inputs = PrefixInputs(
        state=torch.randn(1, config.state_dim, generator=g),
        prompt_ids=torch.from_numpy(ids)[None],
        prompt_mask=torch.from_numpy(mask)[None],
        images=images,
    )
    return inputs.to(device)


def flow_model(config: FlowModelConfig, device: torch.device | str = "cpu") -> FlowPolicyModel:
    torch.manual_seed(0)
    return FlowPolicyModel(config).to(device).eval().requires_grad_(False)


def prefix_length(model: FlowPolicyModel, inputs: PrefixInputs) -> int:
    with torch.no_grad():
        return int(model.encode(inputs).tokens.shape[1])


@dataclass
class SweepPoint:
    """One model of the sweep: its config, what the sweep set, its counted image tokens and
    pixels, and ms of `encode` (T_cond) and of one `velocity` (T_step) by the sweep's
    statistic (`STATS`), with T_cond's p10 and p90."""

    config: FlowModelConfig
    update: dict
    image_tokens: int
    pixels: int
    t_cond: float
    p10: float
    p90: float
    t_step: float

    def call_ms(self, nfe: int) -> float:
        """The call's model time at `nfe` evaluations: T_cond + nfe * T_step."""
        return self.t_cond + nfe * self.t_step


def least_squares(features: list, y) -> tuple[list[float], float]:
    """y = c0 + c1 f1 + c2 f2 + ... by least squares -> ([c0, c1, ...], R^2).

    Refuses features that do not determine the coefficients (a constant or collinear one):
    the fit would be arbitrary, not a measurement."""
    y = np.asarray(y, float)
    cols = [np.ones_like(y)] + [np.asarray(f, float) for f in features]
    if y.ndim != 1 or any(c.shape != y.shape for c in cols):
        raise ValueError(f"features and y must be 1-D of one length, got {[c.shape for c in cols]}")
    design = np.stack(cols, axis=1)
    if len(y) <= design.shape[1]:
        raise ValueError(
            f"a fit of {design.shape[1]} coefficients needs more than {design.shape[1]} points, "
            f"got {len(y)} (it would pass through them exactly: R^2 = 1 says nothing)"
        )
    if np.linalg.matrix_rank(design) < design.shape[1]:
        raise ValueError(
            f"the {len(features)} feature(s) and an intercept are not independent over these "
            f"{len(y)} points (a constant or collinear feature): no unique fit"
        )
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    ss_res = float(np.sum((y - design @ coef) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return [float(c) for c in coef], (1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0)


def fit_line(xs, ys) -> tuple[float, float, float]:
    """Least squares y = a + b x -> (a, b, R^2). Needs two distinct x."""
    x = np.asarray(xs, float)
    if x.ndim == 1 and len(np.unique(x)) < 2:
        raise ValueError(f"a line needs at least two distinct x values, got {sorted(set(x))}")
    (a, b), r2 = least_squares([x], ys)
    return a, b, r2


def image_pixels(config: FlowModelConfig) -> int:
    return sum(_camera_size(config, cam) ** 2 for cam in config.cameras)


# how the rounds of one measurement become its figure: the median, or on a machine that
# throttles some rounds (a shared VM: a bimodal spread), a low percentile or the minimum
STATS = {
    "median": statistics.median,
    "p10": lambda v: float(np.percentile(v, 10)),
    "min": min,
}


def cond_sweep(
    base: FlowModelConfig,
    axes: list[tuple[str, list]],
    rounds: int,
    warmup: int,
    device: torch.device | str = "cpu",
    stat: str = "median",
) -> tuple[list[SweepPoint], SweepPoint, SweepPoint | None]:
    """T_cond and T_step of every sweep point, of the state-only model and of `base` itself
    (when it has cameras: the policy being costed), interleaved. Returns (points, state-only,
    base or None).

    Image tokens are counted, not assumed: the point's prefix length minus the state-only
    model's, so an image encoder added later (keypoints: one token per keypoint) is counted
    right without a formula here."""
    if stat not in STATS:
        raise ValueError(f"stat {stat!r} is not one of {sorted(STATS)}")
    figure = STATS[stat]
    device = torch.device(device)
    configs = sweep_configs(base, axes)
    names = [f for f, _ in axes]
    bare = state_only(base)
    entries = [(bare, {"cameras": []})]
    if base.cameras:
        entries.append((base, {}))
    entries += [(c, {n: getattr(c, n) for n in names}) for c in configs]
    models = [(flow_model(c, device), flow_inputs(c, device)) for c, _ in entries]
    base_len = prefix_length(*models[0])
    tokens = [prefix_length(m, i) - base_len for m, i in models]

    fns = {}
    with torch.no_grad():
        for k, (model, inputs) in enumerate(models):
            cache = model.encode(inputs)
            c = model.config
            x = torch.randn(1, c.horizon, c.action_dim, device=device)
            one = torch.ones(1, device=device)
            fns[f"cond{k}"] = lambda m=model, i=inputs: m.encode(i)
            fns[f"step{k}"] = lambda m=model, ca=cache, x=x, t=one: m.velocity(ca, x, t, t)
        times = interleaved_times(fns, rounds, warmup, synchronizer(device))
    points = [
        SweepPoint(
            c,
            update,
            tokens[k],
            image_pixels(c),
            float(figure(times[f"cond{k}"])),
            float(np.percentile(times[f"cond{k}"], 10)),
            float(np.percentile(times[f"cond{k}"], 90)),
            float(figure(times[f"step{k}"])),
        )
        for k, (c, update) in enumerate(entries)
    ]
    if base.cameras:
        return points[2:], points[0], points[1]
    return points[1:], points[0], None
