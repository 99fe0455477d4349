"""Soak: 30 minutes of virtual time on MuJoCo transfer cube with random 1 s latency spikes.

Afterwards every tick is accounted for (the trace checker), memory is flat, the envelope was
never violated, and every episode's outcome is recorded. Slow (minutes of wall time).
"""

from __future__ import annotations

import json
import os
import threading
import time

import numpy as np
import pytest

from rtvla.config.loading import validate
from rtvla.runtime.agent import Agent
from rtvla.trace.check import check_run
from tests.helpers import trace

VMAX = 3.0  # rad/s (and gripper units/s): the envelope's limit in this soak
SOAK_S = float(os.environ.get("RTVLA_SOAK_S", 1800))  # virtual seconds (shorter: a smoke run)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * 4096 / 2**20


@pytest.mark.slow
def test_thirty_minutes_of_virtual_time_with_latency_spikes(tmp_path):
    config = validate(
        {
            "name": "soak",
            "seed": 7,
            "duration_s": SOAK_S,
            "clock": {
                "kind": "virtual",
                "model_latency": {
                    "kind": "normal",
                    "ms": 61.6,
                    "std_ms": 6.2,
                    "spike_probability": 0.02,
                    "spike_ms": 1000.0,
                },
            },
            "rates": {"observation_hz": 30, "inference_hz": 3, "publish_hz": 50},
            "robot": {
                "name": "mujoco_aloha",
                "params": {
                    "task": "transfer_cube",
                    "conditions": ["small_purple", "large_pink", "medium_red"],
                    "time_limit_s": 10,
                    "cameras": [],
                    "privileged": True,
                },
            },
            "policy": {
                "name": "flow",
                "params": {
                    "checkpoint": "checkpoints/default/transfer_cube_state.pt",
                    "torch_threads": 1,
                },
            },
            "strategy": {"name": "naive_async"},
            "sampler": {"name": "euler", "params": {"steps": 10}},
            "safety": {"max_velocity": VMAX, "watchdog": {"degraded_after_s": 0.8}},
            "status": {"enabled": False},
        }
    )
    samples: list[float] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(1.0):
            samples.append(_rss_mb())

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    started = time.monotonic()
    result = Agent(config, run_dir=tmp_path).run()
    done.set()
    wall = time.monotonic() - started
    assert result.error is None, result.error
    assert check_run(tmp_path) == []
    t = trace(tmp_path)
    steps = []
    for episode in {a["episode"] for a in t["actions"]}:
        values = np.array([a["value"] for a in t["actions"] if a["episode"] == episode])
        steps.append(np.abs(np.diff(values, axis=0)).max())
    episodes = [e for e in t["events"] if e["event"] == "episode_start"]
    ends = [e for e in t["events"] if e["event"] == "episode_end"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    third = max(1, len(samples) // 3)
    early, late = np.median(samples[:third]), np.median(samples[-third:])
    print(
        f"\nsoak: {wall:.0f} s wall for {SOAK_S:.0f} s virtual; {len(episodes)} episodes, "
        f"{summary['successes']} successes; ticks due {summary['ticks_due']}, "
        f"published {summary['ticks_published']}, holds {summary['holds']}, "
        f"clips {summary['clips']}; RSS MB early {early:.0f} late {late:.0f} "
        f"max {max(samples):.0f}; curve {[round(x) for x in samples[:: len(samples) // 12 or 1]]}"
    )
    assert summary["ticks_due"] == round(SOAK_S * 50)
    assert len(ends) >= len(episodes) - 1  # the last may be cut by the run's end
    assert max(steps) <= VMAX / 50 + 1e-9  # the envelope held, every episode
    assert late - early < 100, (early, late)  # MB: flat, not growing with the run
