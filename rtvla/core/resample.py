"""Resampling a chunk from the policy's action period onto the publish grid.

Action i of a chunk is due at time(k0) + i * action_period and holds for one action period;
publish tick k0 + j is due at time(k0) + j * publish_period. So grid index j reads the chunk
at u = j * publish / action (in action indices), and a chunk of H actions spans
H * action_period seconds on any grid (past the last action, its value holds). Changing the
publish rate then never changes the motion's speed; a deliberate speed-up is an explicit
`time_scale` (action_period / time_scale).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

METHODS = ("linear", "spline")
GRIPPER_RULES = ("hold", "nearest", "linear")


def grid_positions(horizon: int, action_period: float, publish_period: float) -> np.ndarray:
    """u_j (action-index units) of every publish tick the chunk spans: j * h / a < H."""
    if action_period <= 0 or publish_period <= 0:
        raise ValueError("periods must be positive")
    ratio = publish_period / action_period
    count = math.ceil(horizon / ratio - 1e-9)
    return np.arange(count) * ratio


def _linear(actions: np.ndarray, u: np.ndarray) -> np.ndarray:
    lo = np.clip(np.floor(u + 1e-9).astype(int), 0, len(actions) - 1)
    hi = np.minimum(lo + 1, len(actions) - 1)
    f = np.clip(u - lo, 0.0, 1.0)[:, None]
    return (1.0 - f) * actions[lo] + f * actions[hi]


def _catmull_rom(actions: np.ndarray, u: np.ndarray) -> np.ndarray:
    """A C1 cubic through every sample (Catmull-Rom tangents, one-sided at the ends)."""
    n = len(actions)
    if n < 3:
        return _linear(actions, u)
    tangents = np.empty_like(actions)
    tangents[1:-1] = 0.5 * (actions[2:] - actions[:-2])
    tangents[0] = actions[1] - actions[0]
    tangents[-1] = actions[-1] - actions[-2]
    lo = np.clip(np.floor(u + 1e-9).astype(int), 0, n - 2)
    f = np.clip(u - lo, 0.0, 1.0)[:, None]
    f2, f3 = f * f, f * f * f
    h00, h10, h01, h11 = 2 * f3 - 3 * f2 + 1, f3 - 2 * f2 + f, -2 * f3 + 3 * f2, f3 - f2
    return h00 * actions[lo] + h10 * tangents[lo] + h01 * actions[lo + 1] + h11 * tangents[lo + 1]


def resample(
    actions: np.ndarray,
    action_period: float,
    publish_period: float,
    method: str = "linear",
    gripper_dims: Sequence[int] = (),
    gripper_rule: str = "hold",
) -> tuple[np.ndarray, np.ndarray]:
    """The chunk on the publish grid, and each grid index's position u in action indices.

    With equal periods this is the identity (exactly the same values). Grippers are commands,
    not trajectories: by default they hold the last action's value until the next one is due.
    """
    if method not in METHODS:
        raise ValueError(f"resample method {method!r}: expected one of {METHODS}")
    if gripper_rule not in GRIPPER_RULES:
        raise ValueError(f"gripper rule {gripper_rule!r}: expected one of {GRIPPER_RULES}")
    actions = np.asarray(actions, dtype=np.float64)
    u = grid_positions(len(actions), action_period, publish_period)
    if len(u) == len(actions) and np.allclose(u, np.arange(len(u))):
        return actions.copy(), u
    at = np.minimum(u, len(actions) - 1)  # past the last action its value holds
    out = _linear(actions, at) if method == "linear" else _catmull_rom(actions, at)
    dims = list(gripper_dims)
    if dims and gripper_rule != "linear":
        nearest = gripper_rule == "nearest"
        idx = np.rint(at) if nearest else np.floor(at + 1e-9)
        idx = np.clip(idx.astype(int), 0, len(actions) - 1)
        out[:, dims] = actions[idx][:, dims]
    return out, u
