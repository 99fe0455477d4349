"""Multimodal expert variants (issue 14): modes drawn per episode from the seed, each mode a
different motion from the same scene, recorded per episode by `rtvla collect`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import structlog
import yaml

from rtvla.cli.main import main as cli_main
from rtvla.datasets import LeRobotDataset
from rtvla.policies.expert import ExpertParams
from rtvla.robots.mujoco_aloha.experts import CONTROL_HZ, ExpertPlanner, expert_rng
from rtvla.robots.mujoco_aloha.modes import MODE_NAMES, choose_mode, mode_name
from rtvla.robots.mujoco_aloha.tasks import get_task


@pytest.fixture(autouse=True)
def _reset_logging():
    yield
    structlog.reset_defaults()


def test_modes_are_drawn_from_the_seed_and_default_has_none():
    draws = [choose_mode("multimodal", "insertion", s) for s in range(40)]
    assert draws == [choose_mode("multimodal", "insertion", s) for s in range(40)]
    assert set(draws) == {0, 1} and 10 <= sum(draws) <= 30
    assert all(choose_mode("default", "transfer_cube", s) is None for s in range(5))
    assert choose_mode("multimodal", "transfer_cube", 3, forced=1) == 1
    assert mode_name("insertion", None) == "default"
    assert mode_name("transfer_cube", 0) == MODE_NAMES["transfer_cube"][0]
    with pytest.raises(ValueError, match="forced mode needs"):
        choose_mode("default", "insertion", 0, forced=0)
    with pytest.raises(ValueError, match="not a mode"):
        choose_mode("multimodal", "insertion", 0, forced=2)
    with pytest.raises(ValueError, match="unknown expert variant set"):
        choose_mode("bimodal", "insertion", 0)
    assert ExpertParams(task="insertion").variants == "default"


def _plans(task_name: str, condition: str, seed: int):
    task = get_task(task_name)
    planner = ExpertPlanner(task.build_model(condition), task, condition)
    objects = task.sample_poses(np.random.default_rng(seed))
    return [planner.plan(objects, expert_rng(seed), m) for m in (None, 0, 1)]


def test_transfer_cube_modes_hand_over_at_two_heights():
    default, low, high = _plans("transfer_cube", "medium_red", 4)
    # the handover point is the right arm's waypoint 5 (the meeting point)
    z = [p.paths[1].wps[5].pos[2] for p in (default, low, high)]
    assert z[1] < z[0] - 0.03 and z[2] > z[0] + 0.05
    # same jitter draws: the grasp (before the modes split) is the same in all three
    for p in (low, high):
        np.testing.assert_array_equal(p.paths[1].wps[2].pos, default.paths[1].wps[2].pos)
    k = int(5.0 * CONTROL_HZ)  # at the handover the joint targets differ clearly
    assert np.abs(low.actions[k] - high.actions[k]).max() > 0.1


def test_insertion_modes_move_one_arm_first():
    default, left_first, right_first = _plans("insertion", "default", 7)
    k = int(0.9 * CONTROL_HZ)  # 0.9 s in: the leader is on its way, the follower still waits
    start = default.actions[0]

    def moved(plan, arm):
        return np.abs(plan.actions[k, 7 * arm : 7 * arm + 6] - start[7 * arm : 7 * arm + 6]).max()

    assert moved(default, 0) > 0.1 and moved(default, 1) > 0.1
    assert moved(left_first, 0) > 0.1 and moved(left_first, 1) < 1e-3
    assert moved(right_first, 1) > 0.1 and moved(right_first, 0) < 1e-3
    assert len(left_first.actions) == len(default.actions) + int(CONTROL_HZ)


def test_collect_records_the_mode_per_episode(tmp_path):
    config = yaml.safe_load(Path("configs/collect_multimodal_insertion.yaml").read_text())
    assert config["policy"]["params"]["variants"] == "multimodal"
    out = tmp_path / "ds"
    args = ["collect", "configs/collect_multimodal_insertion.yaml", "--episodes", "2"]
    assert cli_main([*args, "--out", str(out), "--seed", "10", "--no-progress"]) == 0
    ds = LeRobotDataset(out)
    for i in ds.episode_indices:
        meta = ds.episode_meta(i)
        mode = choose_mode("multimodal", "insertion", int(meta["seed"]))
        assert meta["mode"] == mode and meta["mode_name"] == MODE_NAMES["insertion"][mode]


def test_collect_rejects_a_forced_mode_without_variants(tmp_path, capsys):
    config = yaml.safe_load(Path("configs/collect_insertion.yaml").read_text())
    config["robot"]["params"]["cameras"] = []
    config["policy"]["params"]["mode"] = 1
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(config))
    assert cli_main(["collect", str(path), "--episodes", "1", "--dry-run", "--no-progress"]) != 0
    assert "forced mode needs" in capsys.readouterr().err
