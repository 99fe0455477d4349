"""`rtvla eval` end to end on the MuJoCo robot: tiny evals, paired seeds, resume, fail-fast."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from rtvla.cli.main import main
from rtvla.config.loading import ConfigError
from rtvla.evaluation.aggregate import aggregate
from rtvla.evaluation.eval_config import EvalConfig
from rtvla.evaluation.harness import run_eval, trial_path
from rtvla.evaluation.report_md import render
from rtvla.model.checkpoint import git_revision

ROOT = Path(__file__).resolve().parents[1]
CKPT = ROOT / "checkpoints/default/transfer_cube_state.pt"

VOLATILE = ("wall_s", "trace_dir")


def tiny_config(tmp_path: Path, **over) -> Path:
    cfg = {
        "name": "tiny",
        "run": {
            "clock": {"kind": "virtual"},
            "rates": {"observation_hz": 30, "publish_hz": 30},
            "resample": {"time_scale": 0.6},
            "robot": {
                "name": "mujoco_aloha",
                "params": {
                    "task": "transfer_cube",
                    "time_limit_s": 1.8,
                    "cameras": [],
                    "privileged": True,
                },
            },
            "policy": {"name": "flow", "params": {"checkpoint": str(CKPT), "torch_threads": 1}},
            "strategy": {"name": "sync"},
        },
        "methods": [
            {
                "label": "sync",
                "strategy": {"name": "sync"},
                "sampler": {"name": "euler", "params": {"steps": 10}},
                "model_latency": {"kind": "normal", "ms": 61.6, "std_ms": 6.2},
            },
            {
                "label": "naive",
                "paper": "naive_async",
                "strategy": {"name": "naive_async"},
                "sampler": {"name": "euler", "params": {"steps": 2}},
                "rates": {"inference_hz": 1},
                "model_latency": {"kind": "normal", "ms": 30, "std_ms": 5},
            },
        ],
        "conditions": ["small_purple"],
        "trials": 2,
        "workers": 2,
        "progress": False,
    }
    cfg.update(over)
    path = tmp_path / "eval.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def stable(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in records]


def test_tiny_eval_end_to_end_writes_tables_csv_and_figures(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["eval", str(tiny_config(tmp_path)), "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert [m["label"] for m in res["methods"]] == ["sync", "naive"]
    assert all(m["n"] == 2 for m in res["methods"])
    rows = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"sync", "naive"}
    naive = res["methods"][1]
    # 1 Hz naive async with 1.67 s chunks overlaps the previous chunk's tail
    assert naive["continuity"]["report_joint"]["n_omega"] > 0
    assert naive["continuity"]["report_joint"]["tail_gap"] > 0
    assert naive["timing"]["T_model_ms"] < res["methods"][0]["timing"]["T_model_ms"]
    report = (out / "report.md").read_text()
    for heading in ("Table 3", "Table S1", "Table 4", "Tables 5, 7", "Paired comparisons"):
        assert heading in report
    assert "report (real robot, garment folding)" in report
    assert "naive async has the worst max acceleration" in report
    for png in ("success.png", "continuity.png", "local_sync.png", "local_naive.png"):
        assert (out / "figures" / png).stat().st_size > 1000
    assert "4 trials (4 run, 0 reused)" in capsys.readouterr().out


def test_same_seed_same_results_and_resume_after_an_interruption(tmp_path):
    cfg = EvalConfig.model_validate(yaml.safe_load(tiny_config(tmp_path).read_text()))
    out = tmp_path / "a"
    first, info = run_eval(cfg, out)
    assert info["ran"] == 4
    # paired: both methods saw the same scene seed in trial t
    assert {r["seed"] for r in first if r["trial"] == 1} == {cfg.seed + 1}
    # an interruption: one trial never finished, another left a torn temp file only
    trial_path(out, "naive", "small_purple", 1).unlink()
    victim = trial_path(out, "sync", "small_purple", 0)
    victim.with_name(victim.name + ".tmp123").write_text('{"trunc')
    victim.unlink()
    again, info = run_eval(cfg, out)
    assert (info["ran"], info["reused"]) == (2, 2)
    assert stable(again) == stable(first)  # reruns reproduce the lost trials exactly
    # a changed method config is not reused
    cfg.methods[1].sampler.params["steps"] = 3
    _, info = run_eval(cfg, out)
    assert (info["ran"], info["reused"]) == (2, 2)


def test_records_carry_the_code_revision_and_reused_ones_from_other_code_are_named(tmp_path):
    cfg = EvalConfig.model_validate(yaml.safe_load(tiny_config(tmp_path).read_text()))
    out = tmp_path / "a"
    first, info = run_eval(cfg, out)
    assert info["code_revision"] == git_revision() is not None
    assert {r["code_revision"] for r in first} == {info["code_revision"]}
    assert info["reused_revisions"] == []
    path = trial_path(out, "sync", "small_purple", 0)
    older = json.loads(path.read_text())
    older["code_revision"] = "0123abc"
    path.write_text(json.dumps(older))
    again, info = run_eval(cfg, out)
    assert (info["ran"], info["reused"]) == (0, 4)
    assert info["reused_revisions"] == ["0123abc"]
    assert "reused trials ran on 0123abc" in render(aggregate(cfg, again), info)


def test_a_missing_plugin_fails_before_anything_runs(tmp_path):
    path = tiny_config(tmp_path)
    cfg = EvalConfig.model_validate(yaml.safe_load(path.read_text()))
    cfg.methods[1].strategy.name = "legato_missing"
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=r"method 'naive'.*legato_missing"):
        run_eval(cfg, out)
    assert not out.exists()


def test_bad_eval_configs_are_named(tmp_path, capsys):
    path = tiny_config(tmp_path, trials=0)
    assert main(["eval", str(path)]) == 2
    assert "trials" in capsys.readouterr().err
    path = tiny_config(tmp_path, baseline="nope")
    assert main(["eval", str(path)]) == 2
    assert "baseline 'nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_ray_backend_gives_the_local_results(tmp_path):
    """A local Ray instance started here runs the same trials as Ray tasks."""
    ray = pytest.importorskip("ray")
    cfg = EvalConfig.model_validate(yaml.safe_load(tiny_config(tmp_path).read_text()))
    local, _ = run_eval(cfg, tmp_path / "local")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        cfg.backend = "ray"
        remote, info = run_eval(cfg, tmp_path / "ray")
    finally:
        ray.shutdown()
    assert info["backend"] == "ray" and info["ran"] == 4
    assert stable(remote) == stable(local)


def test_a_trial_stopped_by_a_signal_leaves_no_record(tmp_path, monkeypatch):
    """Ctrl-C reaches the workers too; their half-run episode must not count as a failure."""
    from rtvla.evaluation.harness import plan
    from rtvla.evaluation.trial import TrialInterrupted, run_trial
    from rtvla.runtime.agent import Agent, RunResult

    cfg = EvalConfig.model_validate(yaml.safe_load(tiny_config(tmp_path).read_text()))
    spec = plan(cfg, tmp_path / "out")[0]
    monkeypatch.setattr(
        Agent, "run", lambda self: RunResult(self.run_dir, {}, "signal:SIGINT", None)
    )
    with pytest.raises(TrialInterrupted, match="signal:SIGINT"):
        run_trial(spec)
