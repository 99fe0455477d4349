"""Replays a run directory and checks the trace's invariants.

- every tick of the run is accounted for exactly once: published, missed, no command, or
  between episodes, and the summary's counts agree;
- every provenance entry names a traced chunk and an index inside it, the chunk's `ticks`
  record says that index was placed at that tick, and the published value is the weighted
  sum of the named predictions;
- nothing from a chunk is published before the chunk was ready, and its realized delay is
  `ready_tick - start_tick`, with the ready tick not yet due when the reply arrived;
- ids (observations, requests, chunks) are unique over the run.

`check_run(run_dir)` returns the list of violations (empty: the trace is truthful).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rtvla.trace.writer import TRACE_FILES, read_trace

UNPUBLISHED_EVENTS = ("missed_ticks", "no_command", "between_episodes")
SUMMARY_KEYS = {
    "missed_ticks": "missed_ticks",
    "no_command": "no_command_ticks",
    "between_episodes": "between_episode_ticks",
}
TIME_EPS = 1e-6


def _load(run_dir: Path) -> dict[str, list[dict[str, Any]]]:
    return {kind: read_trace(run_dir, kind) for kind in TRACE_FILES}


def _unique(records: list[dict], key: str, kind: str, problems: list[str]) -> None:
    seen: set = set()
    for r in records:
        value = r.get(key)
        if value in seen:
            problems.append(f"{kind}: {key} {value} appears twice")
        seen.add(value)


def _check_accounting(t: dict, summary: dict | None, problems: list[str]) -> None:
    owner: dict[int, str] = {}

    def claim(tick: int, what: str) -> None:
        if tick in owner:
            problems.append(f"tick {tick} is both {owner[tick]} and {what}")
        owner[tick] = what

    for a in t["actions"]:
        claim(a["tick"], "published")
    counts = dict.fromkeys(UNPUBLISHED_EVENTS, 0)
    for e in t["events"]:
        if e["event"] in UNPUBLISHED_EVENTS:
            counts[e["event"]] += e["count"]
            for k in range(e["first"], e["first"] + e["count"]):
                claim(k, e["event"])
    if owner:
        first, last = min(owner), max(owner)
        holes = [k for k in range(first, last + 1) if k not in owner]
        if holes:
            problems.append(f"{len(holes)} ticks unaccounted for, first {holes[:5]}")
    if summary is not None:
        if summary.get("ticks_published") != len(t["actions"]):
            problems.append(
                f"summary ticks_published {summary.get('ticks_published')} != "
                f"{len(t['actions'])} traced"
            )
        for event, key in SUMMARY_KEYS.items():
            if key in summary and summary[key] != counts[event]:
                problems.append(f"summary {key} {summary[key]} != {counts[event]} traced")


def _check_provenance(t: dict, problems: list[str]) -> None:
    chunks = {c["chunk"]: c for c in t["chunks"]}
    for a in t["actions"]:
        prov = a["provenance"]
        if a["hold"]:
            if prov:
                problems.append(f"tick {a['tick']}: a hold names chunks {prov}")
            continue
        if not prov:
            problems.append(f"tick {a['tick']}: published from the buffer with no provenance")
            continue
        total = np.zeros(len(a["value"]))
        weights = 0.0
        for p in prov:
            c = chunks.get(p["chunk"])
            if c is None:
                problems.append(f"tick {a['tick']}: chunk {p['chunk']} is in no trace record")
                break
            j = p["index"]
            if not 0 <= j < len(c["actions"]):
                problems.append(f"tick {a['tick']}: index {j} outside chunk {p['chunk']}")
                break
            if c["ticks"][j] != a["tick"]:
                problems.append(
                    f"tick {a['tick']}: chunk {p['chunk']} records index {j} at {c['ticks'][j]}"
                )
            if a["tick"] < c["ready_tick"]:
                problems.append(
                    f"tick {a['tick']}: from chunk {p['chunk']} before its ready tick "
                    f"{c['ready_tick']}"
                )
            total += p["weight"] * np.asarray(c["actions"][j])
            weights += p["weight"]
        else:
            if abs(weights - 1.0) > 1e-6:
                problems.append(f"tick {a['tick']}: provenance weights sum to {weights}")
            elif a.get("clipped"):
                continue  # the envelope changed it: provenance says what was asked for
            elif not np.allclose(total, a["value"], atol=1e-9, rtol=1e-9):
                problems.append(f"tick {a['tick']}: value is not the named predictions' mix")


def _check_delays(t: dict, problems: list[str]) -> None:
    requests = {r["request"]: r for r in t["requests"]}
    period = None
    for c in t["chunks"]:
        k0 = c.get("k0", c["start_tick"])
        if c["delay_realized"] != c["ready_tick"] - k0:
            problems.append(f"chunk {c['chunk']}: delay_realized != ready_tick - k0")
        r = requests.get(c["request"])
        if r is None:
            problems.append(f"chunk {c['chunk']}: request {c['request']} not traced")
            continue
        if r.get("chunk") != c["chunk"]:
            problems.append(f"request {c['request']} names chunk {r.get('chunk')}")
        period = c.get("publish_period") or period
    if period is None or not t["actions"]:
        return
    # The tick grid from any published action: due = t0 + tick * period.
    a0 = t["actions"][0]
    t0 = a0["due"] - a0["tick"] * period
    for c in t["chunks"]:
        r = requests[c["request"]]
        if t0 + c["ready_tick"] * period < r["received"] - TIME_EPS:
            problems.append(f"chunk {c['chunk']}: ready tick {c['ready_tick']} was already due")


def check_run(run_dir: str | Path) -> list[str]:
    run_dir = Path(run_dir)
    t = _load(run_dir)
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    problems: list[str] = []
    if summary is None:
        problems.append("summary.json missing")
    _unique(t["observations"], "seq", "observations", problems)
    _unique(t["requests"], "request", "requests", problems)
    _unique(t["chunks"], "chunk", "chunks", problems)
    _check_accounting(t, summary, problems)
    _check_provenance(t, problems)
    _check_delays(t, problems)
    return problems
