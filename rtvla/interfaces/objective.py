"""Training objectives: a loss on a batch, given the model."""

from __future__ import annotations

import abc
from typing import Any

from pydantic import BaseModel

from rtvla.interfaces.base import Plugin


class Objective(Plugin, abc.ABC):
    def __init__(self, params: BaseModel) -> None:
        self.params = params

    @abc.abstractmethod
    def loss(self, model: Any, batch: dict[str, Any], generator: Any) -> tuple[Any, dict]:
        """Return (scalar loss tensor, metrics dict of floats)."""
