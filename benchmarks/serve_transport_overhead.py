"""Round-trip overhead of remote inference: everything but the model (T_avail - T_model).

With openpi's ALOHA payload (14-D float32 state, three (3, 224, 224) uint8 images, a prompt)
and an instant policy (zeros, no compute), per call:

- in-process: the runtime's ThreadRunner calling the backend (what a local policy costs);
- shm: rtvla's remote backend -> shm:// -> rtvla's server;
- websocket: rtvla's remote backend (aiohttp) -> ws:// -> rtvla's server (websockets, uvloop);
- baseline: built from the protocol description alone, what openpi does: a plain
  `websockets` server (asyncio) that unpacks the msgpack-numpy frame, calls the instant
  policy and packs the reply, and a plain `websockets` client doing the same on its side.

The servers run in their own processes (rtvla's on uvloop as `rtvla serve` runs, the baseline
on asyncio as openpi's does); the four clients share one uvloop loop (as the agent's real
clock runs) and take turns call by call, the order reshuffled every turn, so load drift on a
shared machine hits all of them alike. It cannot make the scheduler treat the two server
processes alike: on a loaded machine one or the other is starved for stretches of hundreds of
calls (the per-tenth ratios show it), so quote several runs. `--pin` puts both servers on one
CPU (one run queue), which removes that but makes every remote call wait for that CPU.

Targets (same run): rtvla's websocket median and p99 <= 1.1x the baseline's; shared-memory
median <= 0.25x the websocket baseline's. Then throughput (requests per second) with 1, 4
and 8 clients against the served camera checkpoint (configs/serve_aloha.yaml), batching on
and off.

    python benchmarks/serve_transport_overhead.py                  # ~2 min on 2 shared cores
    python benchmarks/serve_transport_overhead.py --calls 3000 --throughput-s 6
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import random
import statistics
import sys
import time
import uuid
from pathlib import Path

import msgpack
import numpy as np
import torch
import uvloop

from rtvla.config.loading import load_raw
from rtvla.core.types import PolicyReply, PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.plugins.factory import build_policy
from rtvla.runtime.executor import ThreadRunner
from rtvla.serve.app import PolicyServer
from rtvla.serve.config import ServeConfig

ROOT = Path(__file__).resolve().parent.parent
H, D = 50, 14
CAMS = ("cam_high", "cam_left_wrist", "cam_right_wrist")
ALOHA_CAM_MAP = {
    "cam_high": "top",
    "cam_left_wrist": "left_wrist",
    "cam_right_wrist": "right_wrist",
}


class InstantPolicy(PolicyBackend):
    """Zeros at once: the transport is all that is left to measure."""

    def __init__(self, spec: PolicySpec) -> None:
        super().__init__(None, spec, None)  # type: ignore[arg-type]

    @property
    def horizon(self) -> int:
        return H

    def infer(self, request: PolicyRequest) -> PolicyReply:
        start = time.perf_counter()
        actions = np.zeros((H, D))
        return PolicyReply(actions, {"model_s": time.perf_counter() - start})


SPEC = PolicySpec(D, 14, 0.02, tuple(ALOHA_CAM_MAP.values()))


def aloha_images(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {c: rng.integers(0, 256, (3, 224, 224), dtype=np.uint8) for c in CAMS}


def robot_request(rng: np.random.Generator, i: int) -> PolicyRequest:
    """What the runtime hands a backend: the robot's camera names, CHW uint8 frames."""
    images = {ALOHA_CAM_MAP[k]: v for k, v in aloha_images(rng).items()}
    state = rng.normal(0, 0.3, 14).astype(np.float32)
    poses = {"object_poses": np.array([0.1, 0.5, 0.02, 1, 0, 0, 0], np.float32)}  # state config
    return PolicyRequest(i, state, images, "pick up the cube", RequestPlan(0, H), i, poses)


# --- servers (each in its own process) -----------------------------------------------------


def _instant_config(shm: str) -> ServeConfig:
    return ServeConfig.model_validate(
        {
            "name": "instant",
            "port": 0,
            "shm": shm,
            "policy": {"name": "instant"},
            "cameras": ALOHA_CAM_MAP,
            "batching": {"enabled": False},
        }
    )


def _serve_rtvla(config: ServeConfig, instant: bool, out: mp.Queue) -> None:
    torch.set_num_threads(1)
    backend = InstantPolicy(SPEC) if instant else None
    server = PolicyServer(config, backend)
    uvloop.run(server.serve_forever(lambda urls: out.put(urls)))


def _np_default(obj):
    if isinstance(obj, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": obj.tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": obj.shape,
        }
    return obj


def _np_hook(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    return obj


def _serve_baseline(out: mp.Queue) -> None:
    """openpi's server loop, from the protocol description: plain websockets + msgpack."""
    from websockets.asyncio.server import serve

    async def handler(ws):
        packer = msgpack.Packer(default=_np_default)
        await ws.send(packer.pack({}))
        prev = None
        async for frame in ws:
            start = time.monotonic()
            obs = msgpack.unpackb(frame, object_hook=_np_hook)
            t = time.monotonic()
            action = {"actions": np.zeros((H, D)), "state_echo": obs["state"][:1]}
            infer = time.monotonic() - t
            action["server_timing"] = {"infer_ms": infer * 1e3}
            if prev is not None:
                action["server_timing"]["prev_total_ms"] = prev * 1e3
            await ws.send(packer.pack(action))
            prev = time.monotonic() - start

    async def main():
        async with serve(handler, "127.0.0.1", 0, compression=None, max_size=None) as server:
            out.put([f"ws://127.0.0.1:{server.sockets[0].getsockname()[1]}"])
            await server.serve_forever()

    asyncio.run(main())


def _pinned(cpus: set[int] | None, target, *args) -> None:
    if cpus:
        os.sched_setaffinity(0, cpus)
    target(*args)


def start(target, *args, cpus: set[int] | None = None) -> tuple[mp.Process, list[str]]:
    """Run a server in a forked process (on `cpus`: every server of a comparison shares one
    run queue, so the machine's other load cannot favour one of them)."""
    ctx = mp.get_context("fork")
    q: mp.Queue = ctx.Queue()
    proc = ctx.Process(target=_pinned, args=(cpus, target, *args, q), daemon=True)
    proc.start()
    return proc, q.get(timeout=120)


def _cpu_split() -> tuple[set[int] | None, set[int] | None]:
    """(servers, clients): the last CPU for the servers, the others for the clients."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None, None
    return {cpus[-1]}, set(cpus[:-1])


# --- clients ---------------------------------------------------------------------------------


def _remote(url: str, **params) -> PolicyBackend:
    return build_policy("remote", {"url": url, **params}, None, None, SPEC)


class _Remote:
    """rtvla's remote backend on one transport."""

    def __init__(self, url: str) -> None:
        self.backend = _remote(url)

    async def open(self) -> None:
        await self.backend.astart()

    async def call(self, req: PolicyRequest, obs: dict) -> float:
        start = time.perf_counter()
        reply = await self.backend.ainfer(req)
        return time.perf_counter() - start - reply.timing["model_s"]

    async def close(self) -> None:
        await self.backend.aclose()


class _InProcess:
    """The runtime's ThreadRunner around the same instant backend."""

    def __init__(self) -> None:
        self.runner = ThreadRunner(InstantPolicy(SPEC), torch_threads=1)

    async def open(self) -> None:
        pass

    async def call(self, req: PolicyRequest, obs: dict) -> float:
        start = time.perf_counter()
        result = await self.runner.infer(req)
        return time.perf_counter() - start - result.compute_s

    async def close(self) -> None:
        self.runner.close()


class _Baseline:
    """A plain `websockets` client with openpi's encoding (what openpi-client does)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.packer = msgpack.Packer(default=_np_default)

    async def open(self) -> None:
        from websockets.asyncio.client import connect

        self.ws = await connect(self.url, compression=None, max_size=None)
        msgpack.unpackb(await self.ws.recv(), object_hook=_np_hook)

    async def call(self, req: PolicyRequest, obs: dict) -> float:
        start = time.perf_counter()
        await self.ws.send(self.packer.pack(obs))
        reply = msgpack.unpackb(await self.ws.recv(), object_hook=_np_hook)
        return time.perf_counter() - start - reply["server_timing"]["infer_ms"] / 1e3

    async def close(self) -> None:
        await self.ws.close()


async def _interleaved(clients: dict, calls: int, warmup: int) -> dict[str, list[float]]:
    """One call per transport in turn, the order reshuffled every turn."""
    rng = np.random.default_rng(0)
    reqs = [robot_request(rng, i) for i in range(8)]
    names = {v: k for k, v in ALOHA_CAM_MAP.items()}
    obs = [
        {
            "state": r.state,
            "images": {names[c]: im for c, im in r.images.items()},
            "prompt": r.prompt,
        }
        for r in reqs
    ]
    for c in clients.values():
        await c.open()
    out: dict[str, list[float]] = {k: [] for k in clients}
    order = list(clients)
    shuffle = random.Random(0)
    try:
        for i in range(warmup + calls):
            shuffle.shuffle(order)
            for name in order:
                dt = await clients[name].call(reqs[i % 8], obs[i % 8])
                if i >= warmup:
                    out[name].append(dt)
    finally:
        for c in clients.values():
            await c.close()
    return out


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs) * 1e3, q))


def latency(args) -> dict[str, list[float]]:
    shm = f"bench{uuid.uuid4().hex[:8]}"
    servers, clients_cpus = _cpu_split() if args.pin else (None, None)
    rt_proc, (ws_url, shm_url) = start(_serve_rtvla, _instant_config(shm), True, cpus=servers)
    base_proc, (base_url,) = start(_serve_baseline, cpus=servers)
    saved = os.sched_getaffinity(0)
    if clients_cpus:
        os.sched_setaffinity(0, clients_cpus)
    try:
        clients = {
            "in-process": _InProcess(),
            "rtvla shm": _Remote(shm_url),
            "rtvla websocket": _Remote(ws_url),
            "baseline websocket": _Baseline(base_url),
        }
        return uvloop.run(_interleaved(clients, args.calls, args.warmup))
    finally:
        os.sched_setaffinity(0, saved)
        for p in (rt_proc, base_proc):
            p.terminate()
            p.join(10)


# --- throughput ------------------------------------------------------------------------------


async def _client_loop(url: str, seconds: float, seed: int) -> tuple[int, list[int]]:
    backend = _remote(url)
    await backend.astart()
    rng = np.random.default_rng(seed)
    req = robot_request(rng, seed)
    done, sizes = 0, []
    try:
        await backend.ainfer(req)  # warm-up
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            reply = await backend.ainfer(req)
            sizes.append(int(reply.info.get("batch_size") or 1))
            done += 1
    finally:
        await backend.aclose()
    return done, sizes


async def _throughput_clients(url: str, clients: int, seconds: float) -> tuple[float, float]:
    results = await asyncio.gather(*(_client_loop(url, seconds, i) for i in range(clients)))
    sizes = [s for _, ss in results for s in ss]
    return sum(n for n, _ in results) / seconds, float(np.mean(sizes)) if sizes else 0.0


def throughput(args) -> list[tuple[int, bool, float, float]]:
    rows = []
    for batching in (False, True):
        raw = load_raw(ROOT / "configs" / args.throughput_config)
        raw["policy"]["params"]["checkpoint"] = str(ROOT / raw["policy"]["params"]["checkpoint"])
        raw.update(port=0, batching={"enabled": batching, "window_ms": 5.0, "max_batch": 8})
        proc, urls = start(_serve_rtvla, ServeConfig.model_validate(raw), False)
        try:
            for n in args.clients:
                rps, size = uvloop.run(_throughput_clients(urls[0], n, args.throughput_s))
                rows.append((n, batching, rps, size))
                print(
                    f"  throughput {n} clients, batching {batching}: {rps:.1f}/s", file=sys.stderr
                )
        finally:
            proc.terminate()
            proc.join(10)
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=1000, help="timed calls per transport")
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--throughput-s", type=float, default=8.0)
    p.add_argument(
        "--throughput-config",
        default="serve_aloha.yaml",
        help="serve config under configs/ (its robot must match the ALOHA payload)",
    )
    p.add_argument("--clients", type=int, nargs="+", default=[1, 4, 8])
    p.add_argument("--no-throughput", action="store_true")
    p.add_argument(
        "--pin",
        action="store_true",
        help="servers on the last CPU, clients on the others (on a loaded 2-core machine "
        "every remote transport then waits for that one CPU: ~1.7 ms each)",
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    samples = latency(args)
    print(f"T_avail - T_model, ms ({args.calls} calls per transport, interleaved, ALOHA payload):")
    print(f"{'transport':<20} {'median':>8} {'p90':>8} {'p99':>8}")
    for name, xs in samples.items():
        print(f"{name:<20} {pct(xs, 50):8.3f} {pct(xs, 90):8.3f} {pct(xs, 99):8.3f}")
    base, ws, sh = samples["baseline websocket"], samples["rtvla websocket"], samples["rtvla shm"]
    med = pct(ws, 50) / pct(base, 50)
    p99 = pct(ws, 99) / pct(base, 99)
    shr = pct(sh, 50) / pct(base, 50)
    print(
        f"rtvla websocket / baseline: median {med:.3f}x, p99 {p99:.3f}x (target <= 1.1x): "
        f"{'met' if med <= 1.1 and p99 <= 1.1 else 'missed'}"
    )
    print(
        f"rtvla shm median / baseline websocket median: {shr:.3f}x (target <= 0.25x): "
        f"{'met' if shr <= 0.25 else 'missed'}"
    )
    tenths = len(base) // 10
    blocks = [
        statistics.median(ws[i * tenths : (i + 1) * tenths])
        / statistics.median(base[i * tenths : (i + 1) * tenths])
        for i in range(10)
    ]
    print(
        "websocket/baseline median ratio per tenth of the run: "
        + " ".join(f"{b:.2f}" for b in blocks)
    )
    if not args.no_throughput:
        print(f"throughput, {args.throughput_config} (served checkpoint, its sampler), requests/s:")
        print(f"{'clients':>7} {'batching':>9} {'total':>8} {'per client':>11} {'mean batch':>11}")
        for n, b, rps, size in throughput(args):
            print(f"{n:>7} {'on' if b else 'off':>9} {rps:8.2f} {rps / n:11.2f} {size:11.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
