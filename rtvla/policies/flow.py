"""The `flow` policy backend: a trained FlowPolicyModel run locally with any sampler.

Per call: normalize the state (or the plan's future state), tokenize the prompt, resize the
images, encode the prefix ONCE, then let the configured sampler integrate from seeded noise,
calling `velocity(x, t, s)` once per NFE; strategy hooks (plan.extra["sampler_hooks"], see
`rtvla.flow.context`) get the prefix Y converted to normalized space. Actions come back
denormalized, in robot units.

The model's state input is the checkpoint's `dataset.state_features` concatenated: the robot
state (`observation.state`, or the plan's future state) and, for a policy trained on
privileged object poses, `observation.environment_state` from `Observation.extras`.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
import structlog
import torch
from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.types import PolicyReply, PolicyRequest, RequestPlan
from rtvla.flow.context import HookContext, TokenConditioning
from rtvla.flow.integrate import SamplerHooks
from rtvla.interfaces.base import validate_params
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.interfaces.sampler import Sampler
from rtvla.model.checkpoint import load_checkpoint
from rtvla.model.policy import PrefixCache, PrefixInputs
from rtvla.model.prefix import prepare_images
from rtvla.model.tokenizer import ByteTokenizer
from rtvla.plugins.factory import build_sampler
from rtvla.plugins.registry import PluginError, discover, load_plugin

log = structlog.get_logger("rtvla.policies.flow")

HOOKS_GROUP = "sampler_hooks"

STATE_FEATURE = "observation.state"
# Dataset features a state input may include besides the robot state, and the
# `Observation.extras` key each one is read from at run time (as `rtvla collect` records them).
EXTRAS_OF_FEATURE = {"observation.environment_state": "object_poses"}


class FlowParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    checkpoint: str = Field(description="path to a checkpoint written by `rtvla train`")
    device: str = "cpu"
    torch_threads: int | None = Field(None, ge=1, description="torch.set_num_threads (None: keep)")
    horizon: int | None = Field(None, ge=1, description="expected H; a different one is an error")


def installed_hooks() -> dict[str, type]:
    """Every loadable `rtvla.sampler_hooks` plugin by name (broken ones are logged, skipped)."""
    found = {}
    for info in discover(HOOKS_GROUP):
        if info.error:
            log.warning("sampler hooks plugin failed to load", name=info.name, error=info.error)
            continue
        found[info.name] = load_plugin(HOOKS_GROUP, info.name)
    return found


def _image_hwc(name: str, image: Any) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:  # openpi sends CHW
        img = img.transpose(1, 2, 0)
    if img.ndim != 3 or img.shape[-1] != 3:
        raise ValueError(f"image {name!r} must be (H, W, 3) uint8, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"image {name!r} must be uint8, got {img.dtype}")
    return img


class FlowPolicy(PolicyBackend):
    Params = FlowParams
    features: ClassVar[frozenset[str]] = frozenset({"future_state"})

    def __init__(self, params: FlowParams, spec: PolicySpec, sampler: Sampler | None) -> None:
        if sampler is None:
            sampler = build_sampler("euler", {"steps": 10})
        super().__init__(params, spec, sampler)
        if params.torch_threads:
            torch.set_num_threads(params.torch_threads)
        self.device = torch.device(params.device)
        ckpt = load_checkpoint(params.checkpoint)
        c = ckpt.model_config
        problems = []
        if c.action_dim != spec.action_dim:
            problems.append(f"action_dim {c.action_dim} != robot's {spec.action_dim}")
        self.state_features = ckpt.state_features
        unknown = [
            f for f in self.state_features if f != STATE_FEATURE and f not in EXTRAS_OF_FEATURE
        ]
        if unknown:
            problems.append(
                f"state features {unknown} cannot be built at run time "
                f"(known: {[STATE_FEATURE, *EXTRAS_OF_FEATURE]})"
            )
        if self.state_features == [STATE_FEATURE] and c.state_dim != spec.state_dim:
            problems.append(f"state_dim {c.state_dim} != robot's {spec.state_dim}")
        missing_cams = [cam for cam in c.cameras if cam not in spec.cameras]
        if missing_cams:
            problems.append(
                f"cameras {missing_cams} not provided by the robot {list(spec.cameras)}"
            )
        if params.horizon is not None and params.horizon != c.horizon:
            problems.append(f"horizon {c.horizon} != expected {params.horizon}")
        if problems:
            raise ValueError(f"checkpoint {params.checkpoint} does not fit: " + "; ".join(problems))
        self.checkpoint = ckpt
        self.config = c
        self.normalizer = ckpt.normalizer
        # frozen: inference never needs weight gradients, so a hook that differentiates the
        # velocity w.r.t. x (RTC's VJP, under torch.enable_grad) builds no weight graph
        self.model = ckpt.build_model(self.device).requires_grad_(False)
        self.tokenizer = ByteTokenizer(c.prompt_tokens)
        self.hooks = installed_hooks()
        self.features = type(self).features | {
            getattr(cls, "feature", name) for name, cls in self.hooks.items()
        }
        self.calls = 0

    @property
    def horizon(self) -> int:
        return self.config.horizon

    @property
    def action_period(self) -> float:
        """1 / the training data's fps: a chunk's actions are that far apart in time."""
        train = self.checkpoint.train_config or {}
        fps = train.get("data_fps") or (train.get("dataset") or {}).get("fps") or 50.0
        return 1.0 / float(fps)

    @property
    def required_inputs(self) -> frozenset[str]:
        needs = {"state"} | {f"image:{cam}" for cam in self.config.cameras}
        needs |= {
            f"extra:{EXTRAS_OF_FEATURE[f]}" for f in self.state_features if f in EXTRAS_OF_FEATURE
        }
        return frozenset(needs)

    # --- conversion ----------------------------------------------------------------------

    def prefix_inputs(self, state: np.ndarray, images: dict, prompt: str) -> PrefixInputs:
        c = self.config
        state = np.asarray(state, dtype=np.float32).reshape(-1)
        if state.shape[0] != c.state_dim:
            raise ValueError(f"state has {state.shape[0]} values, the model takes {c.state_dim}")
        ids, mask = self.tokenizer.encode(prompt or "")
        tensors = {}
        for cam in c.cameras:
            if cam not in images:
                raise ValueError(f"request lacks camera {cam!r} (has {sorted(images)})")
            img = torch.from_numpy(_image_hwc(cam, images[cam]).copy())[None]
            tensors[cam] = prepare_images(img, c.camera_size(cam)).to(self.device)
        return PrefixInputs(
            state=self.normalizer.state(torch.from_numpy(state)[None]).to(self.device),
            prompt_ids=torch.from_numpy(ids)[None].to(self.device),
            prompt_mask=torch.from_numpy(mask)[None].to(self.device),
            images=tensors,
        )

    def model_state(self, state: np.ndarray, extras: dict) -> np.ndarray:
        """The model's state input: the checkpoint's state features, concatenated."""
        parts = []
        for feature in self.state_features:
            if feature == STATE_FEATURE:
                parts.append(np.asarray(state, dtype=np.float32).reshape(-1))
                continue
            key = EXTRAS_OF_FEATURE[feature]
            if key not in extras:
                raise ValueError(
                    f"the checkpoint's state input includes {feature}, read from the robot's "
                    f"extras[{key!r}], which this observation lacks (has {sorted(extras)}); "
                    f"a mujoco_aloha robot needs privileged: true"
                )
            parts.append(np.asarray(extras[key], dtype=np.float32).reshape(-1))
        return np.concatenate(parts)

    def prefix_actions(self, plan: RequestPlan) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Y (robot units, (H, D)) -> (1, H, D) normalized, and its validity mask (H,)."""
        if plan.prefix is None:
            return None, None
        h, d = self.config.horizon, self.config.action_dim
        y = np.asarray(plan.prefix, dtype=np.float32)
        if y.shape != (h, d):
            raise ValueError(f"plan.prefix must be ({h}, {d}), got {y.shape}")
        valid = (
            np.ones(h, dtype=bool)
            if plan.prefix_valid is None
            else np.asarray(plan.prefix_valid, dtype=bool).reshape(-1)
        )
        if valid.shape != (h,):
            raise ValueError(f"plan.prefix_valid must be ({h},), got {valid.shape}")
        y = np.where(valid[:, None], y, 0.0).astype(np.float32)  # NaNs past the valid part
        prefix = self.normalizer.action(torch.from_numpy(y)[None]).to(self.device)
        return prefix, torch.from_numpy(valid)

    def build_hooks(self, plan: RequestPlan, ctx: HookContext) -> SamplerHooks | None:
        spec = plan.extra.get("sampler_hooks") if plan.extra else None
        if spec is None:
            return None
        if isinstance(spec, str):
            name, raw = spec, {}
        elif isinstance(spec, dict) and "name" in spec:
            name, raw = spec["name"], spec.get("params") or {}
        else:
            raise ValueError(
                f"plan.extra['sampler_hooks'] must be a name or {{name, params}}: {spec!r}"
            )
        if name not in self.hooks:
            raise PluginError(
                f"no rtvla.sampler_hooks plugin named {name!r}; "
                f"available: {sorted(self.hooks) or 'none'}"
            )
        cls = self.hooks[name]
        return cls(validate_params(cls, raw, "sampler_hooks.params"), ctx)

    # --- inference -----------------------------------------------------------------------

    def encode(self, request: PolicyRequest) -> PrefixCache:
        state = (
            request.plan.future_state if request.plan.future_state is not None else request.state
        )
        state = self.model_state(state, request.extras)
        return self.model.encode(self.prefix_inputs(state, request.images, request.prompt))

    @torch.no_grad()
    def infer(self, request: PolicyRequest) -> PolicyReply:
        """One chunk. Sampling runs under no_grad; a hook that needs d velocity / d x
        wraps its call in `torch.enable_grad()` with x.requires_grad_() (see
        `rtvla_methods.samplers.rtc`); the velocity function here is differentiable."""
        start = time.perf_counter()
        c = self.config
        plan = request.plan
        cache = self.encode(request)
        cond_done = time.perf_counter()
        prefix, valid = self.prefix_actions(plan)
        conditioning = TokenConditioning(c.horizon)
        ctx = HookContext(
            prefix=prefix,
            prefix_valid=valid,
            delay=int(plan.delay),
            horizon=int(plan.horizon),
            clip=self.sampler.clip,
            conditioning=conditioning,
            extra=dict(plan.extra or {}),
        )
        hooks = self.build_hooks(plan, ctx)
        nfe = 0

        def velocity(x: torch.Tensor, t: float, s: float) -> torch.Tensor:
            nonlocal nfe
            nfe += 1
            ch = conditioning.channel
            return self.model.velocity(
                cache,
                x,
                conditioning.times(t, x),
                conditioning.times(s, x),
                None if ch is None else ch.to(x),
            )

        gen = torch.Generator().manual_seed(int(request.noise_seed))
        x1 = torch.randn((1, c.horizon, c.action_dim), generator=gen).to(self.device)
        x0 = self.sampler.sample(velocity, x1, hooks)
        actions = self.normalizer.unaction(x0)[0].cpu().numpy().astype(np.float64)
        self.calls += 1
        end = time.perf_counter()
        return PolicyReply(
            actions=actions,
            timing={"model_s": end - start, "pre_s": 0.0, "cond_s": cond_done - start},
            info={"nfe": nfe},
        )

    def metadata(self) -> dict:
        return {
            "policy": "flow",
            "horizon": self.horizon,
            "action_dim": self.config.action_dim,
            "cameras": list(self.config.cameras),
            "sampler": self.sampler.describe(),
            "git_revision": self.checkpoint.git_revision,
            "step": self.checkpoint.step,
        }
