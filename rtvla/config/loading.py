"""Load YAML, apply `--set a.b=value` overrides, validate, resolve plugin parameters."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from rtvla.config.models import RunConfig
from rtvla.interfaces.base import ParamsError, format_validation_error, validate_params
from rtvla.plugins.registry import PluginError, load_plugin


class ConfigError(ValueError):
    """A config that cannot run; the message names the key path and the reason."""


def load_raw(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `key.sub=value` strings; values are parsed as YAML (numbers, bools, lists)."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key.path=value")
        key, text = item.split("=", 1)
        parts = [p for p in key.strip().split(".") if p]
        if not parts:
            raise ConfigError(f"--set {item!r}: empty key")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}: cannot parse value {text!r}: {exc}") from exc
        node = raw
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(f"--set {key}: {where} is not a mapping")
            node = child
        node[parts[-1]] = value
    return raw


PLUGIN_SECTIONS = {
    "robot": "robots",
    "policy": "policies",
    "strategy": "strategies",
    "sampler": "samplers",
}


def validate(raw: dict[str, Any]) -> RunConfig:
    try:
        config = RunConfig.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, "")) from exc
    for section, group in PLUGIN_SECTIONS.items():
        ref = getattr(config, section)
        if ref is None:
            continue
        try:
            cls = load_plugin(group, ref.name)
            params = validate_params(cls, ref.params, f"{section}.params")
        except PluginError as exc:
            raise ConfigError(f"{section}.name: {exc}") from exc
        except ParamsError as exc:
            raise ConfigError(str(exc)) from exc
        ref.params = params.model_dump(mode="json")
    return config


def load_config(path: str | Path, overrides: list[str] | None = None) -> RunConfig:
    """Load, override and validate a config; plugin params come back with defaults filled."""
    raw = apply_overrides(load_raw(path), overrides or [])
    return validate(raw)
