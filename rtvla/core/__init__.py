"""The bottom layer: records, the tick grid and the action buffer. Imports nothing of rtvla."""

from rtvla.core.buffer import ActionBuffer, StaleTickError
from rtvla.core.ticks import TickGrid
from rtvla.core.types import (
    BufferedAction,
    Chunk,
    Contribution,
    Observation,
    PolicyReply,
    PolicyRequest,
    PublishedAction,
    RequestPlan,
)

__all__ = [
    "ActionBuffer",
    "BufferedAction",
    "Chunk",
    "Contribution",
    "Observation",
    "PolicyReply",
    "PolicyRequest",
    "PublishedAction",
    "RequestPlan",
    "StaleTickError",
    "TickGrid",
]
