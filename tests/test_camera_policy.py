"""The image pathway of the camera policy: keypoints, random shift, the auxiliary head."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.model.config import FlowModelConfig
from rtvla.model.policy import FlowPolicyModel, PrefixInputs
from rtvla.model.prefix import SpatialSoftmax
from rtvla.policies.flow import FlowParams, FlowPolicy
from rtvla.training.augment import random_shift
from rtvla.training.config import TrainConfig
from rtvla.training.data import WindowSampler
from rtvla.training.synthetic import generate_episodes
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401
from tests.test_training import small_config


def keypoint_config(**overrides) -> FlowModelConfig:
    base = dict(
        cameras=["top", "wrist"],
        camera_sizes={"top": 32, "wrist": 16},
        image_encoder="keypoints",
        keypoints=4,
        trunk_channels=8,
    )
    base.update(overrides)
    return tiny_config(**base)


def test_spatial_softmax_finds_a_peak():
    maps = torch.full((1, 2, 9, 13), -50.0)
    maps[0, 0, 2, 10] = 50.0  # row 2 of 9, column 10 of 13
    maps[0, 1, 8, 0] = 50.0  # the bottom-left corner
    points = SpatialSoftmax()(maps)[0]
    torch.testing.assert_close(points[0], torch.tensor([-1 + 2 * 10 / 12, -1 + 2 * 2 / 8]))
    torch.testing.assert_close(points[1], torch.tensor([-1.0, 1.0]))


def test_random_shift_moves_each_image_within_the_pad():
    img = torch.zeros(6, 3, 20, 20, dtype=torch.uint8)
    img[:, :, 10, 10] = 255  # one bright pixel, away from the edges
    gen = torch.Generator().manual_seed(0)
    out = random_shift(img, 0.1, gen)  # pad 2
    assert out.shape == img.shape and out.dtype == torch.uint8
    moved = []
    for k in range(6):
        rows, cols = torch.nonzero(out[k, 0] == 255, as_tuple=True)
        assert len(rows) == 1, "the pixel survives the shift whole"
        dr, dc = int(rows[0]) - 10, int(cols[0]) - 10
        assert abs(dr) <= 2 and abs(dc) <= 2
        assert int((out[k] > 0).sum()) == 3  # nothing else appears
        moved.append((dr, dc))
    assert len(set(moved)) > 1, "each image draws its own offset"
    again = random_shift(img, 0.1, torch.Generator().manual_seed(0))
    assert torch.equal(out, again)
    assert random_shift(img, 0.0, gen) is img


def test_random_shift_repeats_edge_pixels():
    img = torch.arange(16, dtype=torch.uint8).view(1, 1, 4, 4).repeat(4, 3, 1, 1) * 10
    out = random_shift(img, 0.25, torch.Generator().manual_seed(3))  # pad 1
    for k in range(4):  # every output pixel is some input pixel of a clamped index
        values = set(out[k, 0].flatten().tolist())
        assert values <= set(img[0, 0].flatten().tolist())


def test_keypoint_model_sizes_and_tokens():
    config = keypoint_config(aux_dim=3)
    model = FlowPolicyModel(config).train()
    inputs = PrefixInputs(
        torch.zeros(2, 4),
        torch.zeros(2, 16, dtype=torch.long),
        torch.ones(2, 16, dtype=torch.bool),
        {
            "top": torch.zeros(2, 3, 32, 32, dtype=torch.uint8),
            "wrist": torch.zeros(2, 3, 16, 16, dtype=torch.uint8),
        },
    )
    cache = model.encode(inputs)
    assert cache.tokens.shape[1] == 2 * 4 + 16 + 1  # keypoint tokens, prompt, state
    assert cache.aux is not None and cache.aux.shape == (2, 3)
    model.eval()
    assert model.encode(inputs).aux is None  # the head does not run at inference


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"camera_sizes": {"side": 16}}, "not in cameras"),
        ({"image_encoder": "patches", "camera_sizes": {"top": 32, "wrist": 16}}, "one size"),
        ({"image_encoder": "patches", "cameras": [], "camera_sizes": {}, "aux_dim": 2}, "aux_dim"),
        ({"aux_token": True}, "aux_token needs"),
    ],
)
def test_bad_image_configs_are_named(overrides, message):
    with pytest.raises(ValueError, match=message):
        keypoint_config(**overrides)


def camera_train_config(out, steps=120, **extra) -> TrainConfig:
    """test_training's small run with a keypoint camera model, augmentation and the head."""
    settings = {
        "dataset": {
            "kind": "generated",
            "generated": {"episodes": 8, "length": 40, "image_size": 32},
            "val_episodes": 2,
        },
        "model": keypoint_config(
            cameras=["top"], camera_sizes={}, image_size=32, aux_dim=2
        ).model_dump(),
        "validation": {"every": 60, "windows": 64},
        "augment": {"random_shift": 0.06},
        "auxiliary": {"features": ["observation.environment_state"], "weight": 1.0},
        "checkpoint_every": 60,
    }
    return small_config(out, "flow_matching", steps, **{**settings, **extra})


def dot_episodes():
    return generate_episodes(8, 40, dim=4, cameras=("top",), image_size=32, record_dot=True)


def test_short_training_lowers_the_flow_and_the_auxiliary_loss(tmp_path):
    trainer = Trainer(camera_train_config(tmp_path), source=dot_episodes())
    before = trainer.validate()
    result = trainer.run()
    after = result.history[-1]
    assert after["val_loss"] < 0.7 * before["val_loss"], (before, after)
    assert after["val_aux_mse"] < 0.5 * before["val_aux_mse"], (before, after)
    assert after["val_aux_mae"] < before["val_aux_mae"]


def test_auxiliary_config_must_match_the_head(tmp_path):
    with pytest.raises(ValueError, match="aux_dim"):
        camera_train_config(tmp_path, auxiliary=None)
    with pytest.raises(ValueError, match="also model inputs"):
        camera_train_config(
            tmp_path,
            dataset={
                "kind": "generated",
                "state_features": ["observation.state", "observation.environment_state"],
            },
        )
    config = camera_train_config(tmp_path, auxiliary={"features": ["action"]})
    with pytest.raises(ValueError, match="aux_dim is 2"):
        Trainer(config, source=dot_episodes())  # the action has 4 values


@pytest.mark.parametrize("aux_token", [False, True])
def test_the_pose_is_not_an_input(tmp_path, aux_token):
    """A trained keypoint model with the auxiliary head gives the same actions whatever the
    object pose in the request's extras says: the head never runs at inference, or with
    `aux_token` runs on the images only."""
    model = camera_train_config(tmp_path).model.model_copy(update={"aux_token": aux_token})
    config = camera_train_config(tmp_path, steps=2, model=model.model_dump())
    trainer = Trainer(config, source=dot_episodes())
    trainer.run()
    spec = PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=("top",))
    policy = FlowPolicy(FlowParams(checkpoint=str(tmp_path / "model.pt")), spec, None)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)

    def infer(extras):
        request = PolicyRequest(
            request_id=1,
            state=np.zeros(4),
            images={"top": image},
            prompt="rotate clockwise",
            plan=RequestPlan(delay=0, horizon=8),
            noise_seed=5,
            extras=extras,
        )
        return policy.infer(request).actions

    real = infer({"object_poses": np.array([[0.1, 0.5, 0.05, 1, 0, 0, 0]])})
    zeroed = infer({"object_poses": np.zeros((1, 7))})
    np.testing.assert_array_equal(real, zeroed)
    assert "object_poses" not in " ".join(policy.required_inputs)


def test_episode_start_target_is_the_first_frame_on_every_frame():
    source = dot_episodes()
    config = keypoint_config(cameras=["top"], camera_sizes={}, image_size=32, aux_dim=2)
    args = (source, [0, 1], config, None, ["observation.state"], ["observation.environment_state"])
    per_frame = WindowSampler(*args)
    at_start = WindowSampler(*args, aux_target="episode_start")
    first = [source.episode(i)["observation.environment_state"][0] for i in (0, 1)]
    np.testing.assert_allclose(at_start.raw_aux[:40].numpy(), np.repeat(first[0][None], 40, 0))
    np.testing.assert_allclose(at_start.raw_aux[40:].numpy(), np.repeat(first[1][None], 40, 0))
    assert not torch.equal(per_frame.raw_aux, at_start.raw_aux)  # the dot moves
    with pytest.raises(ValueError, match="aux_target"):
        WindowSampler(*args, aux_target="last")


def test_trainer_passes_the_auxiliary_target_on(tmp_path):
    aux = {"features": ["observation.environment_state"], "target": "episode_start"}
    trainer = Trainer(camera_train_config(tmp_path, steps=2, auxiliary=aux), source=dot_episodes())
    assert trainer.train_data.aux_target == "episode_start"
    first = dot_episodes().episode(0)["observation.environment_state"][0]
    np.testing.assert_allclose(trainer.train_data.raw_aux[0].numpy(), first)
    trainer.run()
    assert "val_aux_mse" in trainer.validate()


def test_aux_token_gives_the_policy_the_image_estimate_without_training_the_head():
    config = keypoint_config(aux_dim=3, aux_token=True)
    model = FlowPolicyModel(config).train()
    images = {
        "top": torch.randint(0, 255, (2, 3, 32, 32), dtype=torch.uint8),
        "wrist": torch.randint(0, 255, (2, 3, 16, 16), dtype=torch.uint8),
    }
    inputs = PrefixInputs(
        torch.zeros(2, 4),
        torch.zeros(2, 16, dtype=torch.long),
        torch.ones(2, 16, dtype=torch.bool),
        images,
    )
    cache = model.encode(inputs)
    assert cache.tokens.shape[1] == 2 * 4 + 1 + 16 + 1  # keypoints, the estimate, prompt, state
    assert cache.aux is not None
    # the action loss reaches the token's projection but not the head (gradient stopped)
    model.velocity(cache, torch.randn(2, 8, 4), 0.5, 0.5).square().sum().backward()
    head = model.prefix_encoder.aux_head
    assert all(p.grad is None or not p.grad.any() for p in head.parameters())
    assert any(
        p.grad is not None and p.grad.any() for p in model.prefix_encoder.aux_proj.parameters()
    )
    model.eval()
    assert model.encode(inputs).aux is None  # no prediction handed out at inference
    assert model.encode(inputs).tokens.shape[1] == 2 * 4 + 1 + 16 + 1  # but the token is there
