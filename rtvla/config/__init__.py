"""Run configuration: pydantic models loaded from YAML, with `--set` overrides."""

from rtvla.config.loading import ConfigError, apply_overrides, load_config, load_raw
from rtvla.config.models import (
    ClockConfig,
    DelayEstimateConfig,
    ExecutorConfig,
    LatencyModelConfig,
    PluginRef,
    RatesConfig,
    RunConfig,
    StatusConfig,
    TraceConfig,
)

__all__ = [
    "ClockConfig",
    "ConfigError",
    "DelayEstimateConfig",
    "ExecutorConfig",
    "LatencyModelConfig",
    "PluginRef",
    "RatesConfig",
    "RunConfig",
    "StatusConfig",
    "TraceConfig",
    "apply_overrides",
    "load_config",
    "load_raw",
]
