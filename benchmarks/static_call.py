"""A fixed-shape policy call on static buffers, eager or captured as CUDA graphs and replayed.

A policy call is `encode` once and then a fixed grid of velocity calls: every shape is known
before the first call, which is what CUDA graphs are for (one launch replays all the kernels,
no Python and no per-kernel launch cost). Graph replay reads and writes the same memory every
time, so the call is written on static buffers: inputs are copied in, `encode` writes the cache
buffers, each sampler's loop reads them and writes its action buffer. Run eagerly (any device)
the same code gives the same numbers as the plain call, which the CPU tests check; on CUDA,
`capture()` records each piece once (after a warm-up on a side stream) and calls replay it.

The loop is rtvla's own `integrate` over a sampler's `steps()` and `clip`, so the grid is the
sampler plugin's, not a copy. Time values are (B,) tensors made before capture: a Python float
turned into a device tensor inside the loop would be a host-to-device copy, which capture forbids.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import torch

from rtvla.flow.integrate import FlowStep, integrate


class FlowNet(Protocol):
    """What the call needs from a model: rtvla.model.FlowPolicyModel's two-call contract."""

    def encode(self, *inputs: Any) -> Any: ...

    def velocity(self, cache: Any, x: torch.Tensor, t: Any, s: Any) -> torch.Tensor: ...


@dataclasses.dataclass(frozen=True)
class Grid:
    """A sampler as the call runs it: its (t, s, t_next) steps and velocity clip."""

    steps: tuple[FlowStep, ...]
    clip: float | None = None

    @classmethod
    def of(cls, sampler: Any) -> Grid:
        return cls(tuple(sampler.steps()), sampler.clip)

    @property
    def nfe(self) -> int:
        return len(self.steps)


def copy_into(dst: Any, src: Any) -> None:
    """Copy a tree of tensors (tensors, lists, tuples, dicts, dataclasses) into one of the same
    structure, in place; anything else must be equal (a mask's shape, a flag)."""
    if isinstance(dst, torch.Tensor):
        if not isinstance(src, torch.Tensor) or src.shape != dst.shape:
            raise ValueError(f"static buffer {tuple(dst.shape)} cannot take {_describe(src)}")
        dst.copy_(src)
    elif isinstance(dst, (list, tuple)):
        if not isinstance(src, (list, tuple)) or len(src) != len(dst):
            raise ValueError(f"static buffer of {len(dst)} items cannot take {_describe(src)}")
        for d, s in zip(dst, src, strict=True):
            copy_into(d, s)
    elif isinstance(dst, dict):
        if not isinstance(src, dict) or src.keys() != dst.keys():
            raise ValueError(f"static buffer with keys {sorted(dst)} cannot take {_describe(src)}")
        for k in dst:
            copy_into(dst[k], src[k])
    elif dataclasses.is_dataclass(dst) and not isinstance(dst, type):
        for f in dataclasses.fields(dst):
            copy_into(getattr(dst, f.name), getattr(src, f.name))
    elif dst != src:
        raise ValueError(f"static value {dst!r} differs from {src!r}")


def clone_tree(x: Any) -> Any:
    """A structural copy with every tensor cloned (fresh static buffers of the same shape)."""
    if isinstance(x, torch.Tensor):
        return x.clone()
    if isinstance(x, (list, tuple)):
        return type(x)(clone_tree(v) for v in x)
    if isinstance(x, dict):
        return {k: clone_tree(v) for k, v in x.items()}
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return dataclasses.replace(
            x, **{f.name: clone_tree(getattr(x, f.name)) for f in dataclasses.fields(x)}
        )
    return x


def _describe(x: Any) -> str:
    return f"a tensor {tuple(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__


class CudaGraphsUnavailable(RuntimeError):
    """--cuda-graphs asked for where CUDA is absent or the call is not on a CUDA device."""


def require_cuda(device: torch.device | str) -> None:
    device = torch.device(device)
    if not torch.cuda.is_available():
        raise CudaGraphsUnavailable(
            "CUDA graphs need a CUDA GPU; torch.cuda.is_available() is False here "
            f"(torch {torch.__version__}). Run without --cuda-graphs, or on a GPU with "
            "--device cuda."
        )
    if device.type != "cuda":
        raise CudaGraphsUnavailable(f"CUDA graphs need --device cuda, not {device}")


class Replayable:
    """`fn` (reads and writes only static buffers) run eagerly, or replayed once captured."""

    def __init__(self, fn: Callable[[], None]) -> None:
        self.fn = fn
        self.graph: torch.cuda.CUDAGraph | None = None

    def capture(self, device: torch.device | str, warmup: int = 3) -> None:
        """Warm up on a side stream (lazy cuBLAS/attention setup happens outside the capture),
        then record one run into a graph."""
        require_cuda(device)
        side = torch.cuda.Stream(device)
        side.wait_stream(torch.cuda.current_stream(device))
        with torch.cuda.stream(side):
            for _ in range(warmup):
                self.fn()
        torch.cuda.current_stream(device).wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            self.fn()
        self.graph = graph

    def __call__(self) -> None:
        if self.graph is None:
            self.fn()
        else:
            self.graph.replay()


def plain_call(model: FlowNet, inputs: tuple, noise: torch.Tensor, grid: Grid) -> torch.Tensor:
    """The ordinary call: encode, then integrate with times made per step (the baseline)."""
    cache = model.encode(*inputs)
    b = noise.shape[0]

    def velocity(x: torch.Tensor, t: float, s: float) -> torch.Tensor:
        tt = torch.full((b,), t, dtype=torch.float32, device=x.device)
        ss = torch.full((b,), s, dtype=torch.float32, device=x.device)
        return model.velocity(cache, x, tt, ss)

    return integrate(velocity, noise, list(grid.steps), clip=grid.clip)


class StaticCall:
    """One fixed-shape policy call on static buffers, for several samplers sharing one cache.

    `call(name, inputs, noise)` copies the inputs in, runs (or replays) `encode` and sampler
    `name`'s loop and returns its action buffer (overwritten by the next call: copy it to keep
    it). `step` is one velocity evaluation on the cache, for timing T_step alone.
    """

    def __init__(
        self, model: FlowNet, inputs: tuple, noise: torch.Tensor, grids: dict[str, Grid]
    ) -> None:
        if not grids:
            raise ValueError("StaticCall needs at least one sampler grid")
        self.model = model
        self.device = noise.device
        self.inputs = clone_tree(tuple(inputs))
        self.noise = noise.clone()
        self.grids = dict(grids)
        with torch.no_grad():
            self.cache = clone_tree(model.encode(*self.inputs))
        b = noise.shape[0]
        values = {v for g in grids.values() for st in g.steps for v in (st.t, st.s)}
        self.times = {
            v: torch.full((b,), v, dtype=torch.float32, device=self.device) for v in values
        }
        self.actions = {name: torch.zeros_like(noise) for name in grids}
        self.velocity_out = torch.zeros_like(noise)
        self.encode = Replayable(self._encode)
        self.loops = {name: Replayable(lambda n=name: self._sample(n)) for name in grids}
        self.step = Replayable(self._step)
        self.captured = False

    def _encode(self) -> None:
        copy_into(self.cache, self.model.encode(*self.inputs))

    def _velocity(self, x: torch.Tensor, t: float, s: float) -> torch.Tensor:
        return self.model.velocity(self.cache, x, self.times[t], self.times[s])

    def _sample(self, name: str) -> None:
        g = self.grids[name]
        self.actions[name].copy_(integrate(self._velocity, self.noise, list(g.steps), clip=g.clip))

    def _step(self) -> None:
        first = next(iter(self.grids.values())).steps[0]
        self.velocity_out.copy_(self._velocity(self.noise, first.t, first.s))

    def capture(self, warmup: int = 3) -> None:
        """Record encode, each sampler's loop and the single step as CUDA graphs, each with its
        own memory pool (their outputs are the buffers made here, outside any pool)."""
        require_cuda(self.device)
        with torch.no_grad():
            self.encode.capture(self.device, warmup)
            for loop in self.loops.values():
                loop.capture(self.device, warmup)
            self.step.capture(self.device, warmup)
        self.captured = True

    def call(self, name: str, inputs: tuple | None = None, noise: torch.Tensor | None = None):
        """One policy call with sampler `name` (inputs and noise default to the buffers' last)."""
        if name not in self.loops:
            raise KeyError(f"no sampler {name!r} in this call (have {sorted(self.loops)})")
        with torch.no_grad():
            if inputs is not None:
                copy_into(self.inputs, tuple(inputs))
            if noise is not None:
                self.noise.copy_(noise)
            self.encode()
            self.loops[name]()
        return self.actions[name]
