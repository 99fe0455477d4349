"""Checkpoints: round trip, clear errors for mismatches, exact resume."""

from __future__ import annotations

import pytest
import torch

from rtvla.interfaces.policy import PolicySpec
from rtvla.model.checkpoint import CheckpointError, load_checkpoint
from rtvla.plugins.factory import build_policy
from rtvla.training.config import TrainConfig
from rtvla.training.trainer import Trainer
from tests.flow_util import (  # noqa: F401
    one_torch_thread,
    random_normalizer,
    tiny_batch,
    tiny_config,
    tiny_model,
    write_checkpoint,
)


def test_round_trip_keeps_weights_normalization_and_provenance(tmp_path):
    config = tiny_config(cameras=["top"])
    path = write_checkpoint(tmp_path / "m.pt", config, seed=3)
    ckpt = load_checkpoint(path, expect=config)
    assert ckpt.model_config == config
    assert ckpt.step == 7
    assert ckpt.train_config == {"note": "random weights for tests"}
    assert ckpt.git_revision and len(ckpt.git_revision.split("+")[0]) == 40
    ref_norm = random_normalizer(config, seed=3)
    for key, value in ref_norm.state_dict().items():
        torch.testing.assert_close(ckpt.normalizer.state_dict()[key], value)
    original = tiny_model(config, seed=3)
    loaded = ckpt.build_model()
    batch = tiny_batch(config)
    x = torch.randn(batch.actions.shape)
    with torch.no_grad():
        a = original.velocity(original.encode(batch.prefix), x, 0.4, 0.1)
        b = loaded.velocity(loaded.encode(batch.prefix), x, 0.4, 0.1)
    assert torch.equal(a, b)


def test_mismatched_model_config_fails_clearly(tmp_path):
    config = tiny_config()
    path = write_checkpoint(tmp_path / "m.pt", config)
    with pytest.raises(CheckpointError, match=r"width: 32 != 64"):
        load_checkpoint(path, expect=tiny_config(width=64))


def test_backend_refuses_a_checkpoint_for_another_robot(tmp_path):
    path = write_checkpoint(tmp_path / "m.pt", tiny_config(cameras=["top"]))
    spec = PolicySpec(action_dim=6, state_dim=4, control_period=0.02, cameras=("top",))
    with pytest.raises(ValueError, match=r"action_dim 4 != robot's 6"):
        build_policy("flow", {"checkpoint": str(path)}, "euler", {}, spec)
    no_cam = PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=())
    with pytest.raises(ValueError, match=r"cameras \['top'\] not provided"):
        build_policy("flow", {"checkpoint": str(path)}, "euler", {}, no_cam)
    ok = PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=("top",))
    with pytest.raises(ValueError, match=r"horizon 8 != expected 50"):
        build_policy("flow", {"checkpoint": str(path), "horizon": 50}, "euler", {}, ok)


def test_missing_or_foreign_files_fail_clearly(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="not an rtvla flow checkpoint"):
        load_checkpoint(other)


def train_config(out, steps, **extra) -> TrainConfig:
    raw = {
        "out_dir": str(out),
        "steps": steps,
        "batch_size": 4,
        "dataset": {
            "kind": "generated",
            "generated": {"episodes": 4, "length": 30},
            "val_episodes": 1,
        },
        "model": tiny_config().model_dump(),
        "objective": {"name": "two_stage"},
        "optimizer": {"lr": 1e-3, "warmup_steps": 2},
        "validation": {"every": 100, "windows": 8},
        "checkpoint_every": 3,
        "progress": False,
    }
    raw.update(extra)
    return TrainConfig.model_validate(raw)


def test_resume_continues_exactly(tmp_path):
    straight = Trainer(train_config(tmp_path / "a", 6))
    straight.run()
    first = Trainer(train_config(tmp_path / "b", 6))
    first.run(steps=3)
    resumed = Trainer(train_config(tmp_path / "b", 6), resume=tmp_path / "b" / "last.pt")
    assert resumed.step == 3
    resumed.run()
    for (name, p), q in zip(
        straight.model.state_dict().items(), resumed.model.state_dict().values(), strict=True
    ):
        assert torch.equal(p, q), name
    ckpt = load_checkpoint(tmp_path / "b" / "last.pt")
    assert ckpt.step == 6
    assert ckpt.train_config["objective"]["name"] == "two_stage"


def test_resume_with_another_model_fails(tmp_path):
    Trainer(train_config(tmp_path / "a", 3)).run()
    other = train_config(tmp_path / "a", 6, model=tiny_config(width=64).model_dump())
    with pytest.raises(CheckpointError, match=r"cannot resume.*width"):
        Trainer(other, resume=tmp_path / "a" / "last.pt")


def test_checkpoint_size_of_the_default_model(tmp_path):
    """The default model must make a few-MB checkpoint (it ships with the project)."""
    from rtvla.model.config import FlowModelConfig

    config = FlowModelConfig()
    path = write_checkpoint(tmp_path / "d.pt", config)
    size_mb = path.stat().st_size / 1e6
    assert size_mb < 12, size_mb


def test_init_from_loads_weights_with_a_fresh_schedule(tmp_path):
    Trainer(train_config(tmp_path / "a", 3)).run()
    ckpt = load_checkpoint(tmp_path / "a" / "last.pt")
    fine = Trainer(
        train_config(tmp_path / "b", 4, init_from=str(tmp_path / "a" / "last.pt")),
    )
    assert fine.step == 0
    for name, value in fine.model.state_dict().items():
        assert torch.equal(value, ckpt.model_state[name]), name
    other = train_config(
        tmp_path / "c",
        4,
        init_from=str(tmp_path / "a" / "last.pt"),
        model=tiny_config(expert_layers=3).model_dump(),
    )
    with pytest.raises(CheckpointError, match="expert_layers: 2 != 3"):
        Trainer(other)


def test_a_bad_init_from_is_named_before_the_data_is_read(tmp_path):
    """Decoding a camera dataset takes minutes: a missing or mismatched init_from must not
    wait for it. The dataset here does not exist either, and init_from is what is named."""
    missing_data = {"kind": "lerobot", "root": str(tmp_path / "no_dataset")}
    config = train_config(
        tmp_path / "a", 3, init_from=str(tmp_path / "nope.pt"), dataset=missing_data
    )
    with pytest.raises(CheckpointError, match=r"init_from: .*nope\.pt"):
        Trainer(config)
