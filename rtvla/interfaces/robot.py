"""Robot drivers: observe, command, episodes, safe stop."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel

from rtvla.clock.base import Clock
from rtvla.core.types import Observation
from rtvla.interfaces.base import Plugin


@dataclass(frozen=True)
class RobotSpec:
    action_dim: int
    state_dim: int
    cameras: tuple[str, ...] = ()
    joint_names: tuple[str, ...] = ()
    has_tasks: bool = False
    # How `Observation.stamp` is chosen: "received" (host receipt of the state), "state" (the
    # state's reported stamp), "oldest_sensor" (the oldest input the policy sees) or
    # "corrected" (reported stamps corrected by calibrated per-sensor offsets). Traced.
    stamp_rule: str = "received"
    # (low, high) per action dimension, in action units; () means the driver states none.
    # The publisher's safety envelope clips every command to them.
    position_limits: tuple[tuple[float, float], ...] = ()


@dataclass
class RobotContext:
    clock: Clock
    seed: int
    count: Any = None  # callable(name, n=1) counting driver events into the run summary


@dataclass(frozen=True)
class EpisodeStatus:
    """Where a task episode stands; `done` ends it (success or time limit)."""

    done: bool
    success: bool
    reward: float = 0.0
    elapsed_s: float = 0.0
    info: dict = field(default_factory=dict)


class Robot(Plugin, abc.ABC):
    """A robot driver. Every method is called from the event loop; none may block it for long.

    `observe()` returns the newest observation available now, stamped with the times the
    driver would report. `command()` must return at once (a real driver queues the write).
    """

    spec: RobotSpec

    def __init__(self, params: BaseModel, ctx: RobotContext) -> None:
        self.params = params
        self.ctx = ctx

    async def start(self) -> None:
        """Connect, start background physics or I/O tasks."""

    async def reset(self, episode: int, seed: int) -> str:
        """Start an episode; returns its language prompt."""
        return ""

    @abc.abstractmethod
    async def observe(self) -> Observation: ...

    @abc.abstractmethod
    def command(self, action: np.ndarray, publish_time: float) -> None: ...

    def safe_hold_command(self) -> np.ndarray | None:
        """A command that holds the robot where it is (e.g. its current position setpoint).

        The publisher sends it for ticks before the first valid command; None (the default)
        means the driver cannot name one, and then nothing is published until a chunk arrives.
        """
        return None

    def episode_status(self) -> EpisodeStatus | None:
        """None for robots without tasks."""
        return None

    async def stop(self) -> None:
        """Bring the robot to a safe stop (hold position) and release resources."""

    def describe(self) -> dict:
        return {}
