"""The schema of `rtvla eval CONFIG`: methods x conditions x trials over one base run config.

A trial's run config is the base run config, then the method's fields, then the condition's,
then the trial's seed. Every method gets the same seeds (`seed + 10000 * condition index +
trial`), so trial t of condition c has the same scene and the same latency draws for every
method: the comparison is paired. Unknown keys are errors everywhere.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rtvla.config.loading import ConfigError, load_raw, validate
from rtvla.config.models import RunConfig

SEED_STRIDE = 10000  # seeds of condition c: seed + c * SEED_STRIDE + trial


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PluginSpec(Strict):
    name: str
    params: dict[str, Any] = Field(default_factory=dict)


class ModelLatencySpec(Strict):
    """Modelled model latency in virtual time (`clock.model_latency` of the run config)."""

    kind: Literal["fixed", "normal", "measured"] = "normal"
    ms: float = Field(61.6, ge=0)
    std_ms: float = Field(0.0, ge=0)
    min_ms: float = Field(0.0, ge=0)
    factor: float = Field(1.0, gt=0)


class MethodSpec(Strict):
    """One method: a strategy with its sampler, checkpoint, rates and model latency."""

    label: str
    strategy: PluginSpec
    sampler: PluginSpec | None = None
    checkpoint: str | None = Field(None, description="policy.params.checkpoint")
    rates: dict[str, float] = Field(default_factory=dict, description="merged into rates")
    model_latency: ModelLatencySpec | None = None
    nfe: int | None = Field(None, ge=1, description="for the tables (default: sampler steps)")
    set: dict[str, Any] = Field(
        default_factory=dict, description="any other run-config keys, dotted: {time_scale: 1.6}"
    )
    paper: str | None = Field(None, description="the report's row this method stands for")

    @field_validator("label")
    @classmethod
    def _label(cls, v: str) -> str:
        if not v or any(ch in v for ch in "/\\ ") or v.startswith("."):
            raise ValueError(f"label {v!r}: use letters, digits, '_', '-', '.' (a directory name)")
        return v

    @property
    def nfe_value(self) -> int | None:
        if self.nfe is not None:
            return self.nfe
        if self.sampler is None:
            return None
        if "steps" in self.sampler.params:
            return int(self.sampler.params["steps"])
        return {"two_stage": 2, "uniform2": 2}.get(self.sampler.name)


class ConditionSpec(Strict):
    """A task condition: dotted run-config keys, and a factor on every method's model latency."""

    name: str
    set: dict[str, Any] = Field(default_factory=dict)
    latency_factor: float = Field(1.0, gt=0)


class EvalConfig(Strict):
    name: str = "eval"
    run: str | dict[str, Any] = Field(description="base run config: a YAML path or a mapping")
    methods: list[MethodSpec] = Field(min_length=1)
    conditions: list[ConditionSpec] = Field(min_length=1)
    trials: int = Field(10, ge=1)
    seed: int = Field(1000, ge=0)
    baseline: str | None = Field(None, description="10-NFE method speedups refer to (first)")
    joint: str = Field("left_j3", description="the report's joint for the continuity tables")
    workers: int = Field(2, ge=1)
    backend: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    out_dir: str | None = Field(None, description="default runs/eval/<name>")
    keep_traces: bool = Field(True, description="keep every trial's trace (figures need them)")
    progress: bool = True

    @field_validator("conditions", mode="before")
    @classmethod
    def _short_conditions(cls, v: Any) -> Any:
        """A bare name is a condition of the base task: robot.params.conditions = [name]."""
        if not isinstance(v, list):
            return v
        return [
            {"name": c, "set": {"robot.params.conditions": [c]}} if isinstance(c, str) else c
            for c in v
        ]

    @model_validator(mode="after")
    def _check(self) -> EvalConfig:
        for what, names in (
            ("methods", [m.label for m in self.methods]),
            ("conditions", [c.name for c in self.conditions]),
        ):
            dupes = sorted({x for x in names if names.count(x) > 1})
            if dupes:
                raise ValueError(f"{what}: duplicate names {dupes}")
        labels = [m.label for m in self.methods]
        if self.baseline is not None and self.baseline not in labels:
            raise ValueError(f"baseline {self.baseline!r} is not a method label {labels}")
        return self

    @property
    def baseline_label(self) -> str:
        return self.baseline or self.methods[0].label

    def out_path(self) -> Path:
        return Path(self.out_dir or f"runs/eval/{self.name}")

    def method(self, label: str) -> MethodSpec:
        return next(m for m in self.methods if m.label == label)


def set_path(raw: dict[str, Any], dotted: str, value: Any) -> None:
    """raw[a][b][c] = value for 'a.b.c', creating mappings on the way."""
    parts = [p for p in dotted.split(".") if p]
    if not parts:
        raise ConfigError(f"empty key {dotted!r}")
    node = raw
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"{dotted}: {'.'.join(parts[: i + 1])} is not a mapping")
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def base_run(cfg: EvalConfig, root: Path | None = None) -> dict[str, Any]:
    if isinstance(cfg.run, dict):
        return copy.deepcopy(cfg.run)
    path = Path(cfg.run)
    if root is not None and not path.is_absolute() and not path.exists():
        path = root / path
    return load_raw(path)


def trial_seed(cfg: EvalConfig, condition_index: int, trial: int) -> int:
    return cfg.seed + condition_index * SEED_STRIDE + trial


def method_condition_raw(
    base: dict[str, Any], method: MethodSpec, condition: ConditionSpec
) -> dict[str, Any]:
    """The run config (raw mapping) of one method under one condition, seed not yet set."""
    raw = copy.deepcopy(base)
    raw["strategy"] = method.strategy.model_dump()
    if method.sampler is not None:
        raw["sampler"] = method.sampler.model_dump()
    if method.checkpoint is not None:
        set_path(raw, "policy.params.checkpoint", method.checkpoint)
    for key, value in method.rates.items():
        set_path(raw, f"rates.{key}", value)
    if method.model_latency is not None:
        set_path(raw, "clock.model_latency", method.model_latency.model_dump())
    for key, value in method.set.items():
        set_path(raw, key, value)
    for key, value in condition.set.items():
        set_path(raw, key, value)
    if condition.latency_factor != 1.0:
        lat = raw.setdefault("clock", {}).setdefault("model_latency", {})
        for key in ("ms", "std_ms", "min_ms"):
            if key in lat:
                lat[key] = float(lat[key]) * condition.latency_factor
        if lat.get("kind") == "measured":
            lat["factor"] = float(lat.get("factor", 1.0)) * condition.latency_factor
    raw["name"] = f"{method.label}-{condition.name}"
    raw["episodes"] = 1
    raw["duration_s"] = None
    set_path(raw, "status.enabled", False)
    set_path(raw, "trace.enabled", True)
    set_path(raw, "log.level", "warning")
    return raw


def trial_raw(base_mc: dict[str, Any], seed: int) -> dict[str, Any]:
    raw = copy.deepcopy(base_mc)
    raw["seed"] = seed
    return raw


def config_hash(raw: dict[str, Any], digests: dict[str, str] | None = None) -> str:
    """Identifies a trial's resolved run config and the contents of the files it names (a
    checkpoint replaced under the same path is another trial): a kept record is reused only
    if it matches. `digests` memoizes the file hashes over one plan (every trial names the
    same checkpoints)."""
    digests = {} if digests is None else digests
    files = {}
    for path in sorted(named_files(raw)):
        if path not in digests:
            digests[path] = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
        files[path] = digests[path]
    text = json.dumps([raw, files], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def named_files(value: Any) -> set[str]:
    """Every string in a config that names an existing file (relative to the working
    directory, where the trial resolves it too)."""
    if isinstance(value, dict):
        return set().union(*(named_files(v) for v in value.values()))
    if isinstance(value, list | tuple):
        return set().union(*(named_files(v) for v in value))
    if isinstance(value, str) and value and _is_file(value):
        return {value}
    return set()


def _is_file(text: str) -> bool:
    try:
        return Path(text).is_file()
    except (OSError, ValueError):  # not a path: too long, a NUL byte
        return False


def validate_all(cfg: EvalConfig, root: Path | None = None) -> dict[tuple[str, str], RunConfig]:
    """Every method under every condition validated (plugins loaded) before anything runs.

    Raises ConfigError naming the method and condition, e.g. a strategy no plugin provides.
    """
    base = base_run(cfg, root)
    out = {}
    for m in cfg.methods:
        for c in cfg.conditions:
            raw = method_condition_raw(base, m, c)
            raw["seed"] = cfg.seed
            try:
                out[(m.label, c.name)] = validate(raw)
            except ConfigError as exc:
                raise ConfigError(f"method {m.label!r}, condition {c.name!r}: {exc}") from exc
            ckpt = (raw.get("policy") or {}).get("params", {}).get("checkpoint")
            if isinstance(ckpt, str) and not Path(ckpt).is_file():
                raise ConfigError(
                    f"method {m.label!r}, condition {c.name!r}: policy.params.checkpoint: "
                    f"file not found: {ckpt} (relative to {Path.cwd()})"
                )
    return out
