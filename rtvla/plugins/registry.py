"""Find plugins through setuptools entry points; a broken one never stops the others."""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points

GROUPS: dict[str, str] = {
    "strategies": "rtvla.strategies",
    "samplers": "rtvla.samplers",
    "objectives": "rtvla.objectives",
    "robots": "rtvla.robots",
    "policies": "rtvla.policies",
    "sampler_hooks": "rtvla.sampler_hooks",
}


class PluginError(LookupError):
    """A plugin that is missing or failed to load, with what is available instead."""


@dataclass(frozen=True)
class PluginInfo:
    group: str
    name: str
    value: str
    dist: str | None
    error: str | None

    def to_json(self) -> dict:
        return {"name": self.name, "value": self.value, "dist": self.dist, "error": self.error}


def _group_name(group: str) -> str:
    return GROUPS.get(group, group)


def _entry_points(group: str) -> list[EntryPoint]:
    eps = entry_points(group=_group_name(group))
    unique: dict[str, EntryPoint] = {}
    for ep in eps:
        unique.setdefault(ep.name, ep)
    return sorted(unique.values(), key=lambda ep: ep.name)


def _load(ep: EntryPoint) -> object:
    return ep.load()


def discover(group: str) -> list[PluginInfo]:
    """List every plugin of a group, importing each to report the ones that fail."""
    infos = []
    for ep in _entry_points(group):
        error = None
        try:
            _load(ep)
        except Exception as exc:  # a broken third-party plugin must not stop discovery
            error = f"{type(exc).__name__}: {exc}"
        dist = ep.dist.name if ep.dist is not None else None
        infos.append(PluginInfo(_group_name(group), ep.name, ep.value, dist, error))
    return infos


def available(group: str) -> list[str]:
    return [ep.name for ep in _entry_points(group)]


def load_plugin(group: str, name: str) -> type:
    """Load one plugin class by name; a missing or broken one fails with the names available."""
    eps = {ep.name: ep for ep in _entry_points(group)}
    if name not in eps:
        names = ", ".join(sorted(eps)) or "none"
        raise PluginError(f"no {_group_name(group)} plugin named {name!r}; available: {names}")
    try:
        return _load(eps[name])
    except Exception as exc:
        raise PluginError(
            f"{_group_name(group)} plugin {name!r} ({eps[name].value}) failed to load: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
