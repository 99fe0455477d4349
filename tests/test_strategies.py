"""The six execution strategies against hand-computed values, on a real buffer and history.

Temporal ensembling is checked against LeRobot's `ACTTemporalEnsembler` update rule
(lerobot/policies/act/modeling_act.py), re-implemented here from its published code in numpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rtvla_methods.strategies.temporal_smoothing import blend_weights

from rtvla.core.buffer import ActionBuffer
from rtvla.core.history import PublishedHistory
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Chunk, Contribution, Observation, PublishedAction, RequestPlan
from rtvla.interfaces.strategy import LatencyEstimate, PlanningContext, StrategyContext
from rtvla.plugins.factory import build_strategy

D = 2
GRID = TickGrid(0.0, 50.0)


def sctx(h: int, model_h: int | None = None, action_period: float | None = None):
    return StrategyContext(h, D, GRID, model_horizon=model_h, action_period=action_period)


def chunk(cid: int, start: int, ready: int, actions: np.ndarray) -> Chunk:
    return Chunk(cid, cid, cid, GRID.due(start - 1), start, ready, actions, RequestPlan(0, 1))


def merge(strategy, buf: ActionBuffer, c: Chunk) -> None:
    staged = buf.stage()
    strategy.merge(c, staged)
    buf.commit(staged)


def mix(entry, chunks: dict[int, Chunk]) -> np.ndarray:
    return sum(p.weight * chunks[p.chunk_id].actions[p.index] for p in entry.provenance)


# --- temporal ensembling ---------------------------------------------------------------------


class LeRobotEnsembler:
    """ACTTemporalEnsembler.update, transcribed to numpy (batch of one)."""

    def __init__(self, coeff: float, chunk_size: int) -> None:
        self.chunk_size = chunk_size
        self.w = np.exp(-coeff * np.arange(chunk_size))
        self.cum = np.cumsum(self.w)
        self.actions = None
        self.count = None

    def update(self, actions: np.ndarray) -> np.ndarray:
        if self.actions is None:
            self.actions = actions.copy()
            self.count = np.ones((self.chunk_size, 1), dtype=int)
        else:
            self.actions = self.actions * self.cum[self.count - 1]
            self.actions = self.actions + actions[:-1] * self.w[self.count]
            self.actions = self.actions / self.cum[self.count]
            self.count = np.minimum(self.count + 1, self.chunk_size)
            self.actions = np.concatenate([self.actions, actions[-1:]])
            self.count = np.concatenate([self.count, np.ones_like(self.count[-1:])])
        action, self.actions, self.count = self.actions[0], self.actions[1:], self.count[1:]
        return action


@pytest.mark.parametrize("m", [0.01, 0.3])
def test_ensembling_matches_lerobot_when_a_chunk_arrives_every_tick(m):
    h, steps = 6, 15
    rng = np.random.default_rng(1)
    strategy = build_strategy("temporal_ensembling", {"m": m}, sctx(h))
    ref = LeRobotEnsembler(m, h)
    buf = ActionBuffer(D)
    chunks = {}
    for k in range(steps):
        c = chunk(k, k, k, rng.normal(size=(h, D)))
        chunks[k] = c
        merge(strategy, buf, c)
        entry = buf.take(k)
        expected = ref.update(c.actions)
        np.testing.assert_allclose(entry.value, expected, rtol=1e-12, atol=1e-12)
        # The provenance is the normalized weights, oldest first, and its mix is the value.
        n = min(k + 1, h)
        weights = np.exp(-m * np.arange(n))
        assert [p.chunk_id for p in entry.provenance] == list(range(k + 1 - n, k + 1))
        np.testing.assert_allclose([p.weight for p in entry.provenance], weights / weights.sum())
        np.testing.assert_allclose(mix(entry, chunks), entry.value, atol=1e-12)


def test_ensembling_accumulates_online_over_irregular_arrivals():
    """Chunks arrive when inference allows; each tick is the exp(-m j)-weighted mean of the
    predictions it received (j = 0 oldest); ticks already published take none."""
    m, h = 0.2, 10
    rng = np.random.default_rng(2)
    strategy = build_strategy("temporal_ensembling", {"m": m}, sctx(h))
    buf = ActionBuffer(D)
    arrivals = [(0, 0), (2, 4), (3, 6), (7, 9)]  # (start_tick, ready_tick)
    chunks = {}
    published = {}
    tick = 0
    for cid, (start, ready) in enumerate(arrivals):
        while tick < ready:  # publish what is due before this chunk arrives
            published[tick] = buf.take(tick)
            tick += 1
        chunks[cid] = chunk(cid, start, ready, rng.normal(size=(h, D)))
        merge(strategy, buf, chunks[cid])
    while tick < 16:
        published[tick] = buf.take(tick)
        tick += 1
    for k, entry in published.items():
        preds = [c for c in chunks.values() if c.ready_tick <= k < c.end_tick]
        w = np.exp(-m * np.arange(len(preds)))
        expected = sum(wi * c.prediction_for(k) for wi, c in zip(w, preds, strict=True)) / w.sum()
        np.testing.assert_allclose(entry.value, expected, atol=1e-12)
        assert [p.chunk_id for p in entry.provenance] == [c.chunk_id for c in preds]
        assert sum(p.weight for p in entry.provenance) == pytest.approx(1.0, abs=1e-12)
    assert [p.chunk_id for p in published[9].provenance] == [0, 1, 2, 3]


# --- temporal smoothing ----------------------------------------------------------------------


def test_smoothing_cross_fades_the_old_tail_into_the_new_chunk():
    h = 30
    rng = np.random.default_rng(3)
    strategy = build_strategy("temporal_smoothing", {}, sctx(h))
    buf = ActionBuffer(D)
    old = chunk(0, 0, 0, rng.normal(size=(h, D)))
    merge(strategy, buf, old)
    for k in range(10):
        buf.take(k)
    new = chunk(1, 5, 10, rng.normal(size=(h, D)))
    merge(strategy, buf, new)
    # The old tail is ticks 10..29: L = 20, w_old = linspace(1, 0, 20).
    w_old = np.linspace(1, 0, 20)
    for i in range(20):
        entry = buf.get(10 + i)
        expected = w_old[i] * old.prediction_for(10 + i) + (1 - w_old[i]) * new.prediction_for(
            10 + i
        )
        np.testing.assert_allclose(entry.value, expected, atol=1e-12)
        weights = {p.chunk_id: p.weight for p in entry.provenance}
        assert weights.get(0, 0.0) == pytest.approx(w_old[i])
        assert weights.get(1, 0.0) == pytest.approx(1 - w_old[i])
    for k in range(30, new.end_tick):  # after the overlap, the new chunk alone
        entry = buf.get(k)
        assert entry.provenance == (Contribution(1, k - 5, 1.0),)
        np.testing.assert_array_equal(entry.value, new.prediction_for(k))
    assert buf.last_tick() == new.end_tick - 1


def test_smoothing_pads_a_short_tail_to_the_minimum_overlap():
    h = 30
    rng = np.random.default_rng(4)
    strategy = build_strategy("temporal_smoothing", {"min_overlap": 8}, sctx(h))
    buf = ActionBuffer(D)
    old = chunk(0, 0, 0, rng.normal(size=(h, D)))
    merge(strategy, buf, old)
    for k in range(27):
        buf.take(k)
    new = chunk(1, 25, 27, rng.normal(size=(h, D)))
    merge(strategy, buf, new)
    # Old tail: ticks 27, 28, 29 (3 < 8): padded with the old last action for 30..34.
    w_old = np.linspace(1, 0, 8)
    for i in range(8):
        old_value = old.actions[min(27 + i, 29)]
        expected = w_old[i] * old_value + (1 - w_old[i]) * new.prediction_for(27 + i)
        np.testing.assert_allclose(buf.get(27 + i).value, expected, atol=1e-12)
    np.testing.assert_array_equal(buf.get(35).value, new.prediction_for(35))


def test_smoothing_blend_weights_and_composition():
    np.testing.assert_allclose(blend_weights(20, 8, 40), np.linspace(1, 0, 20))
    np.testing.assert_allclose(blend_weights(3, 8, 40), np.linspace(1, 0, 8))
    np.testing.assert_allclose(blend_weights(3, 8, 5), np.linspace(1, 0, 5))  # cut to the chunk
    # A handover inside an ongoing cross-fade: contributions compose, weights sum to 1.
    h = 40
    rng = np.random.default_rng(5)
    strategy = build_strategy("temporal_smoothing", {}, sctx(h))
    buf = ActionBuffer(D)
    chunks = {}
    tick = 0
    for cid, (start, ready) in enumerate([(0, 0), (8, 10), (16, 18)]):
        for tick in range(tick, ready):  # noqa: B020 - publish up to the arrival
            buf.take(tick)
        tick = ready
        chunks[cid] = chunk(cid, start, ready, rng.normal(size=(h, D)))
        merge(strategy, buf, chunks[cid])
    entry = buf.get(25)
    assert {p.chunk_id for p in entry.provenance} == {0, 1, 2}
    assert sum(p.weight for p in entry.provenance) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(mix(entry, chunks), entry.value, atol=1e-12)


def test_smoothing_with_nothing_buffered_writes_the_new_chunk():
    strategy = build_strategy("temporal_smoothing", {}, sctx(10))
    buf = ActionBuffer(D)
    c = chunk(0, 0, 2, np.arange(20.0).reshape(10, D))
    buf.take(0), buf.take(1)
    merge(strategy, buf, c)
    assert buf.ticks() == list(range(2, 10))
    assert buf.get(2).provenance == (Contribution(0, 2, 1.0),)


# --- planning: RTC, training-time RTC, Legato, VLASH -----------------------------------------


def planning(
    strategy_ctx,
    published: dict[int, np.ndarray],
    buffered: dict[int, np.ndarray],
    start_tick: int,
    now_tick: int,
    delay: int,
) -> PlanningContext:
    history = PublishedHistory()
    buf = ActionBuffer(D)
    for k in sorted(published):
        history.record(PublishedAction(k, GRID.due(k), GRID.due(k), published[k], (), False))
    for k, v in buffered.items():
        buf.put(k, v, (Contribution(0, k, 1.0),))
    if published:
        buf.last_published_tick = max(published)
    return PlanningContext(
        obs=Observation(stamp=GRID.due(start_tick) - 0.001, state=np.zeros(D)),
        now=GRID.due(now_tick) - 0.001,
        now_tick=now_tick,
        start_tick=start_tick,
        delay=delay,
        latency=LatencyEstimate(0.1),
        buffer=buf,
        history=history,
        strategy=strategy_ctx,
    )


def value(k: int) -> np.ndarray:
    return np.array([k, -k], dtype=float)


def example_ctx(delay: int = 3, strategy_ctx=None) -> PlanningContext:
    # Published up to tick 11, buffered 12..29; the observation's k0 is 10.
    return planning(
        strategy_ctx or sctx(20),
        {k: value(k) for k in range(0, 12)},
        {k: value(k) for k in range(12, 30)},
        start_tick=10,
        now_tick=12,
        delay=delay,
    )


@pytest.mark.parametrize(
    ("name", "params", "hook", "hook_params", "feature"),
    [
        (
            "rtc",
            {},
            "rtc_guidance",
            {"schedule": "exp", "beta": 5.0, "guidance": "vjp"},
            "rtc_guidance",
        ),
        (
            "rtc",
            {"guidance": "identity", "beta": 10, "schedule": "linear"},
            "rtc_guidance",
            {"schedule": "linear", "beta": 10.0, "guidance": "identity"},
            "rtc_guidance",
        ),
        ("training_time_rtc", {}, "prefix_inpaint", {"max_delay": None}, "prefix_inpainting"),
        ("legato", {"ramp": 7}, "legato_anchor", {"ramp": 7, "max_delay": None}, "legato_anchor"),
    ],
)
def test_prefix_strategies_plan_the_committed_prefix(name, params, hook, hook_params, feature):
    strategy = build_strategy(name, params, sctx(20))
    assert strategy.requires == {feature}
    ctx = example_ctx(delay=3)
    plan = strategy.plan(ctx)
    # Y[i] is what is published (ticks 10, 11) or buffered (12..29) for tick k0 + i.
    np.testing.assert_array_equal(plan.prefix, np.stack([value(10 + i) for i in range(20)]))
    assert plan.prefix_valid.all()
    assert plan.delay == 3
    assert plan.horizon == 1  # Y covers all 20 actions: s = H - 20, at least 1
    assert plan.extra == {"sampler_hooks": {"name": hook, "params": hook_params}}
    # The plan log keeps Y for checking a run against it.
    assert strategy.plans.records[-1].start_tick == 10


def test_prefix_strategies_take_d_from_the_context_and_s_from_what_y_leaves():
    strategy = build_strategy("rtc", {}, sctx(20))
    ctx = planning(
        sctx(20),
        {k: value(k) for k in range(0, 12)},
        {k: value(k) for k in range(12, 22)},  # Y valid for i < 12
        start_tick=10,
        now_tick=12,
        delay=5,
    )
    plan = strategy.plan(ctx)
    assert plan.delay == 5 and plan.horizon == 8
    assert plan.prefix_valid.tolist() == [True] * 12 + [False] * 8
    assert build_strategy("rtc", {"horizon": 4}, sctx(20)).plan(ctx).horizon == 4
    # On a coarser action grid (2 publish ticks per action) d counts actions: ceil(5 / 2).
    coarse = sctx(20, model_h=10, action_period=0.04)
    plan = build_strategy("training_time_rtc", {}, coarse).plan(example_ctx(5, coarse))
    assert plan.delay == 3
    np.testing.assert_array_equal(plan.prefix[1], value(12))


def test_vlash_conditions_on_the_command_for_tick_k0_plus_d_minus_1():
    strategy = build_strategy("vlash", {}, sctx(20))
    assert strategy.requires == {"future_state"}
    buffered = example_ctx(delay=4)  # tick 13: still in the buffer
    np.testing.assert_array_equal(strategy.plan(buffered).future_state, value(13))
    published = example_ctx(delay=2)  # tick 11: already published
    np.testing.assert_array_equal(strategy.plan(published).future_state, value(11))
    assert strategy.plans.records[-1].future_tick == 11
    assert strategy.plan(example_ctx(delay=0)).future_state is None  # measured state
    empty = planning(sctx(20), {}, {}, start_tick=10, now_tick=10, delay=3)
    assert strategy.plan(empty).future_state is None  # nothing commanded yet


def test_vlash_executes_the_chunk_from_the_tick_after_its_state():
    """The chunk conditioned on the command for k0 + d - 1 starts at k0 + d: index j goes to
    tick k0 + d + j; a late chunk loses the passed ticks, an early one lets the old plan run
    until its start."""
    strategy = build_strategy("vlash", {}, sctx(20))
    plan = strategy.plan(example_ctx(delay=4))  # k0 = 10, state = command for tick 13
    assert plan.start_tick == 14
    actions = np.arange(40.0).reshape(20, D)
    for ready, first in ((12, 14), (14, 14), (17, 17)):
        buf = ActionBuffer(D)
        for k in range(30):
            buf.put(k, value(k), (Contribution(0, k, 1.0),))
        for k in range(ready):
            buf.take(k)
        # the core starts the chunk where the plan says (k0 = 10 stays the chunk's obs_tick)
        c = Chunk(1, 1, 1, GRID.due(9), plan.start_tick, ready, actions, plan, obs_tick=10)
        merge(strategy, buf, c)
        assert buf.ticks()[0] == ready
        for k in range(ready, first):  # the old plan
            assert buf.get(k).provenance == (Contribution(0, k, 1.0),)
        for k in range(first, 34):
            assert buf.get(k).provenance == (Contribution(1, k - 14, 1.0),)
            np.testing.assert_array_equal(buf.get(k).value, actions[k - 14])
        assert buf.last_tick() == 33
    # Measured state (d = 0): the chunk starts at k0 as predicted.
    assert strategy.plan(example_ctx(delay=0)).start_tick == 10


def test_strategy_params_are_strict():
    for name in (
        "temporal_ensembling",
        "temporal_smoothing",
        "rtc",
        "training_time_rtc",
        "legato",
        "vlash",
    ):
        with pytest.raises(Exception, match="bogus"):
            build_strategy(name, {"bogus": 1}, sctx(20))
    with pytest.raises(Exception, match="min_overlap"):
        build_strategy("temporal_smoothing", {"min_overlap": 0}, sctx(20))
    with pytest.raises(Exception, match="guidance"):
        build_strategy("rtc", {"guidance": "jacobian"}, sctx(20))
    assert math.isclose(build_strategy("temporal_ensembling", {}, sctx(4)).params.m, 0.01)
