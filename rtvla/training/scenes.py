"""Rendered start scenes for the auxiliary head (`auxiliary.scenes`).

A demonstration shows each initial object placement once, and after its first frames the
arms head for the object, so the auxiliary head can read the pose off the arms and the
image pathway never has to find the object itself (`benchmarks/camera_aux_localization.py`:
8 cm error at frame 0, about what guessing the spawn area's middle gives). Rendering
thousands of start scenes, placed as the robot's `reset` places them, costs about a minute
and supplies exactly the examples only pixels can answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from rtvla.model.config import FlowModelConfig
from rtvla.model.prefix import prepare_images
from rtvla.training.config import SceneRenderConfig
from rtvla.training.data import AuxStats


@dataclass
class RenderedScenes:
    """Scene images at the model's camera sizes and their object poses (the layout of
    `observation.environment_state`: per object x, y, z, qw, qx, qy, qz)."""

    images: dict[str, torch.Tensor]  # camera -> (N, 3, size, size) uint8
    poses: torch.Tensor  # (N, objects * 7) float32

    def __len__(self) -> int:
        return len(self.poses)

    def take(self, index: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        return {cam: v[index] for cam, v in self.images.items()}, self.poses[index]


def scene_poses(config: SceneRenderConfig, index: int, held_out: bool) -> np.ndarray:
    """Scene `index`'s object poses: its own random stream (held-out scenes another), so a
    scene does not change when `count` does."""
    from rtvla.robots.mujoco_aloha.tasks import get_task

    rng = np.random.default_rng([config.seed, int(held_out), index])
    return get_task(config.task).sample_poses(rng)


def render_scenes(
    config: SceneRenderConfig,
    model: FlowModelConfig,
    held_out: bool = False,
    progress: bool = True,
) -> RenderedScenes:
    """Render `config.count` (or `val_count`) start scenes with every camera of `model`,
    cycling through the conditions, resized as training and inference resize frames."""
    from rtvla.robots.mujoco_aloha.renderer import FrameRenderer
    from rtvla.robots.mujoco_aloha.sim import SimCore
    from rtvla.robots.mujoco_aloha.tasks import get_task

    task = get_task(config.task)
    conditions = config.conditions or list(task.conditions)
    for name in conditions:
        task.condition(name)  # unknown names fail here, naming the choices
    if len(task.objects) * 7 != model.aux_dim:  # aux_dim > 0 implies cameras and keypoints
        raise ValueError(
            f"task {config.task!r} scenes have {len(task.objects)} object poses "
            f"({len(task.objects) * 7} values), model.aux_dim is {model.aux_dim}"
        )
    count = config.val_count if held_out else config.count
    frames: dict[str, list[np.ndarray | None]] = {cam: [None] * count for cam in model.cameras}
    poses = [scene_poses(config, i, held_out) for i in range(count)]
    bar = tqdm(total=count, desc=f"rendering {config.task} scenes", disable=not progress)
    for c, name in enumerate(conditions):
        mjmodel = task.build_model(name)
        core = SimCore(mjmodel, task)
        renderer = FrameRenderer(mjmodel, config.width, config.height)
        try:
            for i in range(c, count, len(conditions)):
                core.reset(0.0, poses[i])
                for cam in model.cameras:
                    frames[cam][i] = renderer.render(core.data.qpos, cam)
                bar.update(1)
        finally:
            renderer.close()
    bar.close()
    images = {}
    for cam in list(frames):
        stacked = torch.as_tensor(np.stack(frames.pop(cam)))
        size = model.camera_size(cam)
        images[cam] = torch.cat(
            [prepare_images(stacked[j : j + 256], size) for j in range(0, count, 256)]
        )
    flat = torch.as_tensor(np.stack([p.reshape(-1) for p in poses]), dtype=torch.float32)
    return RenderedScenes(images, flat)


def scene_position_error(prediction: torch.Tensor, poses: torch.Tensor, stats: AuxStats) -> float:
    """Median over scenes and objects of the predicted position's distance (metres)."""
    pred = prediction * stats.std + stats.mean
    n = poses.shape[1] // 7
    dist = (pred.view(-1, n, 7)[..., :3] - poses.view(-1, n, 7)[..., :3]).norm(dim=-1)
    return float(dist.median())
