"""The demonstrations as a pool searchable by state: the reference chunks for a frame.

Offline analyses that compare a sampler's chunks with what the demonstrations did "for the
same observation" (mode coverage, the distributional distance) need those chunks. No two
recorded frames share an observation exactly, so the rule is: in each other episode, the
frame whose state is nearest the frame's state (Euclidean, each state dimension divided by
the demonstrations' state std), and the recorded chunk there (the next H actions, the last one
repeated past the episode's end). The frame's own episode is left out: it is the one sample
the model may have seen at that very state.
"""

from __future__ import annotations

import numpy as np


def chunk_at(actions: np.ndarray, t: int, horizon: int) -> np.ndarray:
    """The recorded chunk from frame t (the last action repeated past the end)."""
    idx = np.minimum(np.arange(t, t + horizon), len(actions) - 1)
    return actions[idx]


class DemoPool:
    """Every episode's states and actions, with the scales distances are measured in."""

    def __init__(self, episodes: dict[int, tuple[np.ndarray, np.ndarray]], horizon: int) -> None:
        """`episodes[index] = (states (T, S), actions (T, D))`."""
        if not episodes:
            raise ValueError("the demonstration pool is empty")
        for index, (states, actions) in episodes.items():
            if states.ndim != 2 or actions.ndim != 2 or len(states) != len(actions):
                raise ValueError(
                    f"episode {index}: states {states.shape} and actions {actions.shape} must "
                    f"be (T, S) and (T, D) with the same T"
                )
            if len(states) == 0:
                raise ValueError(f"episode {index} has no frames")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.horizon = horizon
        self.demos = episodes
        states = np.concatenate([s for s, _ in episodes.values()])
        actions = np.concatenate([a for _, a in episodes.values()])
        self.state_scale = np.maximum(states.std(axis=0), 1e-6)
        self.action_scale = np.maximum(actions.std(axis=0), 1e-6)

    def nearest_frames(
        self, state: np.ndarray, exclude: int | None = None
    ) -> dict[int, tuple[float, int]]:
        """Per other episode: (state distance, frame index) of its frame nearest `state`."""
        out = {}
        for index, (states, _) in self.demos.items():
            if index == exclude:
                continue
            d = np.linalg.norm((states - state) / self.state_scale, axis=1)
            t = int(np.argmin(d))
            out[index] = (float(d[t]), t)
        return out

    def neighbours(self, state: np.ndarray, k: int, exclude: int | None = None) -> np.ndarray:
        """(k, H, D): the recorded chunks of the k other episodes whose nearest frame is
        nearest `state`, one chunk per episode (the demonstrations' conditional spread at
        this observation, as far as k episodes show it)."""
        near = self.nearest_frames(state, exclude)
        if len(near) < k:
            raise ValueError(
                f"{k} reference chunks asked for, the pool has {len(near)} other episodes"
            )
        best = sorted(near.items(), key=lambda item: item[1][0])[:k]
        return np.stack([chunk_at(self.demos[i][1], t, self.horizon) for i, (_, t) in best])
