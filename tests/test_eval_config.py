"""The eval config: trial run configs, paired seeds, latency factors and clear errors."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
from pydantic import ValidationError

from rtvla.config.loading import ConfigError
from rtvla.evaluation.eval_config import (
    EvalConfig,
    config_hash,
    method_condition_raw,
    set_path,
    trial_seed,
)
from rtvla.evaluation.harness import plan

BASE = {
    "rates": {"publish_hz": 30},
    "robot": {"name": "mujoco_aloha", "params": {"task": "transfer_cube"}},
    "policy": {"name": "flow", "params": {"checkpoint": "a.pt"}},
    "strategy": {"name": "sync"},
}


def cfg(**over) -> EvalConfig:
    raw = {
        "run": BASE,
        "methods": [
            {
                "label": "a",
                "strategy": {"name": "sync"},
                "model_latency": {"kind": "normal", "ms": 60, "std_ms": 6},
            },
            {
                "label": "b",
                "strategy": {"name": "naive_async"},
                "rates": {"inference_hz": 2},
                "checkpoint": "b.pt",
                "set": {"resample.time_scale": 1.0},
            },
        ],
        "conditions": ["small_purple", {"name": "x4", "latency_factor": 4}],
        "trials": 3,
    }
    raw.update(over)
    return EvalConfig.model_validate(raw)


def test_a_trial_config_is_base_then_method_then_condition():
    c = cfg()
    raw = method_condition_raw(BASE, c.methods[1], c.conditions[0])
    assert raw["strategy"] == {"name": "naive_async", "params": {}}
    assert raw["rates"] == {"publish_hz": 30, "inference_hz": 2}
    assert raw["policy"]["params"]["checkpoint"] == "b.pt"
    assert raw["resample"] == {"time_scale": 1.0}
    assert raw["robot"]["params"]["conditions"] == ["small_purple"]  # bare name shorthand
    assert raw["episodes"] == 1 and raw["status"]["enabled"] is False
    assert BASE["rates"] == {"publish_hz": 30}  # the base is not modified
    x4 = method_condition_raw(BASE, c.methods[0], c.conditions[1])
    assert (
        x4["clock"]["model_latency"]["ms"] == 240 and x4["clock"]["model_latency"]["std_ms"] == 24
    )


def test_every_method_gets_the_same_seed_for_a_trial(tmp_path):
    c = cfg()
    specs = plan(c, tmp_path)
    assert len(specs) == 2 * 2 * 3
    for s in specs:
        ci = [x.name for x in c.conditions].index(s.condition)
        assert s.seed == trial_seed(c, ci, s.trial)
    seeds = {(s.condition, s.trial): set() for s in specs}
    for s in specs:
        seeds[(s.condition, s.trial)].add(s.seed)
    assert all(len(v) == 1 for v in seeds.values())
    assert len({s.config_hash for s in specs}) == len(specs)
    assert config_hash(specs[0].raw) == specs[0].config_hash


def test_the_hash_covers_the_contents_of_the_files_a_trial_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("policy.pt").write_bytes(b"weights v1")
    raw = {"policy": {"params": {"checkpoint": "policy.pt"}}, "name": "x" * 5000, "seed": 3}
    first = config_hash(raw)
    assert config_hash(copy.deepcopy(raw)) == first
    Path("policy.pt").write_bytes(b"weights v2")  # replaced under the same path
    second = config_hash(raw)
    assert second != first
    Path("policy.pt").unlink()  # a missing file is a plain string (validation names it)
    assert config_hash(raw) not in (first, second)


def test_bad_eval_configs_name_the_problem():
    with pytest.raises(ValidationError, match="duplicate names"):
        cfg(conditions=["small_purple", "small_purple"])
    with pytest.raises(ValidationError, match="label 'a b'"):
        cfg(methods=[{"label": "a b", "strategy": {"name": "sync"}}])
    with pytest.raises(ValidationError, match="baseline 'zz'"):
        cfg(baseline="zz")
    with pytest.raises(ValidationError, match="methods"):
        cfg(methods=[])
    with pytest.raises(ConfigError, match="rates is not a mapping"):
        set_path({"rates": 3}, "rates.publish_hz", 1)
