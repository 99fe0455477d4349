"""The shipped default: object poses recorded by `rtvla collect`, a state + object-pose flow
policy trained on them and run on the MuJoCo robot, and the shipped checkpoint's demo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import structlog
import torch

from rtvla.cli.main import main as cli_main
from rtvla.config.loading import load_raw
from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.datasets import LeRobotDataset
from rtvla.interfaces.policy import PolicySpec
from rtvla.model.normalize import Normalizer
from rtvla.plugins.factory import build_policy
from rtvla.trace.writer import TRACE_FILES
from rtvla.training.config import TrainConfig
from rtvla.training.data import InMemoryEpisodes, WindowSampler, state_stats
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401

ENV = "observation.environment_state"
FEATURES = ["observation.state", ENV]
DEFAULT_CKPT = Path("checkpoints/default/transfer_cube_state.pt")


@pytest.fixture(autouse=True)
def _reset_logging():
    yield
    structlog.reset_defaults()


@pytest.fixture(scope="module")
def pose_dataset(tmp_path_factory) -> Path:
    """Two privileged state-only demonstrations from configs/collect_default.yaml."""
    out = tmp_path_factory.mktemp("poses") / "ds"
    args = ["collect", "configs/collect_default.yaml", "--episodes", "2", "--out", str(out)]
    assert cli_main([*args, "--no-progress"]) == 0
    return out


def test_collect_records_the_cube_pose_every_tick(pose_dataset):
    ds = LeRobotDataset(pose_dataset)
    assert tuple(ds.features[ENV]["shape"]) == (7,)
    for i in range(2):
        ep = ds.episode(i)
        pose = ep[ENV]
        assert pose.shape == (len(ep["timestamp"]), 7)
        np.testing.assert_allclose(np.linalg.norm(pose[:, 3:], axis=1), 1.0, atol=1e-4)
        # the cube starts on the table and the demonstration lifts it (a real pose stream)
        assert pose[0, 2] < 0.06 and pose[:, 2].max() > pose[0, 2] + 0.1
    assert ENV in ds.stats and ds.stats[ENV]["mean"].shape == (7,)


def test_window_state_is_the_features_concatenated_and_normalized():
    n = 6
    ep = {
        "observation.state": np.arange(n * 4, dtype=np.float32).reshape(n, 4),
        ENV: 100 + np.arange(n * 3, dtype=np.float32).reshape(n, 3),
        "action": np.ones((n, 4), dtype=np.float32),
    }
    source = InMemoryEpisodes([ep], fps=50)
    stats = state_stats(source.stats, FEATURES)
    norm = Normalizer.from_stats(stats)
    assert norm.state_dim == 7
    data = WindowSampler(source, [0], tiny_config(state_dim=7, horizon=3), norm, FEATURES)
    got = data.batch(torch.tensor([2])).prefix.state[0].numpy()
    raw = np.concatenate([ep["observation.state"][2], ep[ENV][2]])
    np.testing.assert_allclose(
        got, (raw - stats["observation.state"]["mean"]) / norm.state_std.numpy(), rtol=1e-5
    )
    with pytest.raises(ValueError, match="lacks state features"):
        WindowSampler(source, [0], tiny_config(state_dim=7, horizon=3), norm, ["nope"])
    with pytest.raises(ValueError, match="stats lack state features"):
        state_stats(source.stats, ["observation.state", "nope"])


def _train_tiny(dataset: Path, out: Path) -> Path:
    raw = load_raw("configs/train_default.yaml")
    raw.update(steps=3, batch_size=4, out_dir=str(out), progress=False, checkpoint_every=3)
    raw["dataset"].update(root=str(dataset), val_episodes=1)
    raw["model"].update(width=32, heads=2, prefix_layers=1, expert_layers=1)
    raw["validation"] = {"every": 3, "windows": 8}
    result = Trainer(TrainConfig.model_validate(raw)).run()
    assert result.step == 3
    return out / "model.pt"


def test_pose_policy_reads_the_object_pose_from_extras(pose_dataset, tmp_path):
    ckpt = _train_tiny(pose_dataset, tmp_path / "train")
    spec = PolicySpec(action_dim=14, state_dim=14, control_period=0.02)
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 2}, spec)
    assert backend.state_features == FEATURES and backend.config.state_dim == 21
    ep = LeRobotDataset(pose_dataset).episode(0)

    def req(pose: np.ndarray | None) -> PolicyRequest:
        extras = {} if pose is None else {"object_poses": pose.reshape(1, 7)}
        return PolicyRequest(
            request_id=0,
            state=ep["observation.state"][0].astype(np.float64),
            images={},
            prompt=ep["task"],
            plan=RequestPlan(delay=0, horizon=50),
            noise_seed=3,
            extras=extras,
        )

    a = backend.infer(req(ep[ENV][0])).actions
    b = backend.infer(req(ep[ENV][0] + np.array([0.1, -0.1, 0, 0, 0, 0, 0]))).actions
    assert a.shape == (50, 14) and np.isfinite(a).all()
    assert not np.allclose(a, b)  # the cube's position is an input
    with pytest.raises(ValueError, match="privileged: true"):
        backend.infer(req(None))


def test_pose_policy_refuses_an_unknown_state_feature(pose_dataset, tmp_path):
    ckpt_path = _train_tiny(pose_dataset, tmp_path / "train")
    from rtvla.model.checkpoint import load_checkpoint, save_checkpoint

    ckpt = load_checkpoint(ckpt_path)
    ckpt.train_config["dataset"]["state_features"] = ["observation.state", "observation.secret"]
    bad = save_checkpoint(tmp_path / "bad.pt", ckpt)
    spec = PolicySpec(action_dim=14, state_dim=14, control_period=0.02)
    with pytest.raises(ValueError, match=r"observation\.secret.*cannot be built"):
        build_policy("flow", {"checkpoint": str(bad)}, "euler", {"steps": 2}, spec)


def test_shipped_checkpoint_is_small_and_state_plus_pose():
    assert DEFAULT_CKPT.is_file(), "the default checkpoint must be committed"
    assert DEFAULT_CKPT.stat().st_size < 16e6
    from rtvla.model.checkpoint import load_checkpoint

    ckpt = load_checkpoint(DEFAULT_CKPT)
    assert ckpt.optimizer_state is None  # weights only
    assert ckpt.train_config["dataset"]["state_features"] == FEATURES
    demo = load_raw("configs/demo.yaml")
    assert demo["policy"]["params"]["checkpoint"] == str(DEFAULT_CKPT)
    assert demo["robot"]["params"]["privileged"] is True


def test_demo_runs_one_episode_of_transfer_cube_with_the_shipped_policy(tmp_path, capsys):
    rc = cli_main(
        ["run", "configs/demo.yaml", "--episodes", "1", "--no-status", "--out", str(tmp_path)]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "robot mujoco_aloha, policy flow" in out
    assert "stopped: episodes" in out
    assert "episodes 1, success 1/1" in out  # seed 0, small purple cube: the policy solves it
    for name in TRACE_FILES.values():
        assert (tmp_path / name).is_file()


def test_camera_checkpoint_beside_the_default_sees_three_cameras_and_runs(tmp_path, capsys):
    from rtvla.model.checkpoint import load_checkpoint

    path = Path("checkpoints/default/transfer_cube_cameras.pt")
    ckpt = load_checkpoint(path)
    assert ckpt.model_config.cameras == ["top", "left_wrist", "right_wrist"]
    assert ckpt.train_config["dataset"]["state_features"] == ["observation.state"]
    assert load_raw("configs/demo_cameras.yaml")["policy"]["params"]["checkpoint"] == str(path)
    args = ["run", "configs/demo_cameras.yaml", "--episodes", "1", "--no-status"]
    rc = cli_main([*args, "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "robot mujoco_aloha, policy flow" in out and "errors 0" in out
    assert "stopped: episodes" in out and "episodes 1, success" in out
