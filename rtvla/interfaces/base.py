"""What every plugin shares: a pydantic `Params` model validated with the config's key path."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError


class NoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ParamsError(ValueError):
    """Bad plugin parameters; the message names every offending key path."""


class Plugin:
    """Base of all plugins. Subclasses set `Params` to a pydantic model (extra keys forbidden)."""

    Params: ClassVar[type[BaseModel]] = NoParams


def format_validation_error(exc: ValidationError, prefix: str) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in (prefix, *err["loc"]) if p != "")
        lines.append(f"{loc}: {err['msg']}")
    return "; ".join(lines)


def validate_params(cls: type, raw: dict[str, Any] | None, path: str) -> BaseModel:
    """Validate `raw` against `cls.Params`, failing with messages like `strategy.params.x: ...`."""
    params_model: type[BaseModel] = getattr(cls, "Params", NoParams)
    try:
        return params_model.model_validate(raw or {})
    except ValidationError as exc:
        raise ParamsError(format_validation_error(exc, path)) from exc
