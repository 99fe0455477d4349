"""Generated smooth trajectories: a small dataset for tests and quick training runs.

Joints move in pairs around circles; the prompt sets the direction ("clockwise" or
"counterclockwise") and the radius and phase come from a seed, so the next actions follow
from the state and prompt, as in a demonstration. With cameras on, each frame shows a bright
dot whose position is the first joint pair, so an image-conditioned model can see the state;
with `record_dot` the dot's position is also recorded as `observation.environment_state` (like
the simulator's object pose: an auxiliary training target, not an input).
"""

from __future__ import annotations

import math

import numpy as np

from rtvla.training.data import InMemoryEpisodes

PROMPTS = ("rotate clockwise", "rotate counterclockwise")


def _dot_image(a: float, b: float, size: int) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    cx = (0.5 + 0.35 * a) * (size - 1)
    cy = (0.5 + 0.35 * b) * (size - 1)
    blob = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * (size / 10) ** 2))
    img = np.zeros((size, size, 3), dtype=np.float32)
    img[..., 0] = 40 + 200 * blob
    img[..., 1] = 40 + 120 * blob
    img[..., 2] = 60
    return img.clip(0, 255).astype(np.uint8)


def generate_episodes(
    num_episodes: int,
    length: int = 150,
    dim: int = 14,
    fps: float = 50.0,
    frequency_hz: float = 0.5,
    cameras: tuple[str, ...] = (),
    image_size: int = 32,
    seed: int = 0,
    record_dot: bool = False,
) -> InMemoryEpisodes:
    if num_episodes < 1 or length < 2:
        raise ValueError("need at least one episode of at least two frames")
    rng = np.random.default_rng(seed)
    episodes = []
    n_pairs = dim // 2
    for e in range(num_episodes):
        prompt = PROMPTS[e % len(PROMPTS)]
        direction = 1.0 if prompt == PROMPTS[1] else -1.0
        radius = rng.uniform(0.3, 0.9, n_pairs)
        phase0 = rng.uniform(0, 2 * math.pi, n_pairs)
        ticks = np.arange(length + 1) / fps
        angle = phase0[None] + direction * 2 * math.pi * frequency_hz * ticks[:, None]
        traj = np.zeros((length + 1, dim))
        traj[:, 0 : 2 * n_pairs : 2] = radius * np.sin(angle)
        traj[:, 1 : 2 * n_pairs : 2] = radius * np.cos(angle)
        if dim % 2:
            traj[:, -1] = 0.5 + 0.4 * np.sin(angle[:, 0])
        state = traj[:-1] + rng.normal(0, 0.002, (length, dim))
        episode = {
            "observation.state": state.astype(np.float32),
            "action": traj[1:].astype(np.float32),
            "timestamp": (np.arange(length) / fps).astype(np.float32),
            "task": prompt,
        }
        if record_dot:
            episode["observation.environment_state"] = traj[:-1, 0:2].astype(np.float32)
        for cam in cameras:
            episode[f"observation.images.{cam}"] = np.stack(
                [_dot_image(traj[k, 0], traj[k, 1], image_size) for k in range(length)]
            )
        episodes.append(episode)
    return InMemoryEpisodes(episodes, fps)
