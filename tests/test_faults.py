"""Faults the runtime survives: the robot holds, nothing is lost, the user is told why."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from rtvla.runtime.agent import Agent, StartupError
from rtvla.trace.check import check_run
from rtvla.trace.writer import TRACE_FILES
from tests.helpers import BASE, make_config, merge, run_agent, trace

ROOT = Path(__file__).resolve().parent.parent


def _all_lines_parse(run_dir: Path) -> int:
    n = 0
    for name in TRACE_FILES.values():
        for line in (run_dir / name).read_text().splitlines():
            json.loads(line)
            n += 1
    return n


def test_an_unwritable_trace_directory_is_refused_before_the_robot_moves(tmp_path):
    parent = tmp_path / "readonly"
    parent.mkdir()
    parent.chmod(0o500)
    if os.access(parent, os.W_OK):  # root ignores permission bits
        (parent / "run").write_text("a file where the run directory should be")
        target = parent / "run"
    else:
        target = parent / "run"
    with pytest.raises(StartupError, match="cannot write the trace"):
        Agent(make_config(), run_dir=target)
    parent.chmod(0o700)


def test_a_full_disk_at_start_is_a_clear_error(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").symlink_to("/dev/full")  # every write: ENOSPC
    with pytest.raises(StartupError, match="No space left"):
        Agent(make_config(), run_dir=run_dir)


def _limit_file_size(limit: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_disk_full_mid_run_stops_the_run_with_every_written_line_whole(tmp_path):
    """The file size limit turns the trace's writes into EFBIG part-way through the run,
    as a full disk does: the run stops with that reason and exit code 74, the robot holds
    (stop), and every line already written still parses."""
    config = merge(BASE, {"duration_s": 20.0, "trace": {"dir": str(tmp_path)}})
    cfg_path = tmp_path / "run.yaml"
    cfg_path.write_text(yaml.safe_dump(config))
    out = tmp_path / "run"
    res = subprocess.run(
        [sys.executable, "-m", "rtvla.cli.main", "run", str(cfg_path), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        preexec_fn=_limit_file_size(200_000),
    )
    assert res.returncode == 74, res.stderr
    assert "trace_failed" in res.stdout and "File too large" in res.stderr
    assert _all_lines_parse(out) > 100
    assert not (out / "summary.json.tmp").exists()


def test_a_strategy_hook_that_raises_is_reported_and_the_robot_keeps_its_command(
    tmp_path, monkeypatch
):
    from rtvla_methods.strategies.sync import SyncStrategy

    calls = {"n": 0}

    def on_publish(self, action):
        calls["n"] += 1
        if calls["n"] % 10 == 0:
            raise KeyError("bug in a third-party strategy")

    def hold(self, tick, last):
        raise ZeroDivisionError("bug in hold")

    monkeypatch.setattr(SyncStrategy, "on_publish", on_publish)
    monkeypatch.setattr(SyncStrategy, "hold", hold)
    result = run_agent(tmp_path, duration_s=2.0, strategy={"name": "sync"})
    assert result.stop_reason == "duration" and result.error is None
    t = trace(tmp_path)
    errors = [e for e in t["events"] if e["event"] == "error"]
    sources = {e["source"] for e in errors}
    assert sources == {"strategy.on_publish", "strategy.hold"}
    holds = [a for a in t["actions"] if a["hold"]]
    assert holds  # sync holds while it infers: the last command went out instead
    assert result.summary["counters"]["strategy_hook_errors"] == len(errors)
    assert check_run(tmp_path) == []


def test_state_feedback_that_stops_trips_the_watchdog(tmp_path, monkeypatch):
    from rtvla.robots.kinematic import KinematicRobot

    original = KinematicRobot.observe

    async def observe(self):
        if self.ctx.clock.now() > 1.0:
            raise TimeoutError("no state feedback from the arm")
        return await original(self)

    monkeypatch.setattr(KinematicRobot, "observe", observe)
    result = run_agent(
        tmp_path,
        duration_s=10.0,
        safety={"watchdog": {"degraded_after_s": 0.5, "stop_after_s": 1.5}},
    )
    t = trace(tmp_path)
    stopped = [e for e in t["events"] if e["event"] == "episode_stopped"]
    assert stopped and stopped[0]["reason"] == "watchdog"
    assert result.summary["errors"] > 10  # every failed observe counted
    late = [a for a in t["actions"] if a["published"] > 1.0 + 0.5 + 0.1]
    assert late and all(a["hold"] for a in late)  # held on, not the stale plan
    assert check_run(tmp_path) == []


def test_a_robot_that_raises_in_command_stops_the_run_with_a_complete_trace(tmp_path, monkeypatch):
    from rtvla.robots.kinematic import KinematicRobot

    original = KinematicRobot.command
    calls = {"n": 0}

    def command(self, action, t):
        calls["n"] += 1
        if calls["n"] == 25:
            raise ConnectionError("arm bus timed out")
        original(self, action, t)

    monkeypatch.setattr(KinematicRobot, "command", command)
    result = run_agent(tmp_path, duration_s=3.0)
    assert result.stop_reason == "error" and "arm bus" in result.error
    assert json.loads((tmp_path / "summary.json").read_text())["stop_reason"] == "error"
    _all_lines_parse(tmp_path)


def test_sigterm_during_start_up_exits_143_before_the_robot_is_touched(tmp_path):
    config = merge(
        BASE,
        {
            "policy": {
                "name": "flow",
                "params": {"checkpoint": "checkpoints/default/transfer_cube_state.pt"},
            },
            "robot": {"name": "kinematic", "params": {"dof": 14}},
        },
    )
    cfg_path = tmp_path / "run.yaml"
    cfg_path.write_text(yaml.safe_dump(config))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rtvla.cli.main",
            "run",
            str(cfg_path),
            "--out",
            str(tmp_path / "r"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.0)  # importing torch and loading the checkpoint
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode in (143, -signal.SIGTERM), stderr
    if (tmp_path / "r").exists():  # the loop had started: then the trace is complete
        _all_lines_parse(tmp_path / "r")


def test_nan_replies_never_reach_the_robot_and_the_episode_stops_after_n(tmp_path, monkeypatch):
    from rtvla.policies.scripted import ScriptedPolicy

    def nan_reply(self, request):
        from rtvla.core.types import PolicyReply

        return PolicyReply(actions=np.full((25, 6), np.nan), timing={"model_s": 0.06})

    monkeypatch.setattr(ScriptedPolicy, "infer", nan_reply)
    run_agent(tmp_path, duration_s=5.0, inference={"max_consecutive_failures": 4})
    t = trace(tmp_path)
    # nothing valid ever came: only the driver's safe hold (its setpoint) went out
    assert all(a["hold"] and a["provenance"] == [] for a in t["actions"])
    assert all(np.isfinite(a["value"]).all() for a in t["actions"])
    stopped = [e for e in t["events"] if e["event"] == "episode_stopped"]
    assert stopped[0]["reason"] == "inference_failed" and "non-finite" in stopped[0]["detail"]


def test_stale_camera_frames_are_not_sent_to_the_policy(tmp_path, monkeypatch):
    """Frames that stop updating (their stamp stays behind): with max_input_age_s the loop
    waits for a fresh one and, when none comes, stops the episode naming the stale camera."""
    from dataclasses import replace

    from rtvla.policies.scripted import ScriptedPolicy
    from rtvla.robots.kinematic import KinematicRobot

    monkeypatch.setattr(
        ScriptedPolicy, "required_inputs", property(lambda self: frozenset({"image:top"}))
    )
    original = KinematicRobot.observe

    async def observe(self):
        obs = await original(self)
        now = self.ctx.clock.now()
        frame_stamp = min(now, 1.0)  # the camera froze at t = 1 s
        return replace(
            obs,
            images={"top": np.zeros((4, 4, 3), np.uint8)},
            sensor_stamps={**obs.sensor_stamps, "top": frame_stamp},
        )

    monkeypatch.setattr(KinematicRobot, "observe", observe)
    run_agent(tmp_path, duration_s=10.0, inference={"max_input_age_s": 0.2, "input_wait_s": 1.0})
    t = trace(tmp_path)
    assert all(r["obs_stamp"] <= 1.2 + 0.1 for r in t["requests"])
    stopped = [e for e in t["events"] if e["event"] == "episode_stopped"]
    assert stopped[0]["reason"] == "missing_inputs"
    assert "image:top (stale)" in stopped[0]["detail"]
