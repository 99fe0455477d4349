"""The `remote` policy backend: a policy served elsewhere, over openpi's websocket protocol
(an rtvla server or any openpi server) or the same-host shared-memory transport (shm://).

At construction it reads the server's metadata (horizon, action dim, features, required
inputs, action period), so the runtime's start-up checks see the served model. Each call
sends the observation in openpi's layout (state, images by request name, prompt) with rtvla's
conditioning under the `rtvla` key when the server is an rtvla server (prefix, delay,
execution horizon, future state, sampler, noise seed). T_up and T_down come from the
client/server timestamps with an NTP-style clock-offset estimate. When the server goes away a
call fails at once ("remote unavailable"; the inference loop records it in the trace and the
strategy holds) while a background task reconnects with backoff; the next call after the
server returns goes through, without restarting the agent.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import time
from typing import Any, Literal

import numpy as np
import structlog
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.types import PolicyReply, PolicyRequest
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.interfaces.sampler import Sampler
from rtvla.plugins.registry import available, load_plugin
from rtvla.wire import codec, protocol
from rtvla.wire.clock_offset import ClockOffset
from rtvla.wire.protocol import RTVLA_KEY
from rtvla.wire.transport import Transport, make_transport

log = structlog.get_logger("rtvla.policies.remote")


class RemoteParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    url: str = Field("ws://127.0.0.1:8000", description="ws://host:port or shm://name")
    framing: Literal["openpi", "envelope"] = "openpi"
    api_key: str | None = None
    cameras: dict[str, str] = Field(
        default_factory=dict, description="robot camera -> request name (default: same name)"
    )
    extras: dict[str, str] = Field(
        default_factory=dict,
        description="Observation.extras key -> request key (default: the server's)",
    )
    image_size: int | None = Field(None, ge=8, description="resize images on the client")
    image_layout: Literal["chw", "hwc"] = "chw"
    state_dtype: Literal["float32", "float64"] = "float32"
    num_steps: int | None = Field(None, ge=1, description="envelope framing: NFE per request")
    horizon: int | None = Field(None, ge=1, description="H for a server that does not say it")
    action_period: float | None = Field(None, gt=0)
    connect_timeout_s: float = Field(10.0, gt=0)
    request_timeout_s: float = Field(10.0, gt=0)
    backoff_s: tuple[float, float] = (0.05, 1.0)
    offset_samples: int = Field(8, ge=1)


class RemoteUnavailable(ConnectionError):
    """The server cannot be reached right now; the backend is reconnecting."""


def _sampler_ref(sampler: Sampler | None) -> dict | None:
    """The sampler as {name, params} for the server (its entry-point name)."""
    if sampler is None:
        return None
    for name in available("samplers"):
        with contextlib.suppress(Exception):
            if load_plugin("samplers", name) is type(sampler):
                return {"name": name, "params": sampler.params.model_dump(mode="json")}
    raise ValueError(f"sampler {type(sampler).__name__} is not an installed rtvla.samplers plugin")


def _sendable(extra: dict) -> dict:
    """The plan's extra fields that msgpack can carry (others stay local)."""
    out = {}
    for key, value in extra.items():
        try:
            codec.packb(value)
        except (codec.WireError, TypeError, ValueError):
            continue
        out[str(key)] = value
    return out


class RemotePolicy(PolicyBackend):
    Params = RemoteParams
    remote = True

    def __init__(self, params: RemoteParams, spec: PolicySpec, sampler: Sampler | None) -> None:
        super().__init__(params, spec, sampler)
        self.sampler_ref = _sampler_ref(sampler)
        self.transport: Transport = make_transport(params.url, params.framing, params.api_key)
        self.server_metadata = self._fetch_metadata()
        self._configure(self.server_metadata)
        self.offset = ClockOffset(params.offset_samples)
        self._connected = False
        self._reconnect: asyncio.Task | None = None
        self._down_since: float | None = None
        self._attempts = 0
        self._lock: asyncio.Lock | None = None
        self.outages: list[tuple[float, float]] = []  # (start, end) wall times

    # --- metadata -----------------------------------------------------------------------

    def _fetch_metadata(self) -> dict:
        """Read the metadata frame now (in a thread with its own loop: we may be on one)."""

        async def fetch() -> dict:
            deadline = time.monotonic() + self.params.connect_timeout_s
            while True:
                try:
                    meta = await self.transport.connect()
                    await self.transport.aclose()
                    return meta
                except ConnectionError as exc:
                    if time.monotonic() >= deadline:
                        raise ConnectionError(
                            f"remote policy: no server at {self.params.url} within "
                            f"{self.params.connect_timeout_s} s ({exc})"
                        ) from exc
                    await asyncio.sleep(0.1)

        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            return pool.submit(asyncio.run, fetch()).result()

    def _configure(self, meta: dict) -> None:
        p = self.params
        if not isinstance(meta, dict):
            raise ValueError(f"{p.url}: metadata is not a map")
        ext = meta.get(RTVLA_KEY) if isinstance(meta.get(RTVLA_KEY), dict) else None
        self.rtvla_server = ext is not None
        ext = ext or {}
        horizon = ext.get("horizon", p.horizon)
        if horizon is None:
            raise ValueError(
                f"{p.url} does not report its action horizon (not an rtvla server): "
                "set policy.params.horizon"
            )
        if p.horizon is not None and horizon != p.horizon:
            raise ValueError(
                f"{p.url} serves horizon {horizon}, policy.params.horizon is {p.horizon}"
            )
        dim = ext.get("action_dim", self.spec.action_dim)
        if dim != self.spec.action_dim:
            raise ValueError(
                f"{p.url} serves action_dim {dim}, the robot's is {self.spec.action_dim}"
            )
        self._horizon = int(horizon)
        self._action_period = ext.get("action_period", p.action_period)
        self.features = frozenset(ext.get("features", ()))
        self.request_names = {cam: p.cameras.get(cam, cam) for cam in self.spec.cameras}
        self.extras_out = dict(p.extras)
        if self.rtvla_server:
            for req_key, extras_key in (ext.get("extras") or {}).items():
                self.extras_out.setdefault(extras_key, req_key)
        self._required = self._required_from(ext)

    def _required_from(self, ext: dict) -> frozenset[str]:
        needs = {"state"}
        accepted: dict[str, list[str]] = ext.get("cameras") or {}
        if not self.rtvla_server:
            return frozenset(needs | {f"image:{cam}" for cam in self.params.cameras})
        for entry in ext.get("required_inputs", []):
            kind, _, name = str(entry).partition(":")
            if kind == "image":
                names = set(accepted.get(name, [name]))
                robot = [cam for cam, req in self.request_names.items() if req in names]
                if not robot:
                    raise ValueError(
                        f"{self.params.url} needs camera {name!r} (sent as one of "
                        f"{sorted(names)}); the robot's cameras {list(self.spec.cameras)} map to "
                        f"{sorted(self.request_names.values())} (policy.params.cameras)"
                    )
                needs.add(f"image:{robot[0]}")
            elif kind == "extra":
                needs.add(f"extra:{name}")
        return frozenset(needs)

    @property
    def horizon(self) -> int:
        return self._horizon

    @property
    def action_period(self) -> float | None:
        return self._action_period

    @property
    def required_inputs(self) -> frozenset[str]:
        return self._required

    def metadata(self) -> dict:
        return {"policy": "remote", "url": self.params.url, "server": self.server_metadata}

    # --- connection -------------------------------------------------------------------------

    async def astart(self) -> None:
        self._lock = asyncio.Lock()
        deadline = time.monotonic() + self.params.connect_timeout_s
        while True:
            try:
                await self._connect()
                return
            except ConnectionError:
                if time.monotonic() >= deadline:
                    raise
                await asyncio.sleep(0.1)

    async def _connect(self) -> None:
        meta = await self.transport.connect()
        ext = meta.get(RTVLA_KEY) or {}
        if ext.get("horizon", self._horizon) != self._horizon:
            await self.transport.aclose()
            raise ValueError(f"{self.params.url} now serves horizon {ext.get('horizon')}")
        self.server_metadata = meta
        self._connected = True

    def _lost(self, why: Exception) -> None:
        self._connected = False
        self.transport.close_now()
        if self._down_since is None:
            self._down_since = time.time()
            self._attempts = 0
            log.warning("remote policy lost", url=self.params.url, error=str(why))
        if self._reconnect is None or self._reconnect.done():
            self._reconnect = asyncio.get_running_loop().create_task(self._reconnect_loop())

    async def _reconnect_loop(self) -> None:
        lo, hi = self.params.backoff_s
        delay = lo
        while not self._connected:
            await asyncio.sleep(delay)
            self._attempts += 1
            try:
                await self._connect()
            except (ConnectionError, PermissionError):
                delay = min(hi, delay * 2)
                continue
        start = self._down_since or time.time()
        self.outages.append((start, time.time()))
        self._down_since = None
        self.offset.reset()  # the new connection's path may differ
        log.info("remote policy reconnected", url=self.params.url, outage_s=time.time() - start)

    # --- one call -------------------------------------------------------------------------

    def observation(self, request: PolicyRequest) -> dict:
        """The request in openpi's observation layout (+ rtvla's conditioning key)."""
        p = self.params
        images = {}
        for cam, img in request.images.items():
            name = self.request_names.get(cam)
            if name is None:
                continue
            images[name] = self._image(np.asarray(img))
        obs: dict[str, Any] = {
            "state": np.asarray(request.state, dtype=p.state_dtype),
            "images": images,
            "prompt": request.prompt,
        }
        for key, value in request.extras.items():
            if key in self.extras_out:
                obs[self.extras_out[key]] = np.asarray(value, dtype=np.float32)
        if p.framing == "envelope" and p.num_steps is not None:
            obs["num_steps"] = p.num_steps
        if self.rtvla_server:
            plan = request.plan
            ext: dict[str, Any] = {
                "noise_seed": int(request.noise_seed),
                "sent": time.time(),
                "plan": {
                    "delay": int(plan.delay),
                    "horizon": int(plan.horizon),
                    "prefix": plan.prefix,
                    "prefix_valid": plan.prefix_valid,
                    "future_state": plan.future_state,
                    "extra": _sendable(plan.extra or {}),
                },
            }
            if self.sampler_ref is not None:
                ext["sampler"] = self.sampler_ref
            obs[RTVLA_KEY] = ext
        return obs

    def _image(self, img: np.ndarray) -> np.ndarray:
        """The image in the configured layout and size; no copy when it already is."""
        p = self.params
        if img.dtype != np.uint8:
            raise ValueError(f"images must be uint8, got {img.dtype}")
        chw = img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3
        size = img.shape[1:] if chw else img.shape[:2]
        if p.image_size is not None and tuple(size) != (p.image_size, p.image_size):
            hwc = img.transpose(1, 2, 0) if chw else img
            x = torch.from_numpy(np.ascontiguousarray(hwc)).permute(2, 0, 1)[None].float()
            x = F.interpolate(x, size=(p.image_size,) * 2, mode="bilinear", antialias=True)
            img, chw = x[0].round().clamp(0, 255).to(torch.uint8).numpy(), True
        if chw != (p.image_layout == "chw"):
            img = img.transpose(1, 2, 0) if chw else img.transpose(2, 0, 1)
        return np.ascontiguousarray(img)

    async def ainfer(self, request: PolicyRequest) -> PolicyReply:
        if self._lock is None:
            await self.astart()
        if not self._connected:
            down = time.time() - (self._down_since or time.time())
            raise RemoteUnavailable(
                f"{self.params.url} unreachable for {down:.2f} s "
                f"(reconnect attempt {self._attempts}); holding"
            )
        assert self._lock is not None
        async with self._lock:
            pre_start = time.perf_counter()
            obs = self.observation(request)
            pre_s = time.perf_counter() - pre_start
            t0 = time.time()
            try:
                async with asyncio.timeout(self.params.request_timeout_s):
                    reply = await self.transport.request(obs)
            except (ConnectionError, TimeoutError) as exc:
                self._lost(exc)
                raise RemoteUnavailable(f"{self.params.url}: {exc or 'timed out'}") from exc
            t3 = time.time()
        return self._reply(reply, t0, t3, pre_s)

    def _reply(self, reply: dict, t0: float, t3: float, pre_s: float) -> PolicyReply:
        actions = np.asarray(reply.get("actions"), dtype=np.float64)
        if actions.shape != (self._horizon, self.spec.action_dim):
            raise protocol.RemoteError(
                f"{self.params.url} sent actions of shape {actions.shape}, expected "
                f"({self._horizon}, {self.spec.action_dim})"
            )
        server = reply.get("server_timing") or {}
        ext = reply.get(RTVLA_KEY) or {}
        infer_s = float(server.get("infer_ms", 0.0)) / 1e3
        timing = {"pre_s": pre_s, "model_s": infer_s, "roundtrip_s": t3 - t0}
        info: dict[str, Any] = {
            "server_timing": server,
            "policy_timing": reply.get("policy_timing"),
        }
        t1, t2 = ext.get("received"), ext.get("sent")
        if isinstance(t1, float) and isinstance(t2, float):
            self.offset.add(t0, t1, t2, t3)
            up, down = self.offset.split(t0, t1, t2, t3)
            ms = ext.get("timing_ms") or {}
            timing.update(
                up_s=up,
                down_s=down,
                server_s=t2 - t1,
                queue_s=float(ms.get("queue", 0.0)) / 1e3,
            )
            info.update(
                clock_offset_s=self.offset.offset,
                server_request_id=ext.get("server_request_id"),
                nfe=ext.get("nfe"),
                batch_size=ext.get("batch_size"),
                server_timing_ms=ms,
            )
            if ext.get("model_actions") is not None:
                info["model_actions"] = np.asarray(ext["model_actions"])
        return PolicyReply(actions=actions, timing=timing, info=info)

    async def aclose(self) -> None:
        if self._reconnect is not None:
            self._reconnect.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reconnect
        self._connected = False
        await self.transport.aclose()

    def close(self) -> None:
        if self._reconnect is not None:
            self._reconnect.cancel()
        self._connected = False
        self.transport.close_now()
