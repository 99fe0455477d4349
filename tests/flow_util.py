"""Helpers for the flow-policy tests: tiny model configs, checkpoints and batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rtvla.model.checkpoint import Checkpoint, git_revision, save_checkpoint
from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import FlowPolicyModel
from rtvla.training.data import WindowSampler
from rtvla.training.synthetic import generate_episodes


def tiny_config(**overrides) -> FlowModelConfig:
    base = dict(
        action_dim=4,
        state_dim=4,
        horizon=8,
        width=32,
        heads=2,
        prefix_layers=1,
        expert_layers=2,
        prompt_tokens=16,
        image_size=16,
        patch_size=8,
    )
    base.update(overrides)
    return FlowModelConfig(**base)


def random_normalizer(config: FlowModelConfig, seed: int = 0) -> Normalizer:
    rng = np.random.default_rng(seed)
    return Normalizer(
        rng.normal(0, 1, config.state_dim),
        rng.uniform(0.5, 2, config.state_dim),
        rng.normal(5, 1, config.action_dim),
        rng.uniform(0.5, 2, config.action_dim),
    )


def tiny_model(config: FlowModelConfig, seed: int = 0) -> FlowPolicyModel:
    torch.manual_seed(seed)
    model = FlowPolicyModel(config)
    # adaLN-zero starts as v = 0 whatever the input; perturb it so tests see real dependence
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    return model.eval()


def write_checkpoint(path: Path, config: FlowModelConfig, seed: int = 0) -> Path:
    model = tiny_model(config, seed)
    ckpt = Checkpoint(
        model_config=config,
        normalizer=random_normalizer(config, seed),
        model_state=model.state_dict(),
        train_config={"note": "random weights for tests"},
        git_revision=git_revision(),
        step=7,
    )
    return save_checkpoint(path, ckpt)


def tiny_batch(config: FlowModelConfig, batch_size: int = 4, seed: int = 0):
    source = generate_episodes(
        3,
        length=30,
        dim=config.action_dim,
        cameras=tuple(config.cameras),
        image_size=24,
        seed=seed,
    )
    sampler = WindowSampler(source, [0, 1, 2], config, Normalizer.from_stats(source.stats))
    return sampler.sample(batch_size, torch.Generator().manual_seed(seed))


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny models run fastest on one thread; on a shared 2-core box more threads thrash."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
