"""Entry-point plugin discovery for strategies, samplers, objectives, robots and policies."""

from rtvla.plugins.registry import (
    GROUPS,
    PluginError,
    PluginInfo,
    discover,
    load_plugin,
)

__all__ = ["GROUPS", "PluginError", "PluginInfo", "discover", "load_plugin"]
