"""Turn a decoded observation into a `PolicyRequest`, naming whatever is wrong with it.

Checks happen here, on the event loop, before anything is queued: a bad request is answered
with its error on its own connection and never reaches the model. The camera mapping lets one
serve config accept several layouts (openpi's ALOHA names and the report client's names).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.wire.protocol import RTVLA_KEY


class BadRequest(ValueError):
    """A request the server refuses, with what is wrong."""


@dataclass(frozen=True)
class InputSpec:
    """What the served policy reads: state size, cameras, extras, and how names map."""

    state_dim: int
    cameras: tuple[str, ...]  # the policy's camera names
    camera_map: dict[str, str]  # request name -> policy camera
    extras: dict[str, str]  # request key -> Observation.extras key
    image_layout: str = "any"  # any | chw | hwc
    horizon: int = 0
    action_dim: int = 0


@dataclass(frozen=True)
class SamplerChoice:
    """The sampler a request asks for (None: the server's own)."""

    name: str
    params: dict

    @property
    def key(self) -> str:
        return f"{self.name}:{sorted(self.params.items())!r}"


@dataclass(frozen=True)
class ParsedRequest:
    request: PolicyRequest
    sampler: SamplerChoice | None
    client_sent: float | None  # the client's wall clock when it sent the request
    conditioned: bool  # True: rtvla strategy conditioning present (not batchable)
    want_model_actions: bool


def _array(name: str, value: Any, *, dims: int | None = None) -> np.ndarray:
    if isinstance(value, list | tuple):
        try:
            value = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise BadRequest(f"{name} must be numeric: {exc}") from exc
    if not isinstance(value, np.ndarray):
        raise BadRequest(f"{name} must be an array, got {type(value).__name__}")
    if dims is not None and value.ndim != dims:
        raise BadRequest(f"{name} must have {dims} dimension(s), got shape {value.shape}")
    return value


def _finite(name: str, value: np.ndarray) -> np.ndarray:
    if value.dtype.kind not in "biuf":
        raise BadRequest(f"{name} must be numeric, got dtype {value.dtype}")
    if value.dtype.kind == "f" and not np.isfinite(value).all():
        raise BadRequest(f"{name} holds NaN or infinite values")
    return value


def _image(name: str, value: Any, layout: str) -> np.ndarray:
    img = _array(f"images[{name!r}]", value, dims=3)
    if img.dtype != np.uint8:
        raise BadRequest(f"images[{name!r}] must be uint8, got {img.dtype}")
    chw = img.shape[0] == 3 and img.shape[-1] != 3
    if layout == "chw" or (layout == "any" and chw):
        if img.shape[0] != 3:
            raise BadRequest(f"images[{name!r}] must be (3, H, W), got {img.shape}")
        return img.transpose(1, 2, 0)
    if img.shape[-1] != 3:
        raise BadRequest(f"images[{name!r}] must be (3, H, W) or (H, W, 3), got {img.shape}")
    return img


def _images(obs: dict, spec: InputSpec) -> dict[str, np.ndarray]:
    raw = obs.get("images", {})
    if not isinstance(raw, dict):
        raise BadRequest(f"images must be a map of camera -> image, got {type(raw).__name__}")
    out: dict[str, np.ndarray] = {}
    for name, value in raw.items():
        cam = spec.camera_map.get(name, name)
        if cam in spec.cameras and cam not in out:
            out[cam] = _image(str(name), value, spec.image_layout)
    missing = [cam for cam in spec.cameras if cam not in out]
    if missing:
        names = {
            cam: [k for k, v in spec.camera_map.items() if v == cam] or [cam] for cam in missing
        }
        raise BadRequest(f"request lacks camera(s) {names} (sent {sorted(map(str, raw))})")
    return out


def _plan(raw: Any, spec: InputSpec) -> tuple[RequestPlan, bool]:
    if raw is None:
        return RequestPlan(delay=0, horizon=spec.horizon), False
    if not isinstance(raw, dict):
        raise BadRequest(f"{RTVLA_KEY}.plan must be a map, got {type(raw).__name__}")
    h, d = spec.horizon, spec.action_dim
    prefix = raw.get("prefix")
    valid = raw.get("prefix_valid")
    if prefix is not None:
        prefix = _array(f"{RTVLA_KEY}.plan.prefix", prefix, dims=2)
        if prefix.shape != (h, d):
            raise BadRequest(f"{RTVLA_KEY}.plan.prefix must be ({h}, {d}), got {prefix.shape}")
        valid = (
            np.ones(h, dtype=bool)
            if valid is None
            else _array(f"{RTVLA_KEY}.plan.prefix_valid", valid, dims=1).astype(bool)
        )
        if valid.shape != (h,):
            raise BadRequest(f"{RTVLA_KEY}.plan.prefix_valid must be ({h},), got {valid.shape}")
        _finite(f"{RTVLA_KEY}.plan.prefix (valid part)", prefix[valid])
    future = raw.get("future_state")
    if future is not None:
        future = _finite(f"{RTVLA_KEY}.plan.future_state", _array("future_state", future, dims=1))
    extra = raw.get("extra") or {}
    if not isinstance(extra, dict):
        raise BadRequest(f"{RTVLA_KEY}.plan.extra must be a map")
    try:
        delay = int(raw.get("delay", 0))
        horizon = int(raw.get("horizon", h))
    except (TypeError, ValueError) as exc:
        raise BadRequest(f"{RTVLA_KEY}.plan delay/horizon must be integers: {exc}") from exc
    plan = RequestPlan(
        delay=delay,
        horizon=horizon,
        prefix=prefix,
        prefix_valid=valid if prefix is not None else None,
        future_state=future,
        extra=dict(extra),
    )
    conditioned = prefix is not None or future is not None or bool(extra.get("sampler_hooks"))
    return plan, conditioned


def _sampler(ext: dict, obs: dict) -> SamplerChoice | None:
    raw = ext.get("sampler")
    if raw is None and obs.get("num_steps") is not None:  # the report client's per-request NFE
        steps = obs["num_steps"]
        if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= 1000:
            raise BadRequest(f"num_steps must be an integer in [1, 1000], got {steps!r}")
        return SamplerChoice("euler", {"steps": steps})
    if raw is None:
        return None
    if isinstance(raw, str):
        return SamplerChoice(raw, {})
    if not isinstance(raw, dict) or not isinstance(raw.get("name"), str):
        raise BadRequest(f"{RTVLA_KEY}.sampler must be a name or {{name, params}}: {raw!r}")
    params = raw.get("params") or {}
    if not isinstance(params, dict):
        raise BadRequest(f"{RTVLA_KEY}.sampler.params must be a map")
    return SamplerChoice(raw["name"], dict(params))


def parse_observation(obs: Any, spec: InputSpec, request_id: int, seed: int) -> ParsedRequest:
    """Validate one observation; `seed` is used unless the request names its own."""
    if not isinstance(obs, dict):
        raise BadRequest(f"request must be a map of observation fields, got {type(obs).__name__}")
    if "state" not in obs:
        raise BadRequest(f"request lacks 'state' (has {sorted(map(str, obs))})")
    state = _finite("state", _array("state", obs["state"]))
    state = state.reshape(-1) if state.ndim == 2 and state.shape[0] == 1 else state
    if state.shape != (spec.state_dim,):
        raise BadRequest(f"state must have shape ({spec.state_dim},), got {state.shape}")
    prompt = obs.get("prompt", "")
    if isinstance(prompt, bytes):
        prompt = prompt.decode("utf-8", "replace")
    if not isinstance(prompt, str):
        raise BadRequest(f"prompt must be a string, got {type(prompt).__name__}")
    images = _images(obs, spec)
    extras = {}
    for key, target in spec.extras.items():
        if key not in obs:
            raise BadRequest(f"request lacks {key!r} (this policy reads it as extras[{target!r}])")
        extras[target] = _finite(key, _array(key, obs[key])).reshape(-1)
    ext = obs.get(RTVLA_KEY) or {}
    if not isinstance(ext, dict):
        raise BadRequest(f"{RTVLA_KEY} must be a map, got {type(ext).__name__}")
    plan, conditioned = _plan(ext.get("plan"), spec)
    noise_seed = ext.get("noise_seed", seed)
    if not isinstance(noise_seed, int) or isinstance(noise_seed, bool):
        raise BadRequest(f"{RTVLA_KEY}.noise_seed must be an integer, got {noise_seed!r}")
    sent = ext.get("sent")
    request = PolicyRequest(
        request_id=request_id,
        state=state.astype(np.float64),
        images=images,
        prompt=prompt,
        plan=plan,
        noise_seed=noise_seed & 0x7FFFFFFFFFFFFFFF,
        extras=extras,
    )
    return ParsedRequest(
        request=request,
        sampler=_sampler(ext, obs),
        client_sent=float(sent) if isinstance(sent, int | float) else None,
        conditioned=conditioned,
        want_model_actions=bool(ext.get("model_actions", plan.prefix is not None)),
    )
