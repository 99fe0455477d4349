"""The policy server on loopback: both framings, openpi's own client, errors, auth, batching.

The clients here are written from the protocol description alone (plain `websockets` +
msgpack with openpi's array encoding, no rtvla imports in the client code); the expected
actions come from the same checkpoint run locally with the noise seed the reply reports.
"""

from __future__ import annotations

import asyncio
import contextlib
import urllib.request
from pathlib import Path

import msgpack
import numpy as np
import pytest
import websockets
from websockets.asyncio.client import connect

from rtvla.config.loading import load_raw
from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.plugins.factory import build_policy
from rtvla.serve.app import PolicyServer
from rtvla.serve.config import ServeConfig

ROOT = Path(__file__).resolve().parent.parent
ALOHA_CAMS = ("cam_high", "cam_left_wrist", "cam_right_wrist")
REPORT_CAMS = {"top_head": "top", "hand_left": "left_wrist", "hand_right": "right_wrist"}


# --- a client from the protocol description (no rtvla imports) -----------------------------


def np_pack(obj):
    if isinstance(obj, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": obj.tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": obj.shape,
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def np_unpack(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj) -> bytes:
    return msgpack.packb(obj, default=np_pack)


def unpackb(data: bytes):
    return msgpack.unpackb(data, object_hook=np_unpack)


def aloha_obs(seed: int = 0, chw: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    shape = (3, 224, 224) if chw else (224, 224, 3)
    return {
        "state": rng.normal(0, 0.3, 14).astype(np.float32),
        "images": {c: rng.integers(0, 256, shape, dtype=np.uint8) for c in ALOHA_CAMS},
        "prompt": "pick up the cube and hand it over",
    }


def state_obs(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "state": rng.normal(0, 0.3, 14).astype(np.float32),
        "object_poses": np.concatenate([rng.uniform(0, 0.2, 3), [1, 0, 0, 0]]).astype(np.float32),
        "prompt": "transfer the cube",
    }


# --- the server under test ----------------------------------------------------------------


def serve_config(name: str, **overrides) -> ServeConfig:
    raw = load_raw(ROOT / "configs" / name)
    raw["policy"]["params"]["checkpoint"] = str(ROOT / raw["policy"]["params"]["checkpoint"])
    raw.update(port=0, **overrides)
    return ServeConfig.model_validate(raw)


@contextlib.asynccontextmanager
async def running(config: ServeConfig):
    server = PolicyServer(config)
    await server.start()
    try:
        yield server
    finally:
        await server.stop()


def local_policy(config: ServeConfig):
    """The served checkpoint, run in this process: the reference for every reply."""
    cams = tuple(dict.fromkeys(config.cameras.values()))
    spec = PolicySpec(14, 14, 0.02, cams)
    s = config.sampler
    return build_policy(config.policy.name, config.policy.params, s.name, s.params, spec)


def expected(policy, obs: dict, seed: int, camera_map: dict | None = None) -> np.ndarray:
    images = {}
    for name, img in obs.get("images", {}).items():
        cam = (camera_map or {}).get(name, name)
        images[cam] = img.transpose(1, 2, 0) if img.shape[0] == 3 else img
    extras = {"object_poses": obs["object_poses"]} if "object_poses" in obs else {}
    req = PolicyRequest(0, obs["state"], images, obs["prompt"], RequestPlan(0, 50), seed, extras)
    return policy.infer(req).actions


@pytest.fixture(scope="module")
def aloha_config():
    return serve_config("serve_aloha.yaml")


@pytest.fixture(scope="module")
def aloha_local(aloha_config):
    return local_policy(aloha_config)


# --- tests --------------------------------------------------------------------------------


@pytest.mark.parametrize("library", ["websockets", "aiohttp"])
async def test_both_framings_on_one_server(aloha_config, aloha_local, library):
    config = aloha_config.model_copy(update={"websocket_server": library})
    async with running(config) as server:
        url = server.ws.url
        async with (
            connect(url, max_size=None, compression=None) as bare,
            connect(url, max_size=None, compression=None) as env,
        ):
            meta = unpackb(await bare.recv())
            assert meta["rtvla"]["horizon"] == 50
            assert "image:top" in meta["rtvla"]["required_inputs"]
            unpackb(await env.recv())
            # openpi's bare framing, CHW images under openpi's ALOHA names
            obs = aloha_obs(1)
            await bare.send(packb(obs))
            reply = unpackb(await bare.recv())
            assert set(reply) >= {"actions", "server_timing", "policy_timing", "rtvla"}
            assert reply["actions"].shape == (50, 14)
            assert reply["policy_timing"]["infer_ms"] > 0
            seed = reply["rtvla"]["noise_seed"]
            cmap = aloha_config.cameras
            np.testing.assert_allclose(reply["actions"], expected(aloha_local, obs, seed, cmap))
            timing = reply["rtvla"]["timing_ms"]
            for key in ("unpack", "queue", "preprocess", "condition", "sampling", "postprocess"):
                assert timing[key] >= 0
            # second bare reply carries openpi's prev_total_ms
            await bare.send(packb(obs))
            assert "prev_total_ms" in unpackb(await bare.recv())["server_timing"]
            # the report client's envelope: its camera names, HWC, float64 state, num_steps
            rng = np.random.default_rng(2)
            payload = {
                "state": rng.normal(0, 0.3, 14),
                "images": {
                    n: rng.integers(0, 256, (3, 224, 224), dtype=np.uint8) for n in REPORT_CAMS
                },
                "prompt": "hand over",
                "num_steps": 4,
            }
            await env.send(packb({"type": "infer", "request_id": 41, "payload": payload}))
            answer = unpackb(await env.recv())
            assert answer["type"] == "result" and answer["request_id"] == 41
            assert isinstance(answer["server_request_id"], int)
            got = answer["payload"]
            assert got["rtvla"]["nfe"] == 4
            four = build_policy(
                "flow",
                aloha_config.policy.params,
                "euler",
                {"steps": 4},
                PolicySpec(14, 14, 0.02, ("top", "left_wrist", "right_wrist")),
            )
            want = expected(four, payload, got["rtvla"]["noise_seed"], cmap)
            np.testing.assert_allclose(got["actions"], want)
            # an envelope error is a binary error map with the request id
            bad = {**payload, "state": np.zeros(3)}
            await env.send(packb({"type": "infer", "request_id": 42, "payload": bad}))
            err = unpackb(await env.recv())
            assert err["type"] == "error" and err["request_id"] == 42
            assert "state must have shape (14,)" in err["error"]


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # openpi-client on websockets 14+
async def test_openpi_client_package_interoperates(aloha_config, aloha_local):
    client_mod = pytest.importorskip("openpi_client.websocket_client_policy")
    async with running(aloha_config) as server:
        url = server.ws.url

        def use_openpi_client():
            policy = client_mod.WebsocketClientPolicy(host=url)
            meta = policy.get_server_metadata()
            obs = aloha_obs(3, chw=False)  # openpi also accepts HWC
            out = policy.infer(obs)
            policy._ws.close()
            return meta, obs, out

        meta, obs, out = await asyncio.to_thread(use_openpi_client)
    assert meta["rtvla"]["action_dim"] == 14
    want = expected(aloha_local, obs, out["rtvla"]["noise_seed"], aloha_config.cameras)
    np.testing.assert_allclose(out["actions"], want)


def _bad_requests() -> dict[str, tuple[bytes | str, str]]:
    good = aloha_obs(4)
    imgs = good["images"]
    huge = {b"__ndarray__": True, b"data": b"\0" * 8, b"dtype": "<f8", b"shape": [10**9]}
    return {
        "not msgpack": (b"\xc1\xc1 definitely not msgpack", "not valid msgpack"),
        "text frame": ("hello", "binary msgpack"),
        "not a map": (packb([1, 2, 3]), "must be a map"),
        "missing state": (packb({"images": imgs, "prompt": "x"}), "lacks 'state'"),
        "missing camera": (
            packb({**good, "images": {"cam_high": imgs["cam_high"]}}),
            "lacks camera",
        ),
        "wrong state shape": (packb({**good, "state": np.zeros(7)}), "state must have shape"),
        "wrong image dtype": (
            packb({**good, "images": {**imgs, "cam_high": np.zeros((3, 224, 224), np.float32)}}),
            "must be uint8",
        ),
        "wrong image shape": (
            packb({**good, "images": {**imgs, "cam_high": np.zeros((224, 224), np.uint8)}}),
            "dimension",
        ),
        "NaN state": (packb({**good, "state": np.full(14, np.nan)}), "NaN"),
        "object dtype": (
            msgpack.packb(
                {"state": {b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]}}
            ),
            "not a plain numeric type",
        ),
        "claims a huge array": (msgpack.packb({"state": huge}), "the frame carries 8"),
    }


@pytest.mark.parametrize("library", ["websockets", "aiohttp"])
async def test_each_bad_request_gets_its_error_then_a_good_one_is_answered(
    aloha_config, aloha_local, library
):
    config = aloha_config.model_copy(update={"websocket_server": library})
    async with running(config) as server:
        url = server.ws.url
        async with connect(url, max_size=None) as ws, connect(url, max_size=None) as other:
            unpackb(await ws.recv())
            unpackb(await other.recv())
            good = aloha_obs(5)
            for case, (frame, needle) in _bad_requests().items():
                await ws.send(frame)
                answer = await ws.recv()
                assert isinstance(answer, str), case  # openpi's errors are text frames
                assert needle in answer, (case, answer)
                await other.send(packb(good))  # every other connection keeps being served
                assert unpackb(await other.recv())["actions"].shape == (50, 14)
                await ws.send(packb(good))  # and so is this one's next good request
                reply = unpackb(await ws.recv())
                assert reply["actions"].shape == (50, 14), case
            want = expected(aloha_local, good, reply["rtvla"]["noise_seed"], aloha_config.cameras)
            np.testing.assert_allclose(reply["actions"], want)


@pytest.mark.parametrize("library", ["websockets", "aiohttp"])
async def test_oversized_frame_is_refused_and_the_server_goes_on(library):
    config = serve_config("serve_state.yaml", max_frame_bytes=65536, websocket_server=library)
    async with running(config) as server:
        url = server.ws.url
        async with connect(url, max_size=None) as other:
            unpackb(await other.recv())
            async with connect(url, max_size=None) as ws:
                unpackb(await ws.recv())
                await ws.send(packb({**state_obs(), "pad": np.zeros(100_000, np.uint8)}))
                said = []
                with pytest.raises(websockets.ConnectionClosed) as closed:
                    while True:
                        said.append(await ws.recv())
                assert closed.value.rcvd.code == 1009  # message too big
                # the limit is named: in an error frame (aiohttp) or the close reason
                assert "65536" in " ".join([*map(str, said), closed.value.rcvd.reason])
            await other.send(packb(state_obs()))
            assert unpackb(await other.recv())["actions"].shape == (50, 14)
        async with connect(url, max_size=None) as again:  # the same client, reconnected
            unpackb(await again.recv())
            await again.send(packb(state_obs()))
            assert unpackb(await again.recv())["actions"].shape == (50, 14)


async def test_api_key_and_healthz():
    config = serve_config("serve_state.yaml", api_key="s3cret")
    async with running(config) as server:
        url = server.ws.url
        for headers in (None, {"Authorization": "Api-Key wrong"}):
            with pytest.raises(websockets.InvalidStatus) as refused:
                async with connect(url, additional_headers=headers):
                    pass
            assert refused.value.response.status_code == 401
        async with connect(url, additional_headers={"Authorization": "Api-Key s3cret"}) as ws:
            unpackb(await ws.recv())
            await ws.send(packb(state_obs()))
            assert unpackb(await ws.recv())["actions"].shape == (50, 14)
        health = url.replace("ws://", "http://") + "/healthz"
        body = await asyncio.to_thread(lambda: urllib.request.urlopen(health, timeout=5).read())
        assert body == b"OK\n"
    assert config.host == "127.0.0.1"


async def test_batching_gives_each_client_its_own_sequential_result():
    n = 4
    config = serve_config(
        "serve_state.yaml", batching={"enabled": True, "window_ms": 300.0, "max_batch": 8}
    )
    local = local_policy(config)
    seeds = [1000 + 17 * i for i in range(n)]
    observations = [state_obs(10 + i) for i in range(n)]
    async with running(config) as server:
        url = server.ws.url
        conns = [await connect(url, max_size=None) for _ in range(n)]
        try:
            for ws in conns:
                unpackb(await ws.recv())

            async def one(ws, obs, seed):
                await ws.send(packb({**obs, "rtvla": {"noise_seed": seed}}))
                return unpackb(await ws.recv())

            replies = await asyncio.gather(
                *(one(ws, o, s) for ws, o, s in zip(conns, observations, seeds, strict=True))
            )
        finally:
            for ws in conns:
                await ws.close()
    assert max(r["rtvla"]["batch_size"] for r in replies) > 1
    assert server.service.batcher.batches < n
    for obs, seed, reply in zip(observations, seeds, replies, strict=True):
        assert reply["rtvla"]["noise_seed"] == seed
        assert reply["rtvla"]["timing_ms"]["queue"] >= 0
        np.testing.assert_allclose(reply["actions"], expected(local, obs, seed), atol=1e-5)
    # distinct seeds and observations: distinct results
    assert not np.allclose(replies[0]["actions"], replies[1]["actions"])


async def test_fair_order_one_request_per_connection_per_round():
    """A client that queues many requests cannot starve the others: each batch takes the
    oldest waiting request of each connection in turn."""
    from rtvla.serve.batcher import Batcher
    from rtvla.serve.engine import Engine
    from rtvla.serve.requests import ParsedRequest

    backend = build_policy("scripted", {"horizon": 5}, None, None, PolicySpec(14, 14, 0.02))
    batcher = Batcher(Engine(backend), window_s=0.2, max_batch=2, clients=lambda: 3)
    batcher.start()
    done: list[str] = []

    async def submit(conn: int, tag: str):
        req = PolicyRequest(0, np.zeros(14), {}, "", RequestPlan(0, 5), 0)
        outcome, queue_s = await batcher.submit(conn, ParsedRequest(req, None, None, False, False))
        assert outcome.error is None and outcome.actions.shape == (5, 14) and queue_s >= 0
        done.append(tag)

    try:
        # all queued before the batcher runs: a0..a3 from one connection, then b and c
        tasks = [asyncio.create_task(submit(1, f"a{i}")) for i in range(4)]
        tasks += [asyncio.create_task(submit(2, "b")), asyncio.create_task(submit(3, "c"))]
        await asyncio.gather(*tasks)
    finally:
        await batcher.stop()
    assert batcher.batch_sizes == [2, 2, 2]
    # b rides in the first batch, c in the second, not after all of a's requests
    assert done == ["a0", "b", "a1", "c", "a2", "a3"]
