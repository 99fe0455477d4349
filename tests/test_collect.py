"""`rtvla collect`: demonstrations land in a LeRobot v3.0 dataset; --dry-run prints success."""

from __future__ import annotations

import numpy as np
import pytest

from rtvla.cli.main import main as cli_main
from rtvla.datasets import LeRobotDataset
from rtvla.robots.mujoco_aloha.tasks import TASKS

SMALL_CAMERAS = [
    "--set",
    "robot.params.cameras=[top,left_wrist]",
    "--set",
    "robot.params.width=64",
    "--set",
    "robot.params.height=48",
]


def test_collect_writes_a_readable_dataset(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = cli_main(
        [
            "collect",
            "configs/collect_transfer_cube.yaml",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--no-progress",
            *SMALL_CAMERAS,
        ]
    )
    assert rc == 0
    assert "collected 2 demonstrations (0 failed" in capsys.readouterr().out
    ds = LeRobotDataset(out)
    assert ds.num_episodes == 2 and ds.fps == 50
    prompts = {TASKS["transfer_cube"].conditions[c].prompt for c in ("small_purple", "large_pink")}
    seen = set()
    for i in range(2):
        ep = ds.episode(i)
        n = len(ep["timestamp"])
        assert n >= 300  # the whole scripted motion at 50 Hz
        assert ep["observation.state"].shape == (n, 14) and ep["action"].shape == (n, 14)
        assert ep["observation.images.top"].shape == (n, 48, 64, 3)
        assert ep["observation.images.left_wrist"].dtype == np.uint8
        np.testing.assert_allclose(np.diff(ep["timestamp"]), 0.02, atol=1e-5)
        # The state follows the commanded action (latency off): the arms really moved.
        assert np.abs(ep["action"][-1] - ep["action"][0]).max() > 0.3
        assert np.abs(ep["observation.state"][-1, :6] - ep["action"][-1, :6]).max() < 0.15
        seen.add(ep["task"])
    assert seen == prompts  # conditions cycle per episode


def test_dry_run_prints_success_per_condition(capsys):
    args = ["collect", "configs/collect_insertion.yaml", "--episodes", "2", "--dry-run"]
    rc = cli_main([*args, "--no-progress", "--seed", "40"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "task insertion, seeds 40..41" in out
    assert "default" in out and "2/2" in out


def test_collect_refuses_a_robot_without_tasks(tmp_path, capsys):
    config = tmp_path / "kinematic.yaml"
    config.write_text(
        "robot: {name: kinematic}\npolicy: {name: expert}\nstrategy: {name: naive_async}\n"
    )
    rc = cli_main(["collect", str(config), "--episodes", "1", "--out", str(tmp_path / "d")])
    assert rc == 2
    assert "collect needs robot mujoco_aloha" in capsys.readouterr().err
    config.write_text(
        "robot: {name: mujoco_aloha}\npolicy: {name: scripted}\nstrategy: {name: naive_async}\n"
    )
    rc = cli_main(["collect", str(config), "--episodes", "1", "--out", str(tmp_path / "d")])
    assert rc == 2
    assert "set policy.name to 'expert'" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    "config", ["configs/collect_transfer_cube.yaml", "configs/collect_insertion.yaml"]
)
def test_expert_success_over_100_seeds(config, capsys):
    """The figure for the closing note: >= 95% over 100 seeds for every task and condition."""
    assert cli_main(["collect", config, "--episodes", "100", "--dry-run", "--no-progress"]) == 0
    out = capsys.readouterr().out
    print(out)
    for line in out.splitlines():
        if "/100" in line:
            ok = int(line.split()[1].split("/")[0])
            assert ok >= 95, line


def test_collect_overwrite_resume_and_codec_flags(tmp_path, capsys):
    out = tmp_path / "ds"
    base = ["collect", "configs/collect_transfer_cube.yaml", "--out", str(out), "--no-progress"]
    tiny = ["--set", "robot.params.cameras=[top]", "--set", "robot.params.width=32"]
    tiny += ["--set", "robot.params.height=24"]
    assert cli_main([*base, "--episodes", "1", *tiny]) == 0
    capsys.readouterr()
    assert cli_main([*base, "--episodes", "1", *tiny]) == 2  # never appends or replaces unasked
    err = capsys.readouterr().err
    assert "--overwrite" in err and "--resume" in err and "overwrite=True" in err
    assert cli_main([*base, "--episodes", "1", "--resume", "--codec", "av1", *tiny]) == 2
    assert "append with --codec h264" in capsys.readouterr().err
    assert cli_main([*base, "--episodes", "1", "--resume", *tiny]) == 0
    assert "resuming" in capsys.readouterr().out
    ds = LeRobotDataset(out)
    assert ds.episode_indices == [0, 1]
    metas = [ds.episode_meta(i) for i in (0, 1)]
    assert [m["condition"] for m in metas] == ["small_purple", "large_pink"]  # cycling goes on
    assert metas[1]["seed"] > metas[0]["seed"]  # a new scene, not the first one again
    assert cli_main([*base, "--episodes", "1", "--overwrite", "--codec", "av1", *tiny]) == 0
    ds = LeRobotDataset(out)
    assert ds.num_episodes == 1
    assert ds.features["observation.images.top"]["info"]["video.codec"] == "av1"
