"""Build plugins from config references (the only place plugin classes are instantiated)."""

from __future__ import annotations

from rtvla.interfaces.base import validate_params
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.interfaces.robot import Robot, RobotContext
from rtvla.interfaces.sampler import Sampler
from rtvla.interfaces.strategy import Strategy, StrategyContext
from rtvla.plugins.registry import load_plugin


def build_sampler(name: str | None, params: dict | None) -> Sampler | None:
    if name is None:
        return None
    cls = load_plugin("samplers", name)
    return cls(validate_params(cls, params, "sampler.params"))


def build_policy(
    name: str,
    params: dict,
    sampler_name: str | None,
    sampler_params: dict | None,
    spec: PolicySpec,
) -> PolicyBackend:
    cls = load_plugin("policies", name)
    sampler = build_sampler(sampler_name, sampler_params)
    return cls(validate_params(cls, params, "policy.params"), spec, sampler)


def build_robot(name: str, params: dict, ctx: RobotContext) -> Robot:
    cls = load_plugin("robots", name)
    return cls(validate_params(cls, params, "robot.params"), ctx)


def build_strategy(name: str, params: dict, ctx: StrategyContext) -> Strategy:
    cls = load_plugin("strategies", name)
    return cls(validate_params(cls, params, "strategy.params"), ctx)
