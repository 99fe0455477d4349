"""Continuity and smoothness metrics on hand-built traces with known gaps and accelerations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtvla.evaluation.continuity import derivatives, episode_continuity, handovers
from rtvla.evaluation.trace_io import TraceFormatError, load_run
from tests.eval_traces import action, chunk, write_run


def two_chunk_run(tmp_path):
    """Chunk 0 predicts ticks 0..5, chunk 1 (start 3) ticks 3..8; 0..2 from chunk 0, 3..8 from 1.

    Joint 0: chunk 0 says 0.0 everywhere, chunk 1 says 0.3 -> |a - tail| = 0.3 at ticks 3, 4, 5.
    Joint 1: chunk 0 says k*0.1 at tick k, chunk 1 says k*0.1 + 0.05 -> 0.05 at 3, 4, 5.
    """
    c0 = chunk(0, 0, [[0.0, k * 0.1] for k in range(6)])
    c1 = chunk(1, 3, [[0.3, k * 0.1 + 0.05] for k in range(3, 9)])
    acts = [action(k, c0["actions"][k], [(0, k, 1.0)]) for k in range(3)]
    acts += [action(k, c1["actions"][k - 3], [(1, k - 3, 1.0)]) for k in range(3, 9)]
    return write_run(tmp_path / "run", [c0, c1], acts, publish_hz=10.0)


def test_tail_and_switch_gap_where_the_previous_tail_is_known(tmp_path):
    trace = load_run(two_chunk_run(tmp_path))
    ep = trace.episodes[0]
    h = handovers(ep)
    assert list(h.ticks[h.in_omega]) == [3, 4, 5]  # chunk 0 predicts up to tick 5
    assert list(h.ticks[h.in_b]) == [3]  # the first tick of chunk 1
    np.testing.assert_allclose(h.tail[3], [0.0, 0.3])
    m = episode_continuity(ep, trace.period)
    np.testing.assert_allclose(m.omega.per_joint(), [0.3, 0.05])
    assert m.omega.n == 3 and m.b.n == 1
    assert m.omega.mean() == pytest.approx(0.175)  # d_k = mean over joints
    assert m.b.mean([1]) == pytest.approx(0.05)


def test_acceleration_of_a_step_is_the_second_difference_over_h_squared(tmp_path):
    trace = load_run(two_chunk_run(tmp_path))
    m = episode_continuity(trace.episodes[0], trace.period)
    # joint 0: 0, 0, 0, 0.3, 0.3 ... -> (0.3 - 0 + 0) / 0.1^2 = 30 at tick 3, -30 at tick 4
    assert m.max_acc[0] == pytest.approx(30.0)
    # joint 1: a ramp of 0.1 with a 0.05 step at tick 3 -> 0.05 / 0.01 = 5
    assert m.max_acc[1] == pytest.approx(5.0)


def test_no_overlap_gives_undefined_gaps_not_zero(tmp_path):
    """Sync-like: chunk 1 starts where chunk 0 ends, so no tick of Omega (n = 0: None)."""
    c0 = chunk(0, 0, [[0.0]] * 3)
    c1 = chunk(1, 3, [[1.0]] * 3)
    acts = [action(k, [0.0], [(0, k, 1.0)]) for k in range(3)]
    acts += [action(k, [1.0], [(1, k - 3, 1.0)]) for k in range(3, 6)]
    trace = load_run(write_run(tmp_path / "r", [c0, c1], acts))
    m = episode_continuity(trace.episodes[0], trace.period)
    assert m.omega.n == 0 and m.b.n == 0
    assert m.omega.mean() is None and m.b.mean() is None


def test_holds_are_outside_omega_but_inside_the_acceleration(tmp_path):
    c0 = chunk(0, 0, [[0.0]] * 4)
    c1 = chunk(1, 2, [[0.2]] * 4)
    acts = [
        action(0, [0.0], [(0, 0, 1.0)]),
        action(1, [0.0], hold=True),
        action(2, [0.2], [(1, 0, 1.0)]),
        action(3, [0.2], [(1, 1, 1.0)]),
    ]
    trace = load_run(write_run(tmp_path / "r", [c0, c1], acts))
    h = handovers(trace.episodes[0])
    assert list(h.ticks[h.in_omega]) == [2, 3]
    assert list(h.ticks[h.in_b]) == [2]  # after a hold the new chunk's first tick is a handover
    m = episode_continuity(trace.episodes[0], trace.period)
    assert m.b.mean() == pytest.approx(0.2)
    assert m.max_acc[0] == pytest.approx(20.0)  # 0, 0 (hold), 0.2: 0.2 / 0.01


def test_an_ensembled_action_counts_as_the_newest_chunk(tmp_path):
    """Temporal ensembling: tick 2 mixes both chunks; its tail is chunk 0's prediction."""
    c0 = chunk(0, 0, [[0.0]] * 4)
    c1 = chunk(1, 2, [[1.0]] * 4)
    acts = [
        action(0, [0.0], [(0, 0, 1.0)]),
        action(1, [0.0], [(0, 1, 1.0)]),
        action(2, [0.5], [(0, 2, 0.5), (1, 0, 0.5)]),
        action(3, [0.75], [(0, 3, 0.25), (1, 1, 0.75)]),
    ]
    trace = load_run(write_run(tmp_path / "r", [c0, c1], acts))
    m = episode_continuity(trace.episodes[0], trace.period)
    assert m.omega.n == 2 and m.b.n == 1
    assert m.omega.mean() == pytest.approx((0.5 + 0.75) / 2)
    assert m.b.mean() == pytest.approx(0.5)


def test_missed_ticks_break_the_finite_differences():
    ticks = np.array([0, 1, 2, 4, 5, 6])
    values = np.array([[0.0], [0.0], [0.0], [5.0], [5.0], [5.0]])
    vel, acc = derivatives(ticks, values, 0.1)
    assert math.isnan(vel[3, 0]) and math.isnan(acc[3, 0]) and math.isnan(acc[4, 0])
    assert acc[5, 0] == 0.0 and vel[4, 0] == 0.0


def test_no_command_records_are_not_published_actions(tmp_path):
    c0 = chunk(0, 2, [[1.0]] * 3)
    acts = [
        {"tick": 0, "no_command": True},
        {"tick": 1, "kind": "no_command"},
        *[action(k, [1.0], [(0, k - 2, 1.0)]) for k in range(2, 5)],
    ]
    trace = load_run(write_run(tmp_path / "r", [c0], acts))
    assert [a.tick for a in trace.episodes[0].actions] == [2, 3, 4]


def test_ids_are_keyed_per_episode_and_unique_run_ids_work_too(tmp_path):
    """Chunk 0 in episode 0 and chunk 0 in episode 1 are different chunks."""
    c_a = {**chunk(0, 0, [[0.0]] * 4), "episode": 0}
    c_b = {**chunk(0, 0, [[1.0]] * 4), "episode": 1}
    acts = [
        {**action(k, [float(e)], [(0, k, 1.0)]), "episode": e} for e in (0, 1) for k in range(4)
    ]
    trace = load_run(write_run(tmp_path / "r", [c_a, c_b], acts))
    assert sorted(trace.episodes) == [0, 1]
    assert trace.episodes[1].chunks[0].actions[0, 0] == 1.0


def test_a_provenance_naming_an_unknown_chunk_is_an_error(tmp_path):
    acts = [action(0, [0.0], [(7, 0, 1.0)])]
    trace = load_run(write_run(tmp_path / "r", [chunk(0, 0, [[0.0]])], acts))
    with pytest.raises(ValueError, match="chunks \\[7\\]"):
        handovers(trace.episodes[0])


def test_bad_run_directories_are_named(tmp_path):
    with pytest.raises(TraceFormatError, match="not found"):
        load_run(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(TraceFormatError, match=r"no config\.yaml"):
        load_run(tmp_path / "empty")
    run = write_run(tmp_path / "r", [{"chunk": 0, "start_tick": 0}], [])
    with pytest.raises(TraceFormatError, match="missing field 'actions'"):
        load_run(run)
