"""Rendered start scenes for the auxiliary head (`auxiliary.scenes`): real MuJoCo renders."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rtvla.robots.mujoco_aloha.calibration_scene import project
from rtvla.robots.mujoco_aloha.tasks import get_task
from rtvla.training.config import SceneRenderConfig, TrainConfig
from rtvla.training.data import InMemoryEpisodes
from rtvla.training.scenes import render_scenes, scene_poses
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401
from tests.test_training import small_config


def scene_model(size: int = 64, **overrides):
    base = dict(
        cameras=["top"],
        image_size=size,
        image_encoder="keypoints",
        keypoints=8,
        trunk_channels=8,
        aux_dim=7,
    )
    return tiny_config(**{**base, **overrides})


def test_each_scene_shows_its_object_where_its_pose_says():
    task = get_task("transfer_cube")
    config = SceneRenderConfig(task="transfer_cube", count=6, width=64, height=64)
    scenes = render_scenes(config, scene_model(), progress=False)
    assert scenes.images["top"].shape == (6, 3, 64, 64)
    assert scenes.images["top"].dtype == torch.uint8
    mj = task.build_model("medium_red")
    for i in range(6):
        pose = scenes.poses[i].numpy()
        np.testing.assert_allclose(pose, scene_poses(config, i, False).reshape(-1), rtol=1e-6)
        image = scenes.images["top"][i].permute(1, 2, 0).numpy().astype(float)
        row, col = np.round(project(mj, "top", pose[None, :3], 64, 64, np.zeros(mj.nq))[0])
        pixel = image[int(row), int(col)]
        table = np.median(image.reshape(-1, 3), axis=0)
        assert np.abs(pixel - table).max() > 100, (i, pixel, table)  # the cube, not the table
    # scenes cycle through the conditions in order: scene i is condition i % 3's
    red = render_scenes(
        config.model_copy(update={"conditions": ["medium_red"], "count": 3}),
        scene_model(),
        progress=False,
    )
    assert list(task.conditions)[2] == "medium_red"
    assert torch.equal(red.images["top"][2], scenes.images["top"][2])
    assert not torch.equal(red.images["top"][1], scenes.images["top"][1])  # pink there


def test_scenes_do_not_change_with_count_and_held_out_scenes_differ():
    few = SceneRenderConfig(task="insertion", count=2)
    many = few.model_copy(update={"count": 5})
    np.testing.assert_array_equal(scene_poses(few, 1, False), scene_poses(many, 1, False))
    assert not np.allclose(scene_poses(few, 1, False), scene_poses(few, 1, True))


def scene_episodes(size: int, count: int = 8) -> InMemoryEpisodes:
    """Short episodes whose top camera shows one rendered scene and records its poses."""
    config = SceneRenderConfig(task="transfer_cube", count=count, width=size, height=size, seed=99)
    scenes = render_scenes(config, scene_model(size), progress=False)
    rng = np.random.default_rng(0)
    episodes = []
    for i in range(count):
        n = 12
        image = scenes.images["top"][i].permute(1, 2, 0).numpy()
        episodes.append(
            {
                "observation.state": rng.normal(size=(n, 4)).astype(np.float32),
                "action": rng.normal(size=(n, 4)).astype(np.float32),
                "observation.images.top": np.repeat(image[None], n, 0),
                "observation.environment_state": np.repeat(scenes.poses[i].numpy()[None], n, 0),
                "task": "transfer the cube",
            }
        )
    return InMemoryEpisodes(episodes, fps=50)


def scene_train_config(out, steps: int = 200, size: int = 32, **scenes) -> TrainConfig:
    return small_config(
        out,
        "flow_matching",
        steps,
        model=scene_model(size).model_dump(),
        dataset={"kind": "generated", "val_episodes": 2},
        validation={"every": steps, "windows": 16},
        optimizer={"lr": 2e-3, "end_lr": 2e-4, "warmup_steps": 10},
        auxiliary={
            "scenes": {
                "task": "transfer_cube",
                "count": 300,
                "val_count": 32,
                "width": size,
                "height": size,
                **scenes,
            }
        },
    )


def test_training_on_rendered_scenes_learns_to_find_the_cube(tmp_path):
    trainer = Trainer(scene_train_config(tmp_path), source=scene_episodes(32))
    before = trainer.validate()["val_scene_position_error"]
    result = trainer.run()
    after = result.history[-1]["val_scene_position_error"]
    # held-out scenes: the head found the cube in the pixels (8 demonstration scenes alone
    # cannot teach a position over the whole spawn area)
    assert after < 0.6 * before, (before, after)
    lines = (tmp_path / "metrics.jsonl").read_text()
    assert "scene_aux_loss" in lines


@pytest.mark.parametrize(
    ("auxiliary", "message"),
    [
        ({"features": ["observation.state"], "scenes": {"task": "transfer_cube"}}, "supplies"),
        ({"scenes": {"task": "transfer_cube", "count": 0}}, "count"),
    ],
)
def test_bad_scene_configs_are_named(tmp_path, auxiliary, message):
    with pytest.raises(ValueError, match=message):
        small_config(tmp_path, model=scene_model(32).model_dump(), auxiliary=auxiliary, steps=10)


@pytest.mark.parametrize(
    ("scenes", "model", "message"),
    [
        ({"task": "no_such_task"}, {}, "no_such_task"),
        ({"task": "transfer_cube", "conditions": ["blue"]}, {}, "blue"),
        ({"task": "insertion"}, {}, "aux_dim is 7"),
    ],
)
def test_bad_scene_tasks_are_named_before_rendering(scenes, model, message):
    with pytest.raises(ValueError, match=message):
        render_scenes(SceneRenderConfig(**scenes), scene_model(32, **model), progress=False)


def test_scene_pretraining_finds_the_cube_before_step_0(tmp_path):
    fresh = Trainer(scene_train_config(tmp_path / "fresh"), source=scene_episodes(32))
    untrained = fresh.validate_scenes()
    config = scene_train_config(tmp_path / "pre", pretrain_steps=300)
    config.optimizer.lr = 1e-3  # the pretraining's constant rate (2e-3 overshoots here)
    trainer = Trainer(config, source=scene_episodes(32))
    assert trainer.step == 0
    record = json.loads((tmp_path / "pre" / "metrics.jsonl").read_text().splitlines()[0])
    assert record["pretrain_scene_steps"] == 300
    assert record["pretrain_val_scene_position_error"] == pytest.approx(trainer.validate_scenes())
    assert trainer.validate_scenes() < 0.6 * untrained, (untrained, trainer.validate_scenes())
    # only the image stems and the head moved: the action expert is the fresh model's
    for (name, a), (_, b) in zip(
        fresh.model.named_parameters(), trainer.model.named_parameters(), strict=True
    ):
        if name.startswith("expert."):
            assert torch.equal(a, b), name
