"""The `remote` policy backend: against an rtvla server on each transport, against minimal
openpi-style and envelope servers written here, through a MuJoCo run, and across a server
that is killed and restarted mid-run."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from websockets.asyncio.server import serve

from rtvla.config.loading import load_config
from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.plugins.factory import build_policy
from rtvla.policies.remote import RemoteUnavailable
from rtvla.runtime.agent import Agent
from rtvla.wire.clock_offset import ClockOffset
from tests.test_serve import local_policy, packb, running, serve_config, unpackb

ROOT = Path(__file__).resolve().parent.parent
SPEC = PolicySpec(14, 14, 0.02, ())


def state_request(seed: int, plan: RequestPlan | None = None) -> PolicyRequest:
    rng = np.random.default_rng(seed)
    poses = np.concatenate([rng.uniform(0, 0.2, 3), [1, 0, 0, 0]])
    return PolicyRequest(
        seed,
        rng.normal(0, 0.3, 14),
        {},
        "transfer the cube",
        plan or RequestPlan(0, 50),
        noise_seed=9000 + seed,
        extras={"object_poses": poses},
    )


async def remote(url: str, **params):
    """Build the backend off the loop (it reads the metadata synchronously) and connect."""
    backend = await asyncio.to_thread(
        build_policy, "remote", {"url": url, **params}, "euler", {"steps": 10}, SPEC
    )
    await backend.astart()
    return backend


async def test_round_trip_on_each_transport_matches_in_process():
    config = serve_config("serve_state.yaml", shm=f"t{uuid.uuid4().hex[:8]}")
    local = local_policy(config)
    async with running(config) as server:
        assert len(server.urls) == 2
        for url in server.urls:
            backend = await remote(url)
            try:
                assert backend.horizon == 50
                assert backend.required_inputs == {"state", "extra:object_poses"}
                assert backend.action_period == pytest.approx(0.02)
                assert "prefix_inpainting" in backend.features
                for i in range(3):
                    req = state_request(i)
                    reply = await backend.ainfer(req)
                    np.testing.assert_array_equal(reply.actions, local.infer(req).actions)
                t = reply.timing
                assert t["up_s"] >= 0 and t["down_s"] >= 0 and t["model_s"] > 0
                assert t["up_s"] + t["down_s"] <= t["roundtrip_s"]
                assert abs(reply.info["clock_offset_s"]) < 0.05  # one host, one clock
            finally:
                await backend.aclose()


async def test_strategy_conditioning_reaches_the_model():
    config = serve_config("serve_state.yaml")
    local = local_policy(config)
    prefix = np.tile(np.linspace(-0.2, 0.2, 14), (50, 1))
    valid = np.arange(50) < 12
    plan = RequestPlan(
        delay=4,
        horizon=20,
        prefix=np.where(valid[:, None], prefix, np.nan),
        prefix_valid=valid,
        extra={"sampler_hooks": "prefix_inpaint"},
    )
    async with running(config) as server:
        backend = await remote(server.ws.url)
        try:
            conditioned = await backend.ainfer(state_request(5, plan))
            plain = await backend.ainfer(state_request(5))
        finally:
            await backend.aclose()
    want = local.infer(state_request(5, plan)).actions
    np.testing.assert_allclose(conditioned.actions, want, atol=1e-6)
    assert not np.allclose(conditioned.actions, plain.actions, atol=1e-3)
    model = conditioned.info["model_actions"]  # model space, for prefix-based strategies
    assert model.shape == (50, 14) and model.dtype == np.float32


async def test_rtvla_client_against_minimal_openpi_and_envelope_servers():
    seen: list[dict] = []

    def actions_for(obs: dict) -> np.ndarray:
        return np.tile(np.asarray(obs["state"], np.float64) * 2.0 + 1.0, (10, 1))

    async def openpi_handler(ws):  # openpi's WebsocketPolicyServer, reduced to the protocol
        await ws.send(packb({"reset_pose": [0.0] * 14}))
        async for frame in ws:
            obs = unpackb(frame)
            seen.append(obs)
            await ws.send(packb({"actions": actions_for(obs), "server_timing": {"infer_ms": 1.0}}))

    async def envelope_handler(ws):  # the report's server: the same encoding in an envelope
        await ws.send(packb({}))
        async for frame in ws:
            msg = unpackb(frame)
            seen.append(msg)
            assert msg["type"] == "infer"
            reply = {"actions": actions_for(msg["payload"]), "server_timing": {"infer_ms": 1.0}}
            out = {"type": "result", "request_id": msg["request_id"], "server_request_id": 7}
            await ws.send(packb({**out, "payload": reply}))

    req = state_request(1)
    camera = np.random.default_rng(3).integers(0, 256, (224, 224, 3), dtype=np.uint8)
    for handler, params in (
        (openpi_handler, {"framing": "openpi"}),
        (envelope_handler, {"framing": "envelope", "num_steps": 3, "state_dtype": "float64"}),
    ):
        seen.clear()
        async with serve(handler, "127.0.0.1", 0) as server:
            port = server.sockets[0].getsockname()[1]
            backend = await remote(f"ws://127.0.0.1:{port}", horizon=10, **params)
            try:
                assert backend.horizon == 10 and backend.required_inputs == {"state"}
                reply = await backend.ainfer(req)
                again = await backend.ainfer(req)
            finally:
                await backend.aclose()
            # images by request name, resized on the client when configured
            spec = PolicySpec(14, 14, 0.02, ("top",))
            resizing = await asyncio.to_thread(
                build_policy,
                "remote",
                {
                    "url": f"ws://127.0.0.1:{port}",
                    "horizon": 10,
                    "cameras": {"top": "cam_high"},
                    "image_size": 64,
                    **params,
                },
                None,
                None,
                spec,
            )
            try:
                assert resizing.required_inputs == {"state", "image:top"}
                with_image = PolicyRequest(9, req.state, {"top": camera}, "x", req.plan, 1)
                await resizing.ainfer(with_image)
            finally:
                await resizing.aclose()
        sent = seen[-1]["payload"] if params["framing"] == "envelope" else seen[-1]
        assert sent["images"]["cam_high"].shape == (3, 64, 64)
        assert sent["images"]["cam_high"].dtype == np.uint8
        np.testing.assert_allclose(
            reply.actions,
            actions_for(
                {
                    "state": req.state.astype(
                        np.float32 if params["framing"] == "openpi" else np.float64
                    )
                }
            ),
            rtol=1e-6,
        )
        np.testing.assert_array_equal(reply.actions, again.actions)
        assert reply.timing["model_s"] == pytest.approx(0.001)
        if params["framing"] == "openpi":
            obs = seen[0]
            assert "rtvla" not in obs  # a plain openpi server gets a plain observation
            assert obs["state"].dtype == np.float32 and obs["prompt"] == "transfer the cube"
        else:
            assert seen[0]["payload"]["num_steps"] == 3
            assert seen[0]["payload"]["state"].dtype == np.float64
            assert [m["request_id"] for m in seen[:2]] == [0, 1]


def test_clock_offset_from_asymmetric_exchanges():
    est = ClockOffset(samples=4)
    true_offset = 3.25  # server clock ahead of the client's
    rng = np.random.default_rng(0)
    for _ in range(4):
        up, server, down = rng.uniform(0.001, 0.02), 0.05, rng.uniform(0.001, 0.02)
        t0 = 100.0
        t1 = t0 + up + true_offset
        t2 = t1 + server
        t3 = t0 + up + server + down
        est.add(t0, t1, t2, t3)
    # the least-delayed exchange, symmetric (1 ms each way), gives the offset exactly
    est.add(0.0, 0.001 + true_offset, 0.051 + true_offset, 0.052)
    assert est.offset == pytest.approx(true_offset, abs=1e-9)
    up, down = est.split(10.0, 10.004 + true_offset, 10.054 + true_offset, 10.06)
    assert up == pytest.approx(0.004) and down == pytest.approx(0.006)


async def test_backend_reconnects_after_the_server_returns():
    config = serve_config("serve_state.yaml")
    server_cm = running(config)
    server = await server_cm.__aenter__()
    port = server.ws.port
    backend = await remote(server.ws.url, backoff_s=(0.02, 0.1))
    try:
        await backend.ainfer(state_request(0))
        await server_cm.__aexit__(None, None, None)  # the server goes away
        with pytest.raises(RemoteUnavailable):
            await backend.ainfer(state_request(1))
        with pytest.raises(RemoteUnavailable, match="unreachable"):
            await backend.ainfer(state_request(1))
        server_cm = running(config.model_copy(update={"port": port}))
        await server_cm.__aenter__()
        for _ in range(100):
            try:
                reply = await backend.ainfer(state_request(2))
                break
            except RemoteUnavailable:
                await asyncio.sleep(0.05)
        else:
            pytest.fail("no reply after the server came back")
        assert reply.actions.shape == (50, 14)
        assert len(backend.outages) == 1
    finally:
        await backend.aclose()
        await server_cm.__aexit__(None, None, None)


# --- through the agent, against `rtvla serve` in a subprocess --------------------------------


def start_server(port: int = 0) -> tuple[subprocess.Popen, int]:
    cmd = [sys.executable, "-m", "rtvla.cli.main", "serve", "configs/serve_state.yaml"]
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    deadline = time.monotonic() + 60
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        match = re.search(r"serving flow on ws://127\.0\.0\.1:(\d+)", line)
        if match:
            return proc, int(match.group(1))
        if proc.poll() is not None:
            break
    proc.kill()
    raise RuntimeError("rtvla serve did not start")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait(10)


def remote_run_config(port: int, **overrides):
    sets = [f"policy.params.url=ws://127.0.0.1:{port}", "policy.params.backoff_s=[0.05,0.3]"]
    sets += [f"{k}={v}" for k, v in overrides.items()]
    return load_config(ROOT / "configs" / "run_remote.yaml", sets)


def read(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line]


def test_mujoco_run_through_a_served_policy(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    proc, port = start_server()
    try:
        result = Agent(remote_run_config(port, duration_s=3, episodes="null"), tmp_path).run()
    finally:
        stop(proc)
    s = result.summary
    assert result.error is None and s["errors"] == 0
    assert s["chunks_received"] >= 2 and s["runner"] == "remote"
    requests = read(tmp_path / "requests.jsonl")
    assert all(r["T_up"] is not None and r["T_down"] is not None for r in requests)
    assert all(r["T_model"] > 0 for r in requests)


@pytest.mark.slow
def test_killed_server_agent_holds_reconnects_and_the_trace_is_complete(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    proc, port = start_server()
    box: dict = {}
    agent = Agent(remote_run_config(port, duration_s=14, episodes="null"), tmp_path)
    thread = threading.Thread(target=lambda: box.update(result=agent.run()))
    times: dict[str, float] = {}
    try:
        thread.start()
        time.sleep(4.0)
        stop(proc)
        times["killed"] = time.monotonic()
        time.sleep(1.0)
        proc, _ = start_server(port)
        times["restarted"] = time.monotonic()
        thread.join(60)
    finally:
        stop(proc)
    assert not thread.is_alive()
    result = box["result"]
    assert result.error is None, result.error
    events = read(tmp_path / "events.jsonl")
    outage = [e for e in events if e["event"] == "error" and "unreachable" in e.get("error", "")]
    assert outage, "the trace records the outage"
    requests = read(tmp_path / "requests.jsonl")
    first_error = min(e["t"] for e in events if e["event"] == "error")
    after = [r for r in requests if r["sent"] > max(e["t"] for e in outage)]
    assert after, "inference resumed after the restart"
    actions = read(tmp_path / "actions.jsonl")
    held = [a for a in actions if first_error < a["due"] < after[0]["received"]]
    assert held and all(a["hold"] for a in held[5:]), "the agent held during the outage"
    assert not [e for e in events if "inference_failed" in json.dumps(e)]  # rode it out
    assert [e["event"] for e in events][-1] == "stop"
    assert (tmp_path / "summary.json").is_file()
