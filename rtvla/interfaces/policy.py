"""Policy backends: a local model run in an executor, or a remote server."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

from pydantic import BaseModel

from rtvla.core.types import PolicyReply, PolicyRequest
from rtvla.interfaces.base import Plugin
from rtvla.interfaces.sampler import Sampler


@dataclass(frozen=True)
class PolicySpec:
    """What the runtime tells a backend about the robot it drives."""

    action_dim: int
    state_dim: int
    control_period: float
    cameras: tuple[str, ...] = ()


class PolicyBackend(Plugin, abc.ABC):
    """Turns a request into a chunk of H actions in robot units.

    `features` lists the request conditioning it honours (e.g. "prefix_guidance",
    "prefix_inpainting", "future_state"); a strategy that needs one the backend lacks is
    refused at start-up.
    """

    features: ClassVar[frozenset[str]] = frozenset()
    remote: ClassVar[bool] = False

    def __init__(self, params: BaseModel, spec: PolicySpec, sampler: Sampler | None) -> None:
        self.params = params
        self.spec = spec
        self.sampler = sampler

    @property
    @abc.abstractmethod
    def horizon(self) -> int: ...

    @property
    def action_period(self) -> float | None:
        """Seconds between consecutive actions of a chunk (a checkpoint knows its dataset's
        fps). None: the backend follows the robot's control period (`spec.control_period`)."""
        return None

    @property
    def required_inputs(self) -> frozenset[str]:
        """Observation inputs a request must carry: "state", "image:<camera>", "extra:<key>".
        The inference loop waits for an observation that has them all."""
        return frozenset()

    def infer(self, request: PolicyRequest) -> PolicyReply:
        """Blocking compute; the runtime calls it in an executor (or inline in virtual time)."""
        raise RuntimeError(f"{type(self).__name__} is remote: use ainfer()")

    async def ainfer(self, request: PolicyRequest) -> PolicyReply:
        """Non-blocking call for remote backends."""
        raise RuntimeError(f"{type(self).__name__} is local: use infer()")

    async def astart(self) -> None:
        """Connect (remote backends)."""

    def metadata(self) -> dict:
        return {}

    def close(self) -> None:
        """Release resources."""
