"""The `flow` backend: one prefix encoding per call, robot units, hooks, non-blocking."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest
import torch
from pydantic import BaseModel, ConfigDict

from rtvla.config.loading import validate
from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.flow.integrate import SamplerHooks
from rtvla.interfaces.policy import PolicySpec
from rtvla.plugins.factory import build_policy, build_sampler
from rtvla.plugins.registry import PluginError
from rtvla.runtime.agent import Agent
from rtvla.runtime.executor import ThreadRunner
from tests.flow_util import one_torch_thread, tiny_config, write_checkpoint  # noqa: F401
from tests.helpers import BASE, merge, trace

CAMS = ("top", "left_wrist")


@pytest.fixture
def ckpt(tmp_path):
    return write_checkpoint(tmp_path / "m.pt", tiny_config(cameras=list(CAMS)))


def spec():
    return PolicySpec(action_dim=4, state_dim=4, control_period=0.02, cameras=CAMS)


def request(plan=None, seed=11, state=None, rid=0):
    rng = np.random.default_rng(rid)
    return PolicyRequest(
        request_id=rid,
        state=np.array([0.1, -0.2, 0.3, 0.0]) if state is None else state,
        images={c: rng.integers(0, 255, (30, 40, 3), dtype=np.uint8) for c in CAMS},
        prompt="rotate clockwise",
        plan=plan or RequestPlan(delay=0, horizon=8),
        noise_seed=seed,
    )


SAMPLERS = [
    ("euler", {"steps": 1}, 1),
    ("euler", {"steps": 2}, 2),
    ("euler", {"steps": 5}, 5),
    ("euler", {"steps": 10}, 10),
    ("uniform2", {}, 2),
    ("two_stage", {}, 2),
]


@pytest.mark.parametrize(("name", "params", "nfe"), SAMPLERS)
def test_prefix_encoded_once_per_call_whatever_the_nfe(ckpt, name, params, nfe):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, name, params, spec())
    encodes, expert_calls = [], []
    backend.model.prefix_encoder.register_forward_hook(lambda *a: encodes.append(1))
    backend.model.expert.register_forward_hook(lambda *a: expert_calls.append(1))
    for i in range(3):
        reply = backend.infer(request(rid=i))
        assert reply.actions.shape == (8, 4)
        assert reply.info["nfe"] == nfe
    assert len(encodes) == 3
    assert len(expert_calls) == 3 * nfe


def test_actions_come_back_in_robot_units(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "two_stage", {}, spec())
    req = request()
    reply = backend.infer(req)
    # the same pipeline by hand, in normalized space, then denormalized
    model, norm = backend.model, backend.normalizer
    with torch.no_grad():
        cache = model.encode(backend.prefix_inputs(req.state, req.images, req.prompt))
        x1 = torch.randn((1, 8, 4), generator=torch.Generator().manual_seed(req.noise_seed))
        x0 = build_sampler("two_stage", {}).sample(
            lambda x, t, s: model.velocity(cache, x, t, s), x1
        )
    np.testing.assert_allclose(reply.actions, norm.unaction(x0)[0].numpy(), atol=1e-5)
    # the normalizer's action mean is about 5: robot units, not model space
    assert abs(reply.actions.mean() - float(norm.action_mean.mean())) < 3


def test_same_seed_same_chunk_other_seed_other_chunk(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 3}, spec())
    a = backend.infer(request(seed=1)).actions
    b = backend.infer(request(seed=1)).actions
    c = backend.infer(request(seed=2)).actions
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_future_state_replaces_the_measured_state(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 2}, spec())
    future = np.array([2.0, 1.0, -1.0, 0.5])
    with_future = backend.infer(request(RequestPlan(delay=0, horizon=8, future_state=future)))
    as_state = backend.infer(request(state=future))
    plain = backend.infer(request())
    np.testing.assert_allclose(with_future.actions, as_state.actions)
    assert not np.allclose(with_future.actions, plain.actions)


def test_prefix_inpainting_hook_keeps_the_prefix(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "two_stage", {}, spec())
    assert "prefix_inpainting" in backend.features
    y = np.linspace(-1, 1, 32).reshape(8, 4) + 5.0
    valid = np.array([True] * 6 + [False] * 2)
    y[~valid] = np.nan  # strategies leave no value past the old chunk
    plan = RequestPlan(
        delay=3, horizon=4, prefix=y, prefix_valid=valid, extra={"sampler_hooks": "prefix_inpaint"}
    )
    out = backend.infer(request(plan)).actions
    np.testing.assert_allclose(out[:3], y[:3], atol=1e-5)
    assert np.isfinite(out).all()
    free = backend.infer(request(RequestPlan(delay=3, horizon=4, prefix=y, prefix_valid=valid)))
    assert not np.allclose(free.actions[:3], y[:3], atol=1e-3)


def test_prefix_tokens_are_marked_clean_for_the_network(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 2}, spec())
    seen = []
    original = backend.model.velocity

    def spy(cache, x, t, s, channel=None):
        seen.append(torch.as_tensor(t).clone())
        return original(cache, x, t, s, channel)

    backend.model.velocity = spy
    y = np.zeros((8, 4))
    plan = RequestPlan(
        delay=2, horizon=4, prefix=y, extra={"sampler_hooks": {"name": "prefix_inpaint"}}
    )
    backend.infer(request(plan))
    assert seen[0].shape == (1, 8)
    assert torch.equal(seen[0][0], torch.tensor([0, 0, 1, 1, 1, 1, 1, 1.0]))
    assert torch.equal(seen[1][0], torch.tensor([0, 0] + [0.5] * 6))


def test_unknown_hooks_and_bad_inputs_fail_clearly(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 1}, spec())
    with pytest.raises(PluginError, match=r"no rtvla\.sampler_hooks plugin named 'rtc_nope'"):
        backend.infer(request(RequestPlan(delay=0, horizon=8, extra={"sampler_hooks": "rtc_nope"})))
    bad = request()
    del bad.images["top"]
    with pytest.raises(ValueError, match="request lacks camera 'top'"):
        backend.infer(bad)
    with pytest.raises(ValueError, match=r"plan\.prefix must be"):
        backend.infer(request(RequestPlan(delay=0, horizon=8, prefix=np.zeros((3, 4)))))


def test_openpi_style_chw_images_are_accepted(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 1}, spec())
    req = request()
    chw = PolicyRequest(
        req.request_id,
        req.state,
        {k: np.ascontiguousarray(v.transpose(2, 0, 1)) for k, v in req.images.items()},
        req.prompt,
        req.plan,
        req.noise_seed,
    )
    np.testing.assert_allclose(backend.infer(chw).actions, backend.infer(req).actions)


async def test_inference_in_the_thread_runner_never_blocks_the_event_loop(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 60}, spec())
    backend.infer(request())  # warm up
    runner = ThreadRunner(backend)
    beats: list[float] = []
    stop = asyncio.Event()

    async def heartbeat():
        while not stop.is_set():
            beats.append(time.perf_counter())
            await asyncio.sleep(0.002)

    task = asyncio.create_task(heartbeat())
    await asyncio.sleep(0.02)
    start = time.perf_counter()
    for i in range(3):
        result = await runner.infer(request(rid=i))
        assert result.reply.actions.shape == (8, 4)
    end = time.perf_counter()
    stop.set()
    await task
    runner.close()
    during = [b for b in beats if start <= b <= end]
    gaps = np.diff(during)
    # 3 calls of 60 NFE each take far longer than a heartbeat; the loop kept beating throughout
    assert end - start > 0.1
    assert len(during) > 10
    assert gaps.max() < max(0.1, 0.5 * (end - start) / 3), gaps.max()


def test_agent_runs_the_flow_policy_in_virtual_time(ckpt, tmp_path):
    write_checkpoint(tmp_path / "k.pt", tiny_config())  # state-only variant for a camera-less robot
    raw = merge(
        BASE,
        {
            "robot": {"name": "kinematic", "params": {"dof": 4}},
            "duration_s": 2.0,
        },
    )
    raw["policy"] = {"name": "flow", "params": {"checkpoint": str(tmp_path / "k.pt")}}
    raw["sampler"] = {"name": "two_stage"}
    result = Agent(validate(raw), run_dir=tmp_path / "run").run()
    assert result.stop_reason == "duration"
    s = result.summary
    assert s["errors"] == 0 and s["chunks_received"] >= 5
    chunks = trace(tmp_path / "run")["chunks"]
    assert chunks and len(chunks[0]["actions"]) == 8


class GuideParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    weight: float = 5.0


class GuideTowardPrefix(SamplerHooks):
    """An RTC-shaped hook (methods.md): one vector-Jacobian product of the denoised estimate
    per step, pulling the chunk's first positions toward Y."""

    feature = "prefix_guidance"
    Params = GuideParams

    def __init__(self, params: GuideParams, ctx) -> None:
        self.weight = params.weight
        self.y = ctx.prefix
        self.w = torch.zeros(ctx.chunk_length)
        self.w[: ctx.delay] = 1.0

    def velocity(self, x, step, velocity):
        with torch.enable_grad():
            xg = x.detach().requires_grad_(True)
            v = velocity(xg, step.t, step.s)
            x0_hat = xg - step.t * v
            e = (self.y - x0_hat) * self.w.view(1, -1, 1)
            (g,) = torch.autograd.grad(x0_hat, xg, e)
        return v.detach() - self.weight * g


def test_hooks_can_take_vector_jacobian_products_through_the_model(ckpt):
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 10}, spec())
    backend.hooks["guide"] = GuideTowardPrefix  # as an rtvla.sampler_hooks entry point would
    y = np.full((8, 4), 5.0) + np.linspace(-1, 1, 8)[:, None]
    guided = RequestPlan(delay=4, horizon=4, prefix=y, extra={"sampler_hooks": "guide"})
    free = RequestPlan(delay=4, horizon=4, prefix=y)
    err_guided = np.abs(backend.infer(request(guided)).actions[:4] - y[:4]).mean()
    err_free = np.abs(backend.infer(request(free)).actions[:4] - y[:4]).mean()
    assert err_guided < 0.5 * err_free


def test_thread_runner_leaves_a_cpu_to_the_loop_unless_told_otherwise(ckpt):
    import os

    import torch

    before = torch.get_num_threads()
    backend = build_policy("flow", {"checkpoint": str(ckpt)}, "euler", {"steps": 2}, spec())
    try:
        ThreadRunner(backend).close()
        assert torch.get_num_threads() == max(1, len(os.sched_getaffinity(0)) - 1)
        ThreadRunner(backend, torch_threads=3).close()
        assert torch.get_num_threads() == 3
        torch.set_num_threads(2)
        ThreadRunner(backend, backend_chose=True).close()  # the backend's own setting stands
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
