"""Shared helpers for agent tests: configs for the kinematic robot and the scripted policy."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from rtvla.config.loading import validate
from rtvla.runtime.agent import Agent, RunResult
from rtvla.trace.writer import read_trace

BASE: dict[str, Any] = {
    "name": "test",
    "seed": 0,
    "duration_s": 4.0,
    "clock": {"kind": "virtual", "model_latency": {"kind": "normal", "ms": 60, "std_ms": 8}},
    "rates": {"observation_hz": 30, "inference_hz": None, "publish_hz": 50},
    "robot": {
        "name": "kinematic",
        "params": {
            "dof": 6,
            "command_delay": {"kind": "normal", "mean_ms": 15.3, "std_ms": 5.4},
            "feedback_delay": {"kind": "normal", "mean_ms": 26.4, "std_ms": 6.2},
        },
    },
    "policy": {"name": "scripted", "params": {"horizon": 25}},
    "strategy": {"name": "naive_async"},
    "sampler": {"name": "euler", "params": {"steps": 5}},
    "status": {"enabled": False},
}


def merge(base: dict, patch: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in patch.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def make_config(**patch: Any):
    return validate(merge(BASE, patch))


def run_agent(run_dir: Path, **patch: Any) -> RunResult:
    return Agent(make_config(**patch), run_dir=run_dir).run()


def trace(run_dir: Path) -> dict[str, list[dict]]:
    return {
        kind: read_trace(run_dir, kind)
        for kind in ("observations", "requests", "chunks", "actions", "events")
    }
