"""Scripted experts and success detection: the expert succeeds, doing nothing or dropping fails,
and `rtvla run` with the expert as a policy completes episodes with success in the trace."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rtvla.cli.main import main as cli_main
from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.policies.expert import ExpertParams, ExpertPolicy
from rtvla.robots.mujoco_aloha import MujocoAlohaParams
from rtvla.robots.mujoco_aloha.rollout import ExpertController, hold_still, run_episodes
from rtvla.trace.writer import read_trace


def episodes(task: str, conditions: list[str], seeds: list[int], controller=None, **params):
    p = MujocoAlohaParams(task=task, conditions=conditions, cameras=[], **params)
    return list(run_episodes(p, seeds, controller, tail_s=0.0))


@pytest.mark.parametrize(
    ("task", "condition"),
    [
        ("transfer_cube", "small_purple"),
        ("transfer_cube", "large_pink"),
        ("transfer_cube", "medium_red"),
        ("insertion", "default"),
    ],
)
def test_expert_succeeds(task, condition):
    for ep in episodes(task, [condition], [11, 12]):
        assert ep.success, (task, condition, ep.seed, ep.reward)
        assert ep.reward == 4
        assert 4.0 < ep.elapsed_s < 8.0  # completion time of the scripted motion
        assert ep.condition == condition


def test_doing_nothing_fails_at_the_time_limit():
    (ep,) = episodes("transfer_cube", ["medium_red"], [0], lambda robot: hold_still, time_limit_s=3)
    assert not ep.success
    assert ep.reward == 0
    assert ep.elapsed_s == pytest.approx(3.0, abs=0.03)


def test_a_dropped_cube_fails():
    class Dropper(ExpertController):
        """The expert, except that the right gripper lets go while carrying the cube."""

        def __call__(self, t, obs):
            action = super().__call__(t, obs).copy()
            if t > 4.0:  # lifted, well before the handover (at 4.3 s the cube can stay on
                action[13] = 1.0  # the open fingers until the left gripper takes it)
            return action

    (ep,) = episodes("transfer_cube", ["medium_red"], [11], Dropper, time_limit_s=9)
    assert not ep.success
    assert ep.reward == 2  # it was lifted (stage 2), never handed over
    (ok,) = episodes("transfer_cube", ["medium_red"], [11], time_limit_s=9)
    assert ok.success  # the same episode without the drop succeeds


def test_expert_policy_needs_privileged_extras():
    spec = PolicySpec(action_dim=14, state_dim=14, control_period=0.02)
    policy = ExpertPolicy(ExpertParams(), spec, None)
    request = PolicyRequest(0, np.zeros(14), {}, "", RequestPlan(delay=0, horizon=50), 0)
    with pytest.raises(ValueError, match="privileged: true"):
        policy.infer(request)


@pytest.mark.parametrize("config", ["configs/sim_transfer_cube.yaml", "configs/sim_insertion.yaml"])
def test_rtvla_run_with_expert_policy_succeeds(tmp_path, config, capsys):
    out = tmp_path / "run"
    rc = cli_main(
        [
            "run",
            config,
            "--episodes",
            "1",
            "--no-status",
            "--out",
            str(out),
            "--set",
            "robot.params.cameras=[top]",
            "--set",
            "robot.params.width=32",
            "--set",
            "robot.params.height=32",
        ]
    )
    assert rc == 0
    assert "success 1/1" in capsys.readouterr().out
    ends = [e for e in read_trace(out, "events") if e["event"] == "episode_end"]
    assert len(ends) == 1 and ends[0]["success"] is True and ends[0]["reward"] == 4
    summary = json.loads((out / "summary.json").read_text())
    assert summary["successes"] == 1 and summary["clock"] == "virtual"
    obs = read_trace(out, "observations")
    assert obs[0]["images"] == {"top": [32, 32, 3]}
    assert obs[-1]["true_times"]["state"] < obs[-1]["sensor_stamps"]["state"]


def test_rtvla_run_with_mujoco_is_reproducible(tmp_path):
    """Same seed, same trajectory through the whole agent (latency chain on, virtual clock)."""
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        args = ["run", "configs/sim_transfer_cube.yaml", "--episodes", "1", "--no-status"]
        assert cli_main([*args, "--out", str(out), "--set", "robot.params.cameras=[]"]) == 0
        runs.append(out)
    for kind in ("observations", "actions"):
        a, b = (read_trace(r, kind) for r in runs)
        assert len(a) == len(b) > 100
        assert a == b


def test_expert_jitter_varies_demonstrations_of_one_scene():
    from rtvla.robots.mujoco_aloha.experts import ExpertPlanner, expert_rng
    from rtvla.robots.mujoco_aloha.tasks import get_task

    task = get_task("transfer_cube")
    planner = ExpertPlanner(task.build_model("medium_red"), task, "medium_red")
    poses = task.sample_poses(np.random.default_rng(3))
    a = planner.plan(poses, expert_rng(1)).actions
    b = planner.plan(poses, expert_rng(2)).actions
    c = planner.plan(poses, expert_rng(1)).actions
    np.testing.assert_array_equal(a, c)  # seeded: reproducible
    n = min(len(a), len(b))
    assert 0.001 < np.abs(a[:n] - b[:n]).max() < 0.5  # different, but only slightly
    assert np.abs(np.diff(a, axis=0)).max() < 0.1  # smooth joint targets (rad per 20 ms)
