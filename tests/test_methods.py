"""Every execution method runs MuJoCo transfer cube from its shipped config (configs/methods/),
in virtual time with the report's latencies, and its trace shows its mechanism:

- temporal ensembling: each tick's provenance is exp(-m j)-weighted over its predictions;
- temporal smoothing: at a handover the new chunk's weight ramps linearly over the overlap;
- RTC and training-time RTC: the prefix Y is what was published for ticks k0 .. k0+d-1, and
  the chunk agrees with it (training-time RTC exactly: the prefix is painted in);
- Legato: the anchor (omega = 1 for i < d) puts Y into the chunk exactly;
- VLASH: the injected state is the command published for tick k0 + d - 1, and the chunk
  runs from tick k0 + d;

and every run passes `rtvla.trace.check.check_run`. One episode, a few seconds of sim each.
The training-based methods' shipped configs need their checkpoints (checkpoints/methods/);
without them those tests skip, and the mechanism tests run the same strategy with the default
checkpoint instead (the mechanism does not depend on training; success does).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rtvla.config.loading import load_raw, validate
from rtvla.runtime.agent import Agent
from rtvla.trace.check import check_run
from tests.helpers import merge, trace

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs" / "methods"
DEFAULT_CKPT = ROOT / "checkpoints" / "default" / "transfer_cube_state.pt"
METHODS = [
    "sync",
    "naive_async",
    "temporal_ensembling",
    "temporal_smoothing",
    "rtc",
    "training_time_rtc",
    "legato",
    "vlash",
]
TRAINED = {"training_time_rtc", "legato", "vlash"}
# The report's Table 3 inference rates and NFE (sync and ensembling: references, no rate).
RATES = {
    "naive_async": 1,
    "temporal_smoothing": 3,
    "temporal_ensembling": 3,
    "rtc": 3,
    "training_time_rtc": 1,
    "legato": 2,
    "vlash": 2,
    "sync": None,
}
NFE = {"legato": 5}
SECONDS = 2.5


def config_checkpoint(name: str) -> Path:
    raw = load_raw(CONFIGS / f"{name}.yaml")
    return ROOT / raw["policy"]["params"]["checkpoint"]


def run_method(
    out: Path, name: str, seconds: float = SECONDS, checkpoint: Path | None = None, **patch
):
    raw = load_raw(CONFIGS / f"{name}.yaml")
    ckpt = checkpoint or config_checkpoint(name)
    raw = merge(
        raw,
        {
            "episodes": 1,
            "duration_s": seconds,
            "status": {"enabled": False},
            "policy": {"params": {"checkpoint": str(ckpt)}},
            "robot": {"params": {"conditions": ["medium_red"]}},
            **patch,
        },
    )
    if "sampler" in patch:  # a different sampler: its own params, not merged with the old
        raw["sampler"] = patch["sampler"]
    agent = Agent(validate(raw), run_dir=out)
    result = agent.run()
    assert result.summary["errors"] == 0, result.summary
    return agent, trace(out)


_RUNS: dict = {}


def cached_run(tmp_path_factory, name: str, mechanism: bool = False):
    """One run per method (and per checkpoint) for the whole module."""
    ckpt = config_checkpoint(name)
    if not ckpt.exists():
        if not mechanism:
            pytest.skip(
                f"{ckpt.relative_to(ROOT)} is not there yet (train it with "
                f"configs/train_{name}.yaml); the default checkpoint cannot stand in"
            )
        ckpt = DEFAULT_CKPT
    key = (name, ckpt)
    if key not in _RUNS:
        out = tmp_path_factory.mktemp(name)
        agent, t = run_method(out, name, checkpoint=ckpt)
        _RUNS[key] = (out, agent, t)
    return _RUNS[key]


def published(t, unclipped: bool = False) -> dict[int, np.ndarray]:
    """Published values by tick; `unclipped`: leave out ticks the safety envelope clipped
    (the buffer held the unclipped value a plan read before it was published)."""
    return {
        a["tick"]: np.asarray(a["value"])
        for a in t["actions"]
        if not (unclipped and a.get("clipped"))
    }


def plans_with_chunks(agent, t):
    """(plan record, chunk record) per request, in request order."""
    records = list(agent.strategy.plans.records)
    requests = sorted(t["requests"], key=lambda r: r["request"])
    # A request still in flight when the run stopped was planned but never traced.
    assert len(records) - 1 <= len(requests) <= len(records)
    chunks = {c["chunk"]: c for c in t["chunks"]}
    return [
        (p, chunks[r["chunk"]])
        for p, r in zip(records, requests, strict=False)
        if r.get("chunk") is not None
    ]


def published_at(pub: dict, tick: float) -> np.ndarray | None:
    lo = math.floor(tick + 1e-9)
    f = tick - lo
    if lo not in pub or (f > 1e-9 and lo + 1 not in pub):
        return None
    return pub[lo] if f <= 1e-9 else (1 - f) * pub[lo] + f * pub[lo + 1]


def prefix_agreement(agent, t):
    """For every planned prefix: Y[i] (i < d) equals what was published for its tick, and
    the gap |chunk[i] - Y[i]| for i < d. Returns (number of checked entries, gaps)."""
    pub = published(t, unclipped=True)
    spa = agent.strategy.ctx.steps_per_action
    checked, gaps = 0, []
    for p, c in plans_with_chunks(agent, t):
        model = np.asarray(c.get("model_actions", c["actions"]))
        for i in range(p.delay_actions):
            tick = p.start_tick + i * spa
            if not p.prefix_valid[i] or math.ceil(tick - 1e-9) >= c["ready_tick"]:
                continue
            value = published_at(pub, tick)
            if value is None:  # clipped on the way out
                continue
            np.testing.assert_allclose(p.prefix[i], value, atol=1e-9)
            checked += 1
            gaps.append(float(np.abs(model[i] - p.prefix[i]).max()))
    return checked, np.asarray(gaps)


# --- configs ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", METHODS)
def test_method_configs_carry_the_report_timing(name):
    config = validate(load_raw(CONFIGS / f"{name}.yaml"))
    assert config.strategy.name == name
    assert config.rates.publish_hz == 50
    assert config.rates.inference_hz == RATES[name]
    nfe = NFE.get(name, 10)
    assert config.sampler.name == "euler" and config.sampler.params["steps"] == nfe
    lat = config.clock.model_latency
    assert lat.kind == "normal"
    report = 12.06 + 4.95 * nfe  # the report's cost model, 61.6 ms at 10 NFE
    if name == "rtc":  # a guided step costs more than a plain one: the latency says so
        assert lat.ms > report + 20
    else:
        assert lat.ms == pytest.approx(report, abs=0.1)
        assert lat.std_ms == pytest.approx(6.2 * report / 61.557, abs=0.05)
    robot = load_raw(CONFIGS / f"{name}.yaml")["robot"]["params"]
    assert robot["privileged"] is True
    assert "latency" not in robot  # the driver's chain with its defaults (the report's Table 1)
    ckpt = config.policy.params["checkpoint"]
    if name in TRAINED:
        assert ckpt == f"checkpoints/methods/{name}.pt"
    else:
        assert ckpt == "checkpoints/default/transfer_cube_state.pt"


# --- every method runs and its trace is truthful ----------------------------------------------


@pytest.mark.parametrize("name", METHODS)
def test_method_runs_transfer_cube_and_passes_the_trace_check(tmp_path_factory, name):
    out, _, t = cached_run(tmp_path_factory, name)
    assert check_run(out) == []
    assert len(t["chunks"]) >= 2
    assert sum(not a["hold"] for a in t["actions"]) >= 0.8 * SECONDS * 50
    for c in t["chunks"]:  # estimated and realized d are both traced
        assert c["delay_estimated"] is not None and c["delay_realized"] >= 0


# --- mechanisms -------------------------------------------------------------------------------


def test_ensembling_trace_weighs_predictions_exp_minus_m_j(tmp_path_factory):
    _, agent, t = cached_run(tmp_path_factory, "temporal_ensembling")
    m = agent.strategy.params.m
    sizes = []
    for a in t["actions"]:
        prov = a["provenance"]
        if a["hold"]:
            continue
        ids = [p["chunk"] for p in prov]
        assert ids == sorted(ids)  # oldest first
        w = np.exp(-m * np.arange(len(prov)))
        np.testing.assert_allclose([p["weight"] for p in prov], w / w.sum(), rtol=1e-9)
        sizes.append(len(prov))
    assert max(sizes) >= 4  # 3 Hz inference, chunks of 1.67 s: about 5 predictions per tick


def test_smoothing_trace_ramps_the_new_chunk_in_over_the_overlap(tmp_path_factory):
    _, agent, t = cached_run(tmp_path_factory, "temporal_smoothing")
    min_overlap = agent.strategy.params.min_overlap
    chunks = sorted(t["chunks"], key=lambda c: c["chunk"])
    actions = {a["tick"]: a for a in t["actions"]}
    ramps = 0
    for prev, c, nxt in zip(chunks[:-1], chunks[1:], [*chunks[2:], None], strict=True):
        r = c["ready_tick"]
        old_end = max(k for k in prev["ticks"] if k is not None)  # the old tail's last tick
        length = max(old_end - r + 1, min_overlap)
        end = nxt["ready_tick"] if nxt else max(actions) + 1
        for k in range(r, min(end, r + length)):
            a = actions.get(k)
            if a is None:
                continue
            w_new = sum(p["weight"] for p in a["provenance"] if p["chunk"] == c["chunk"])
            assert w_new == pytest.approx((k - r) / (length - 1), abs=1e-9)
            ramps += 1
    assert ramps >= 20


def test_rtc_chunks_agree_with_the_published_prefix(tmp_path_factory):
    _, agent, t = cached_run(tmp_path_factory, "rtc")
    checked, gaps = prefix_agreement(agent, t)
    assert checked >= 10
    assert gaps.mean() < 0.03  # guided towards Y (no guidance: about twice that, see slow test)
    assert {p.horizon for p, _ in plans_with_chunks(agent, t)[1:]} <= set(range(5, 20))


@pytest.mark.slow
def test_rtc_guidance_pulls_the_chunk_towards_the_prefix(tmp_path):
    gaps = {}
    for beta in (5.0, 0.0):
        agent, t = run_method(
            tmp_path / f"beta{beta}",
            "rtc",
            seconds=4.0,
            strategy={"name": "rtc", "params": {"beta": beta}},
        )
        gaps[beta] = prefix_agreement(agent, t)[1].mean()
    assert gaps[5.0] < 0.7 * gaps[0.0], gaps


def test_training_time_rtc_keeps_the_prefix_exactly(tmp_path_factory):
    _, agent, t = cached_run(tmp_path_factory, "training_time_rtc", mechanism=True)
    checked, gaps = prefix_agreement(agent, t)
    assert checked >= 2
    assert gaps.max() < 1e-5  # painted in (float32 normalization round trip)


def test_legato_anchor_puts_the_previous_plan_into_the_chunk(tmp_path_factory):
    _, agent, t = cached_run(tmp_path_factory, "legato", mechanism=True)
    checked, gaps = prefix_agreement(agent, t)
    assert checked >= 2
    assert gaps.max() < 1e-5  # omega = 1 for i < d: y = A after every step


def test_vlash_injects_the_command_for_tick_k0_plus_d_minus_1(tmp_path_factory):
    _, agent, t = cached_run(tmp_path_factory, "vlash", mechanism=True)
    pub = published(t, unclipped=True)
    checked = 0
    for p, c in plans_with_chunks(agent, t):
        if p.future_state is None:
            continue
        assert p.future_tick == p.start_tick + p.delay_ticks - 1
        assert c["delay_estimated"] == p.delay_ticks
        if p.future_tick < c["ready_tick"] and p.future_tick in pub:  # as planned, unclipped
            np.testing.assert_array_equal(p.future_state, pub[p.future_tick])
            checked += 1
        # The chunk runs from the tick after its state: index j at k0 + d + j.
        start = p.future_tick + 1
        placed = [(j, k) for j, k in enumerate(c["ticks"]) if k is not None]
        assert placed and all(k == start + j for j, k in placed)
        assert placed[0][1] == max(start, c["ready_tick"])
    assert checked >= 2


# --- samplers and start-up checks -------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ["temporal_smoothing", "legato", "rtc", "training_time_rtc"])
def test_methods_run_with_the_two_stage_sampler(tmp_path, name):
    """The report's Table 7 combines two-stage with Legato and Temporal Smoothing; the hooks
    work on its grid too (RTC guides both of its steps, the prefix is painted or anchored)."""
    ckpt = config_checkpoint(name)
    agent, t = run_method(
        tmp_path,
        name,
        seconds=1.6,
        checkpoint=ckpt if ckpt.exists() else DEFAULT_CKPT,
        sampler={"name": "two_stage", "params": {}},
        clock={"model_latency": {"kind": "normal", "ms": 22.0, "std_ms": 2.2}},
    )
    assert check_run(tmp_path) == []
    assert len(t["chunks"]) >= 2
    if name in ("legato", "training_time_rtc"):
        checked, gaps = prefix_agreement(agent, t)
        assert checked >= 1 and gaps.max() < 1e-5


@pytest.mark.parametrize(
    ("name", "feature"),
    [
        ("rtc", "rtc_guidance"),
        ("training_time_rtc", "prefix_inpainting"),
        ("legato", "legato_anchor"),
        ("vlash", "future_state"),
    ],
)
def test_a_backend_without_the_needed_feature_is_refused_at_start_up(tmp_path, name, feature):
    from tests.helpers import run_agent

    with pytest.raises(Exception, match=feature):
        run_agent(tmp_path, duration_s=0.5, strategy={"name": name})
