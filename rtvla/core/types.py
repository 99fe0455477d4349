"""Records that flow through the agent; each is also a trace line."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Observation:
    """One snapshot of the robot, with the times a driver reports.

    `stamp` is the time the observation represents as the driver reports it (the time chunks
    are aligned to). `sensor_stamps` holds the reported stamp of each sensor, `true_times` the
    true acquisition time of each sensor (simulation only, for analysis, never for control).
    """

    stamp: float
    state: np.ndarray
    images: dict[str, np.ndarray] = field(default_factory=dict)
    prompt: str = ""
    sensor_stamps: dict[str, float] = field(default_factory=dict)
    true_times: dict[str, float] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    seq: int = -1
    received: float = float("nan")


@dataclass(frozen=True)
class Contribution:
    """One chunk's share in a buffered action: which chunk, which index, with what weight."""

    chunk_id: int
    index: int
    weight: float

    def to_json(self) -> dict:
        return {"chunk": self.chunk_id, "index": self.index, "weight": self.weight}


@dataclass(frozen=True)
class BufferedAction:
    """An action waiting in the buffer for its tick, with where it came from."""

    tick: int
    value: np.ndarray
    provenance: tuple[Contribution, ...]


@dataclass(frozen=True)
class RequestPlan:
    """What a strategy asks of the policy for one request.

    `prefix` holds Y (H, D): the previous plan's actions at the new chunk's ticks, in robot
    units, with `prefix_valid` marking the indices that hold one. `delay` is the estimated
    inference delay d in ticks, `horizon` the execution horizon s. `future_state` replaces the
    measured state (VLASH). `extra` carries strategy-specific fields to the backend.
    """

    delay: int
    horizon: int
    prefix: np.ndarray | None = None
    prefix_valid: np.ndarray | None = None
    future_state: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    # The tick the chunk's action 0 is for; None: k0. A strategy that conditions on a future
    # state (VLASH: the command for k0 + d - 1) says its chunk starts later (k0 + d).
    start_tick: int | None = None


@dataclass(frozen=True)
class PolicyRequest:
    """Everything a policy backend needs for one call; picklable for subprocess executors."""

    request_id: int
    state: np.ndarray
    images: dict[str, np.ndarray]
    prompt: str
    plan: RequestPlan
    noise_seed: int
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # Observation.extras
    # Seconds from the observation's stamp to the due time of the chunk's first tick k0:
    # action i is due at stamp + start_offset_s + i * action_period.
    start_offset_s: float = 0.0


@dataclass(frozen=True)
class PolicyReply:
    """A chunk of actions in robot units (H, D) and the backend's timing in seconds."""

    actions: np.ndarray
    timing: dict[str, float] = field(default_factory=dict)
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Chunk:
    """A predicted chunk placed on the tick axis.

    `actions` (M, D) is the chunk on the publish grid: index j is the policy's prediction for
    tick `start_tick + j`. `start_tick` is k0 (`obs_tick`, the first tick after the
    observation's stamp) unless the plan said otherwise (`RequestPlan.start_tick`). When the
    policy's action period differs from the publish period, the core resampled the policy's H
    actions (`model_actions`) onto that grid; otherwise both are the same array.
    `ready_tick` is the first tick that was neither due nor published when the chunk arrived
    (a tick due exactly at the arrival time still counts as not yet due);
    `delay` = ready_tick - k0, the realized inference delay d. Where each action was actually
    placed is what the strategy's staged writes say (the chunk trace records it), not
    something derived here.
    """

    chunk_id: int
    request_id: int
    obs_seq: int
    obs_stamp: float
    start_tick: int
    ready_tick: int
    actions: np.ndarray
    plan: RequestPlan
    model_actions: np.ndarray | None = None
    action_period: float | None = None
    publish_period: float | None = None
    obs_tick: int | None = None  # k0; None: the same as start_tick

    @property
    def k0(self) -> int:
        return self.start_tick if self.obs_tick is None else self.obs_tick

    @property
    def delay(self) -> int:
        return self.ready_tick - self.k0

    @property
    def horizon(self) -> int:
        """Length on the publish grid (M)."""
        return int(self.actions.shape[0])

    @property
    def end_tick(self) -> int:
        """The first tick after the chunk's last prediction."""
        return self.start_tick + self.horizon

    def predicted_tick(self, index: int) -> int:
        """The tick grid index `index` was predicted for (not necessarily where it was placed)."""
        return self.start_tick + index

    def prediction_for(self, tick: int) -> np.ndarray | None:
        """This chunk's prediction for `tick`, or None outside its span."""
        j = tick - self.start_tick
        return self.actions[j] if 0 <= j < self.horizon else None


@dataclass(frozen=True)
class PublishedAction:
    """One command sent to the robot, with its timing and provenance."""

    tick: int
    due: float
    published: float
    value: np.ndarray
    provenance: tuple[Contribution, ...]
    hold: bool
    # Why the safety envelope changed the command ("position", "velocity", "acceleration",
    # "non_finite"); provenance then names what was asked for, `value` is what was sent.
    clipped: tuple[str, ...] = ()

    @property
    def lateness(self) -> float:
        return self.published - self.due
