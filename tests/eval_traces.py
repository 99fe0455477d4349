"""Hand-built run directories in the trace format, for the evaluation tests."""

from __future__ import annotations

import json
from pathlib import Path

import yaml


def write_run(
    run_dir: Path,
    chunks: list[dict],
    actions: list[dict],
    publish_hz: float = 10.0,
    requests: list[dict] | None = None,
    observations: list[dict] | None = None,
    events: list[dict] | None = None,
    config: dict | None = None,
) -> Path:
    """A run directory with the given records (episode 0 unless a record says otherwise)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = {"name": "hand", "rates": {"publish_hz": publish_hz}, "robot": {"name": "kinematic"}}
    cfg.update(config or {})
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    files = {
        "chunks.jsonl": chunks,
        "actions.jsonl": actions,
        "requests.jsonl": requests or [],
        "observations.jsonl": observations or [],
        "events.jsonl": events or [],
    }
    for name, recs in files.items():
        with open(run_dir / name, "w") as f:
            for r in recs:
                f.write(json.dumps({"episode": 0, **r}) + "\n")
    return run_dir


def chunk(cid: int, start: int, actions: list[list[float]], ticks=None) -> dict:
    return {
        "chunk": cid,
        "request": cid,
        "start_tick": start,
        "ready_tick": start,
        "actions": actions,
        "ticks": ticks if ticks is not None else [start + j for j in range(len(actions))],
        "delay_estimated": 0,
        "delay_realized": 0,
    }


def action(tick: int, value: list[float], prov=(), hold: bool = False) -> dict:
    return {
        "tick": tick,
        "value": value,
        "hold": hold,
        "provenance": [{"chunk": c, "index": i, "weight": w} for c, i, w in prov],
    }
