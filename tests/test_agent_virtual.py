"""The full agent in virtual time: kinematic robot, scripted policy, sync and naive_async."""

import itertools

import numpy as np
import pytest

from rtvla.core.ticks import TickGrid
from rtvla.trace.check import check_run
from tests.helpers import run_agent, trace

DURATION = 4.0
PUBLISH_HZ = 50
OBS_HZ = 30


def _chunks_by_id(chunks):
    return {c["chunk"]: c for c in chunks}


def _check_common(run_dir, result):
    t = trace(run_dir)
    actions, chunks = t["actions"], _chunks_by_id(t["chunks"])
    ticks = [a["tick"] for a in actions]
    assert check_run(run_dir) == []
    # Rates achieved exactly, no tick published twice, none skipped; before the first chunk
    # nothing is published (the kinematic robot names no safe hold).
    s = result.summary
    assert len(actions) + s["no_command_ticks"] == DURATION * PUBLISH_HZ == s["ticks_due"]
    assert s["no_command_ticks"] <= 8
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
    assert len(t["observations"]) == DURATION * OBS_HZ
    grid = TickGrid(actions[0]["due"] - ticks[0] / PUBLISH_HZ, PUBLISH_HZ)
    for a in actions:
        assert a["due"] == pytest.approx(grid.due(a["tick"]), abs=1e-9)
        assert a["lateness"] == pytest.approx(0.0, abs=1e-9)
    # Every non-hold action is exactly the chunk action the provenance names.
    last_value = None
    for a in actions:
        if a["hold"]:
            assert a["provenance"] == []
            if last_value is not None:
                assert a["value"] == last_value  # hold = the last command
        else:
            (p,) = a["provenance"]
            chunk = chunks[p["chunk"]]
            assert p["weight"] == 1.0
            assert a["value"] == chunk["actions"][p["index"]]
            assert a["tick"] >= chunk["ready_tick"]  # nothing published before it arrived
        last_value = a["value"]
    # Requests match chunks, with estimated and realized delays and Eq. 1 components.
    for r in t["requests"]:
        c = chunks[r["chunk"]]
        assert r["delay_realized"] == c["ready_tick"] - c["start_tick"] == c["delay"]
        assert r["received"] >= r["sent"]
        assert r["T_model"] == pytest.approx(r["received"] - r["sent"], abs=1e-9)
        for key in ("T_pre", "T_up", "T_down", "T_queue", "delay_estimated"):
            assert key in r
    s = result.summary
    assert s["ticks_published"] == len(actions)
    assert s["holds"] == sum(a["hold"] for a in actions)
    assert s["chunks_received"] == len(chunks)
    return t, chunks


def test_naive_async_publishes_latest_chunk_for_each_tick(tmp_path):
    result = run_agent(tmp_path, duration_s=DURATION)
    t, chunks = _check_common(tmp_path, result)
    ordered = sorted(chunks.values(), key=lambda c: c["chunk"])
    for a in t["actions"]:
        if a["hold"]:
            continue
        # The chunk in force for tick k is the newest one that had arrived by then.
        arrived = [c for c in ordered if c["ready_tick"] <= a["tick"]]
        assert a["provenance"][0]["chunk"] == arrived[-1]["chunk"]
        chunk = chunks[a["provenance"][0]["chunk"]]
        assert a["tick"] == chunk["start_tick"] + a["provenance"][0]["index"]
    # Back-to-back inference with ~60 ms model time + ~26 ms feedback delay: d is 4-6 ticks.
    delays = [c["delay"] for c in ordered]
    assert min(delays) >= 3 and max(delays) <= 7
    # Async execution never stops: the only holds are before the first chunk arrived (the
    # driver's safe hold, if it names one).
    first_chunk = min(c["ready_tick"] for c in chunks.values())
    assert not any(a["hold"] for a in t["actions"] if a["tick"] >= first_chunk)


def test_sync_stops_infers_and_executes_whole_prefix(tmp_path):
    result = run_agent(
        tmp_path, duration_s=DURATION, strategy={"name": "sync", "params": {"horizon": 10}}
    )
    t, chunks = _check_common(tmp_path, result)
    by_chunk = {}
    for a in t["actions"]:
        if not a["hold"]:
            (p,) = a["provenance"]
            by_chunk.setdefault(p["chunk"], []).append((a["tick"], p["index"]))
    for cid, items in by_chunk.items():
        chunk = chunks[cid]
        # Executed from its first action at the first tick after arrival, s actions.
        assert items == [(chunk["ready_tick"] + i, i) for i in range(len(items))]
        assert len(items) == 10 or cid == max(by_chunk)
    requests = t["requests"]
    due = {a["tick"]: a["due"] for a in t["actions"]}
    for prev, nxt in itertools.pairwise(requests):
        last_tick = chunks[prev["chunk"]]["ready_tick"] + 9
        # The next request waits until the previous prefix is done, then observes afresh.
        assert nxt["sent"] >= due[last_tick]
        assert nxt["obs_received"] >= due[last_tick]
    # The robot holds while the policy computes: about one hold run per chunk.
    assert result.summary["holds"] >= 3 * (len(chunks) - 1)


@pytest.mark.parametrize("strategy", ["sync", "naive_async"])
def test_same_seed_same_trace(tmp_path, strategy):
    files = ["observations", "requests", "chunks", "actions", "events"]
    contents = []
    for run in ("a", "b", "c"):
        seed = 1 if run != "c" else 2
        run_agent(tmp_path / run, duration_s=2.0, seed=seed, strategy={"name": strategy})
        contents.append({f: (tmp_path / run / f"{f}.jsonl").read_text() for f in files})
    assert contents[0] == contents[1]
    assert contents[0]["actions"] != contents[2]["actions"]


def _realized_speed(run_dir, settle_s=1.0, frequency_hz=0.25):
    """Angular speed of the published circle in joints (0, 1), relative to the policy's."""
    acts = [a for a in trace(run_dir)["actions"] if a["due"] >= settle_s]
    values = np.array([a["value"] for a in acts])
    times = np.array([a["due"] for a in acts])
    phase = np.unwrap(np.arctan2(values[:, 0], values[:, 1]))
    return np.polyfit(times, phase, 1)[0] / (2 * np.pi * frequency_hz)


def test_misalignment_shows_in_trace(tmp_path):
    """A driver that stamps states when received (not when acquired) misplaces every chunk by
    its feedback delay: each new chunk restarts from where the robot was, so the published
    motion falls behind the policy's intent. With true stamps it keeps pace."""
    delay = {
        "feedback_delay": {"kind": "fixed", "mean_ms": 120.0},
        "command_delay": {"kind": "off"},
        "tau_s": 0.005,
    }
    run_agent(tmp_path / "true", duration_s=3.0, robot={"params": {**delay, "stamp": "true"}})
    run_agent(tmp_path / "naive", duration_s=3.0, robot={"params": {**delay, "stamp": "received"}})
    # Not 1.0: each chunk restarts from the observed state, which trails the command by the
    # robot's first-order lag (tau 5 ms), and the chunk's first action is due exactly at k0.
    assert _realized_speed(tmp_path / "true") > 0.9
    assert _realized_speed(tmp_path / "naive") < 0.8
