"""The command line: run, config, plugins; config errors; broken plugins; SIGINT."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rtvla.trace.writer import TRACE_FILES
from tests.helpers import BASE

ROOT = Path(__file__).resolve().parents[1]


def rtvla(*args, env=None, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "rtvla.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
    )


def write_config(path: Path, config: dict) -> Path:
    path.write_text(yaml.safe_dump(config))
    return path


def test_demo_config_runs_and_prints_summary(tmp_path):
    out = tmp_path / "run"
    res = rtvla("run", "configs/demo.yaml", "--no-status", "--out", str(out), "--duration", "3")
    assert res.returncode == 0, res.stderr
    assert "ticks due 150: published " in res.stdout
    assert "publish lateness" in res.stdout and "inference latency" in res.stdout
    for name in TRACE_FILES.values():
        assert (out / name).is_file()
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["duration_s"] == 3.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks_due"] == 150
    assert summary["ticks_published"] + summary["no_command_ticks"] == 150


def test_config_prints_resolved_config_with_overrides(tmp_path):
    res = rtvla(
        "config",
        "configs/demo.yaml",
        "--set",
        "rates.publish_hz=100",
        "--set",
        "strategy.params.horizon=7",
    )
    assert res.returncode == 0, res.stderr
    resolved = yaml.safe_load(res.stdout)
    assert resolved["rates"]["publish_hz"] == 100
    assert resolved["strategy"]["params"] == {"horizon": 7}
    assert resolved["robot"]["params"]["history_s"] == 1.0  # plugin defaults filled in


def test_config_errors_name_the_key(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", BASE)
    cases = [
        (["--set", "rates.publish_hz=-5"], "rates.publish_hz"),
        (["--set", "rates.bogus=1"], "rates.bogus"),
        (["--set", "robot.params.tau_s=fast"], "robot.params.tau_s"),
        (["--set", "robot.params.nope=1"], "robot.params.nope"),
        (["--set", "strategy.name=warp_drive"], "available: "),
        (["--set", "clock.kind=sundial"], "clock.kind"),
        (["--set", "novalue"], "expected key.path=value"),
    ]
    for extra, needle in cases:
        res = rtvla("run", str(cfg), *extra)
        assert res.returncode == 2, (extra, res.stdout)
        assert needle in res.stderr, (extra, res.stderr)
        assert "Traceback" not in res.stderr
    res = rtvla("run", str(tmp_path / "missing.yaml"))
    assert res.returncode == 2 and "not found" in res.stderr


def _broken_plugin_env(tmp_path: Path) -> dict:
    """A distribution on PYTHONPATH whose strategy entry point fails to import."""
    dist = tmp_path / "site" / "rtvla_broken-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: rtvla-broken\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[rtvla.strategies]\nbroken = rtvla_broken_missing.mod:Strategy\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "site"), env.get("PYTHONPATH", "")])
    return env


def test_plugins_lists_groups_and_reports_broken_plugin(tmp_path):
    env = _broken_plugin_env(tmp_path)
    res = rtvla("plugins", "--json", env=env)
    assert res.returncode == 0, res.stderr
    listing = json.loads(res.stdout)
    assert set(listing) >= {
        "rtvla.strategies",
        "rtvla.samplers",
        "rtvla.objectives",
        "rtvla.robots",
        "rtvla.policies",
    }
    strategies = {p["name"]: p for p in listing["rtvla.strategies"]}
    assert strategies["sync"]["dist"] == "rtvla" and strategies["sync"]["error"] is None
    assert strategies["prefix_replan"]["dist"] == "rtvla-example-plugins"
    assert "ModuleNotFoundError" in strategies["broken"]["error"]
    assert strategies["naive_async"]["error"] is None  # the others still load
    text = rtvla("plugins", env=env)
    assert "BROKEN" in text.stdout and "naive_async" in text.stdout
    # A config naming the broken plugin fails clearly.
    cfg = write_config(tmp_path / "c.yaml", {**BASE, "strategy": {"name": "broken"}})
    res = rtvla("run", str(cfg), env=env)
    assert res.returncode == 2 and "failed to load" in res.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_leaves_complete_trace(tmp_path, sig):
    cfg = write_config(
        tmp_path / "c.yaml",
        {
            **BASE,
            "duration_s": 60,
            "clock": {"kind": "real", "start_delay_s": 0.05},
            "executor": {"kind": "thread"},
        },
    )
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtvla.cli.main", "run", str(cfg), "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        actions = out / "actions.jsonl"
        while time.monotonic() < deadline:
            if actions.exists() and actions.stat().st_size > 20000:
                break
            time.sleep(0.1)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, stderr  # as a shell reports a signal's exit
    assert f"stopped: signal:{sig.name}" in stdout
    for name in TRACE_FILES.values():
        lines = (out / name).read_text().splitlines()
        for line in lines:
            json.loads(line)  # every line complete
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "stop" and events[-1]["reason"] == f"signal:{sig.name}"
    summary = json.loads((out / "summary.json").read_text())
    n_actions = len((out / "actions.jsonl").read_text().splitlines())
    assert summary["ticks_published"] == n_actions > 50
