"""VLASH's offset augmentation: longer windows from the data loader, the state replaced by
the commanded action for the right tick, shifted targets masked past the episode end."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rtvla_methods.objectives.vlash import offset_batch

from rtvla.interfaces.base import validate_params
from rtvla.model.normalize import Normalizer
from rtvla.plugins.registry import load_plugin
from rtvla.training.config import TrainConfig
from rtvla.training.data import InMemoryEpisodes, WindowSampler, state_stats
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401

FEATURES = ["observation.state", "observation.environment_state"]


def episode(n: int, base: float) -> dict:
    """Action k = base + k (+ joint/10); the state lags it; env state is per tick too."""
    k = np.arange(n, dtype=np.float32)[:, None]
    action = base + k + np.arange(4, dtype=np.float32)[None] / 10
    return {
        "observation.state": action - 0.5,
        "observation.environment_state": np.concatenate([-k, 2 * k], 1) + base,
        "action": action,
        "timestamp": k[:, 0] / 50,
        "task": "t",
    }


@pytest.fixture
def data():
    config = tiny_config(state_dim=6)
    source = InMemoryEpisodes([episode(20, 0.0), episode(12, 100.0)], fps=50)
    norm = Normalizer.from_stats(state_stats(source.stats, FEATURES))
    sampler = WindowSampler(source, [0, 1], config, norm, FEATURES)
    sampler.future_ticks = 4
    return source, sampler, norm


def raw_state(norm: Normalizer, state: torch.Tensor) -> np.ndarray:
    return (state * norm.state_std + norm.state_mean).numpy()


def test_windows_are_longer_and_states_hold_the_commanded_action(data):
    source, sampler, norm = data
    frames = torch.tensor([3, 20 + 9])  # episode 0 tick 3; episode 1 tick 9 (3 ticks left)
    batch = sampler.batch(frames)
    f = batch.future
    assert f.actions.shape == (2, 8 + 4, 4) and f.states.shape == (2, 4, 6)
    assert f.mask[0].all() and f.mask[1].tolist() == [True] * 3 + [False] * 9
    acts = norm.unaction(f.actions).numpy()
    np.testing.assert_allclose(acts[0, :, 0], 3 + np.arange(12), atol=1e-4)
    torch.testing.assert_close(f.actions[:, :8], batch.actions)
    for j in range(4):
        s0 = raw_state(norm, f.states[0, j])
        np.testing.assert_allclose(s0[:4], source.episode(0)["action"][3 + j], atol=1e-4)
        np.testing.assert_allclose(s0[4:], [-3, 6], atol=1e-4)  # env state stays at tick t
    # past the end the commanded action is the last one (those windows are masked out)
    s1 = raw_state(norm, f.states[1, 3])
    np.testing.assert_allclose(s1[:4], source.episode(1)["action"][11], atol=1e-4)


def test_offset_batch_conditions_on_the_action_for_the_right_tick(data):
    source, sampler, norm = data
    batch = sampler.batch(torch.tensor([3, 3, 5, 20 + 9]))
    out = offset_batch(batch, torch.tensor([0, 1, 4, 2]))
    ep0, ep1 = source.episode(0), source.episode(1)
    states = raw_state(norm, out.prefix.state)
    np.testing.assert_allclose(states[0], np.r_[ep0["observation.state"][3], -3, 6], atol=1e-4)
    np.testing.assert_allclose(states[1, :4], ep0["action"][3], atol=1e-4)  # a[t + o - 1]
    np.testing.assert_allclose(states[2, :4], ep0["action"][5 + 3], atol=1e-4)
    np.testing.assert_allclose(states[2, 4:], [-5, 10], atol=1e-4)
    np.testing.assert_allclose(states[3, :4], ep1["action"][10], atol=1e-4)
    acts = norm.unaction(out.actions).numpy()
    np.testing.assert_allclose(acts[0], ep0["action"][3:11], atol=1e-4)
    np.testing.assert_allclose(acts[2], ep0["action"][9:17], atol=1e-4)  # a[t+o : t+o+H]
    assert out.action_mask[3].tolist() == [True] + [False] * 7  # tick 11 is the last
    assert out.action_mask[:3].all()
    assert torch.equal(out.prefix.prompt_ids, batch.prefix.prompt_ids)


def test_objective_trains_on_offset_batches_and_asks_for_the_windows(data):
    _, sampler, _ = data
    cls = load_plugin("objectives", "vlash")
    obj = cls(validate_params(cls, {"max_offset": 4, "base": "flow_matching"}, "p"))
    assert obj.future_ticks == 4
    batch = sampler.sample(16, torch.Generator().manual_seed(0))
    gen = torch.Generator().manual_seed(1)
    offsets = torch.randint(0, 5, (16,), generator=torch.Generator().manual_seed(1))
    want = offset_batch(batch, offsets)
    seen = []

    class Net:
        def encode(self, prefix):
            seen.append(prefix.state.clone())
            return None

        def velocity(self, cache, x, t, s, channel=None):
            return torch.zeros_like(x)

    _, metrics = obj.loss(Net(), batch, gen)
    torch.testing.assert_close(seen[0], want.prefix.state)
    assert metrics["mean_offset"] == pytest.approx(float(offsets.float().mean()))
    batch.future = None
    with pytest.raises(ValueError, match="future_ticks"):
        obj.loss(Net(), batch, gen)


def test_rtvla_train_gives_vlash_its_windows(tmp_path):
    config = TrainConfig.model_validate(
        {
            "out_dir": str(tmp_path),
            "steps": 3,
            "batch_size": 4,
            "dataset": {"kind": "generated", "generated": {"episodes": 4, "length": 40}},
            "model": tiny_config().model_dump(),
            "objective": {"name": "vlash", "params": {"max_offset": 4}},
            "validation": {"every": 3, "windows": 8},
            "progress": False,
        }
    )
    trainer = Trainer(config)
    assert trainer.train_data.future_ticks == 4
    assert trainer.val_batches[0].future is None  # validation stays comparable: plain windows
    assert trainer.run().step == 3
