"""Training: windows and padding, the schedule, loss going down, the CLI, LeRobot data."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import structlog
import torch
import yaml

from rtvla.cli.main import main
from rtvla.model.checkpoint import load_checkpoint
from rtvla.model.normalize import Normalizer
from rtvla.plugins.factory import build_sampler
from rtvla.training.config import OptimizerConfig, TrainConfig
from rtvla.training.data import InMemoryEpisodes, WindowSampler, open_dataset
from rtvla.training.evaluate import sampled_action_mse, validation_loss
from rtvla.training.schedule import learning_rate
from rtvla.training.synthetic import generate_episodes
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config, tiny_model  # noqa: F401


@pytest.fixture(autouse=True)
def _reset_logging():
    """The CLI binds structlog to the (captured) stderr of the moment; unbind it after."""
    yield
    structlog.reset_defaults()


def ramp_episode(n: int, dim: int, offset: float) -> dict:
    a = offset + np.arange(n * dim, dtype=np.float32).reshape(n, dim)
    return {
        "observation.state": a - 0.5,
        "action": a,
        "timestamp": np.arange(n, dtype=np.float32) / 50,
        "task": f"episode {offset}",
    }


def test_windows_pad_past_the_episode_end_and_mask_it():
    config = tiny_config(horizon=5)
    source = InMemoryEpisodes([ramp_episode(7, 4, 0.0), ramp_episode(3, 4, 1000.0)], fps=50)
    norm = Normalizer.identity(4, 4)
    data = WindowSampler(source, [0, 1], config, norm)
    assert len(data) == 10
    batch = data.batch(torch.tensor([0, 4, 7, 9]))
    ep0, ep1 = source.episode(0)["action"], source.episode(1)["action"]
    np.testing.assert_array_equal(batch.actions[0].numpy(), ep0[0:5])
    np.testing.assert_array_equal(batch.actions[1].numpy(), np.concatenate([ep0[4:7], ep0[[6, 6]]]))
    assert batch.action_mask[1].tolist() == [True, True, True, False, False]
    # frame 7 is episode 1's first frame: its window never reads into another episode
    np.testing.assert_array_equal(batch.actions[2].numpy(), np.concatenate([ep1, ep1[[2, 2]]]))
    assert batch.action_mask[3].tolist() == [True, False, False, False, False]
    np.testing.assert_array_equal(
        batch.prefix.state[2].numpy(), source.episode(1)["observation.state"][0]
    )
    assert not torch.equal(batch.prefix.prompt_ids[0], batch.prefix.prompt_ids[2])


def test_windows_normalize_with_the_dataset_stats():
    source = generate_episodes(3, length=40, dim=4, seed=2)
    norm = Normalizer.from_stats(source.stats)
    data = WindowSampler(source, [0, 1, 2], tiny_config(), norm)
    assert abs(float(data.action.mean())) < 1e-4
    assert abs(float(data.action.std()) - 1.0) < 0.05


def test_schedule_warms_up_then_decays_to_the_end_value():
    c = OptimizerConfig(lr=1e-3, end_lr=1e-4, warmup_steps=10)
    lrs = [learning_rate(s, c, 110) for s in range(111)]
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3)
    assert all(b >= a for a, b in itertools.pairwise(lrs[:10]))
    assert all(b <= a + 1e-15 for a, b in itertools.pairwise(lrs[10:]))
    assert lrs[60] == pytest.approx(1e-4 + 0.9e-3 * 0.5)
    assert lrs[110] == pytest.approx(1e-4)


def small_config(out, objective="two_stage", steps=150, **extra) -> TrainConfig:
    raw = {
        "out_dir": str(out),
        "steps": steps,
        "batch_size": 16,
        "dataset": {
            "kind": "generated",
            "generated": {"episodes": 10, "length": 60},
            "val_episodes": 2,
        },
        "model": tiny_config().model_dump(),
        "objective": {"name": objective},
        "optimizer": {"lr": 2e-3, "end_lr": 2e-4, "warmup_steps": 10},
        "validation": {"every": 50, "windows": 64, "samplers": [{"name": "two_stage"}]},
        "checkpoint_every": 50,
        "progress": False,
    }
    raw.update(extra)
    return TrainConfig.model_validate(raw)


@pytest.mark.parametrize("objective", ["two_stage", "flow_matching"])
def test_training_reduces_validation_loss(tmp_path, objective):
    trainer = Trainer(small_config(tmp_path, objective))
    before = trainer.validate()
    result = trainer.run()
    after = result.history[-1]
    assert result.step == 150 and [h["step"] for h in result.history] == [50, 100, 150]
    assert after["val_loss"] < 0.6 * before["val_loss"], (before, after)
    assert after["val_action_mse_two_stage"] < 0.6 * before["val_action_mse_two_stage"]
    lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert any("val_loss" in x for x in lines) and any("grad_norm" in x for x in lines)
    assert (tmp_path / "best.pt").exists()
    assert load_checkpoint(tmp_path / "last.pt").step == 150
    shipped = load_checkpoint(tmp_path / "model.pt")
    assert shipped.step == 150 and shipped.optimizer_state is None
    assert (tmp_path / "model.pt").stat().st_size < 0.5 * (tmp_path / "last.pt").stat().st_size


def test_validation_metrics_are_reproducible():
    config = tiny_config()
    model = tiny_model(config)
    source = generate_episodes(2, length=30, dim=4)
    data = WindowSampler(source, [0, 1], config, Normalizer.from_stats(source.stats))
    batches = data.fixed_batches(20, 8)
    assert validation_loss(model, batches, 3) == validation_loss(model, batches, 3)
    sampler = build_sampler("two_stage", {})
    assert sampled_action_mse(model, batches, sampler, 3) == sampled_action_mse(
        model, batches, sampler, 3
    )


def test_images_reach_the_prefix():
    config = tiny_config(cameras=["top"])
    model = tiny_model(config)
    source = generate_episodes(2, length=30, dim=4, cameras=("top",), image_size=24)
    data = WindowSampler(source, [0, 1], config, Normalizer.from_stats(source.stats))
    batch = data.batch(torch.tensor([3, 3]))
    assert batch.prefix.images["top"].shape == (2, 3, 16, 16)
    batch.prefix.images["top"][1] = 255 - batch.prefix.images["top"][1]
    x = torch.randn(1, 8, 4).expand(2, -1, -1)
    with torch.no_grad():
        v = model.velocity(model.encode(batch.prefix), x, 0.5, 0.5)
    assert not torch.allclose(v[0], v[1])


def write_yaml(path, data) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_train_cli_writes_a_checkpoint(tmp_path, capsys):
    cfg = small_config(tmp_path / "out", steps=4).model_dump(mode="json")
    cfg["validation"]["every"] = 2
    path = write_yaml(tmp_path / "t.yaml", cfg)
    assert main(["train", path, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "steps/s" in out and "checkpoint:" in out
    assert load_checkpoint(tmp_path / "out" / "last.pt").step == 4
    longer = ["train", path, "--steps", "6", "--resume", "auto", "--no-progress"]
    assert main(longer) == 2  # more steps reshape the cosine schedule: not the same run
    assert "steps: 4 != 6" in capsys.readouterr().err
    assert main([*longer, "--fine-tune"]) == 0
    assert load_checkpoint(tmp_path / "out" / "last.pt").step == 6


def test_train_cli_reports_bad_config(tmp_path, capsys):
    cfg = small_config(tmp_path / "out", steps=4).model_dump(mode="json")
    cfg["optimizer"]["lr"] = -1
    assert main(["train", write_yaml(tmp_path / "bad.yaml", cfg)]) == 2
    assert "optimizer.lr" in capsys.readouterr().err
    cfg["optimizer"]["lr"] = 1e-3
    cfg["objective"] = {"name": "nope"}
    assert main(["train", write_yaml(tmp_path / "bad2.yaml", cfg)]) == 2
    assert "no rtvla.objectives plugin named 'nope'" in capsys.readouterr().err


def test_shipped_train_configs_validate():
    paths = sorted(Path("configs").glob("train_*.yaml"))
    assert len(paths) >= 6, paths
    for path in paths:
        with open(path) as f:
            TrainConfig.model_validate(yaml.safe_load(f))


def test_trains_from_a_lerobot_dataset(tmp_path):
    datasets = pytest.importorskip("rtvla.datasets")
    source = generate_episodes(4, length=40, dim=4, cameras=("top",), image_size=16, seed=1)
    writer = datasets.LeRobotWriter(
        tmp_path / "ds",
        fps=50,
        robot_type="test",
        features={"observation.state": (4,), "action": (4,)},
        cameras=["top"],
        image_shape=(16, 16, 3),
    )
    for i in range(source.num_episodes):
        writer.add_episode(
            frames={k: v for k, v in source.episode(i).items() if k != "task"},
            task=source.episode(i)["task"],
        )
    writer.finalize()
    ds = open_dataset(str(tmp_path / "ds"), cameras=["top"])
    ep = ds.episode(1)
    np.testing.assert_array_equal(ep["action"], source.episode(1)["action"])
    assert ep["task"] == source.episode(1)["task"]
    assert ep["observation.images.top"].shape == (40, 16, 16, 3)
    state_only = open_dataset(str(tmp_path / "ds"))
    assert "observation.images.top" not in state_only.episode(0)  # no video decoding
    cfg = small_config(
        tmp_path / "out",
        steps=3,
        dataset={"kind": "lerobot", "root": str(tmp_path / "ds"), "val_episodes": 1},
        model=tiny_config(cameras=["top"]).model_dump(),
    )
    result = Trainer(cfg).run()
    assert result.step == 3 and np.isfinite(result.history[-1]["val_loss"])
    with pytest.raises(ValueError, match="lacks"):
        open_dataset(str(tmp_path / "ds"), cameras=["wrist"])


def test_train_then_run_the_checkpoint_with_the_shipped_configs(tmp_path, capsys):
    out = tmp_path / "ckpt"
    assert (
        main(
            [
                "train",
                "configs/train_state.yaml",
                "--steps",
                "2",
                "--out",
                str(out),
                "--no-progress",
                "--set",
                "dataset.generated.episodes=5",
                "--set",
                "dataset.val_episodes=1",
                "--set",
                "validation.windows=16",
                "--set",
                "validation.samplers=[]",
            ]
        )
        == 0
    )
    code = main(
        [
            "run",
            "configs/run_flow_kinematic.yaml",
            "--no-status",
            "--duration",
            "1.5",
            "--out",
            str(tmp_path / "run"),
            "--set",
            f"policy.params.checkpoint={out / 'last.pt'}",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "policy flow" in text and "errors 0" in text


def test_validation_samplers_of_one_plugin_get_distinct_metric_labels():
    from rtvla.config.models import PluginRef
    from rtvla.training.trainer import sampler_labels

    refs = [
        PluginRef(name="euler", params={"steps": 5}),
        PluginRef(name="euler", params={"steps": 10}),
        PluginRef(name="two_stage"),
    ]
    assert list(sampler_labels(refs)) == ["euler_steps5", "euler_steps10", "two_stage"]
    with pytest.raises(ValueError, match="twice"):
        sampler_labels([PluginRef(name="euler"), PluginRef(name="euler")])
