"""The contracts plugins implement. The core uses only these, never a concrete method."""

from rtvla.interfaces.base import Plugin, validate_params
from rtvla.interfaces.objective import Objective
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.interfaces.robot import EpisodeStatus, Robot, RobotContext, RobotSpec
from rtvla.interfaces.sampler import Sampler
from rtvla.interfaces.strategy import Strategy, StrategyContext

__all__ = [
    "EpisodeStatus",
    "Objective",
    "Plugin",
    "PolicyBackend",
    "PolicySpec",
    "Robot",
    "RobotContext",
    "RobotSpec",
    "Sampler",
    "Strategy",
    "StrategyContext",
    "validate_params",
]
