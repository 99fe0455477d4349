"""The shipped camera-only checkpoints (issue 15): what they see, and that they still solve
the scenes their closed-loop table recorded (checkpoints/default/README.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from rtvla.cli.main import main
from rtvla.config.loading import load_raw
from rtvla.model.checkpoint import load_checkpoint

SHIPPED = {
    "transfer_cube": ("checkpoints/default/transfer_cube_cameras.pt", "configs/demo_cameras.yaml"),
    "insertion": (
        "checkpoints/default/insertion_cameras.pt",
        "configs/demo_cameras_insertion.yaml",
    ),
}


@pytest.mark.parametrize("task", sorted(SHIPPED))
def test_camera_checkpoint_sees_cameras_and_joints_only(task):
    path, demo = SHIPPED[task]
    ckpt = load_checkpoint(path)
    c = ckpt.model_config
    assert c.cameras == ["top", "left_wrist", "right_wrist"] and c.image_encoder == "keypoints"
    assert ckpt.state_features == ["observation.state"]  # no object pose, no episode time
    assert c.state_dim == 14 and c.aux_dim > 0  # the pose is a training-only target
    assert ckpt.train_config["auxiliary"]["features"] == ["observation.environment_state"]
    run = load_raw(demo)
    assert run["policy"]["params"]["checkpoint"] == path
    assert run["robot"]["params"].get("privileged", False) is False


# Scenes the closed-loop tables recorded as solved with Euler-10 (seeds 1000.., sync, latency
# off, virtual clock: benchmarks/results/camera_policy_*_success.json), replayed through
# `rtvla run`: (extra arguments, successes).
RECORDED = {
    "transfer_cube": (["--set", "seed=1000", "--set", "robot.params.conditions=[large_pink]"], 1),
    "insertion": (["--set", "seed=1000"], 1),
}


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(SHIPPED))
def test_camera_checkpoint_solves_its_recorded_scenes(task, tmp_path, capsys):
    path, demo = SHIPPED[task]
    extra, successes = RECORDED[task]
    args = ["run", demo, "--episodes", "1", *extra, "--no-status", "--out", str(tmp_path)]
    rc = main(args)
    out = capsys.readouterr().out
    assert rc == 0, out
    m = re.search(r"success (\d+)/(\d+)", out)
    assert m, out
    assert int(m.group(1)) == successes, out
    assert Path(path).is_file()
