"""Run one batch of parsed requests on the served backend (called in the worker thread).

A `flow` backend gets a true batched forward pass for requests that carry no strategy
conditioning and ask for the same sampler: one prefix encode over the stacked inputs, one
integration over the stacked noise, each request's noise drawn from its own seed, so the
actions match N separate calls. Conditioned requests (prefix, hooks, future state) and other
backends run one at a time through the backend's own `infer`. Errors are per request.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from rtvla.interfaces.policy import PolicyBackend
from rtvla.interfaces.sampler import Sampler
from rtvla.model.policy import PrefixInputs
from rtvla.plugins.factory import build_sampler
from rtvla.policies.flow import FlowPolicy
from rtvla.serve.requests import ParsedRequest, SamplerChoice


@dataclass
class Outcome:
    """One request's result (or error) and where its server time went, in seconds."""

    actions: np.ndarray | None = None
    model_actions: np.ndarray | None = None
    error: str | None = None
    timing: dict[str, float] = field(default_factory=dict)
    nfe: int = 0
    batch_size: int = 1


class Engine:
    def __init__(self, backend: PolicyBackend) -> None:
        self.backend = backend
        self.default_sampler = backend.sampler
        self._samplers: dict[str, Sampler] = {}
        self.flow = backend if isinstance(backend, FlowPolicy) else None

    def sampler_for(self, choice: SamplerChoice | None) -> Sampler | None:
        if choice is None:
            return self.default_sampler
        if choice.key not in self._samplers:
            built = build_sampler(choice.name, choice.params)
            self._samplers[choice.key] = built
        return self._samplers[choice.key]

    def batch_key(self, parsed: ParsedRequest) -> str | None:
        """Requests with equal keys may share a forward pass; None: run alone."""
        if self.flow is None or parsed.conditioned:
            return None
        return parsed.sampler.key if parsed.sampler else "<default>"

    def run(self, items: list[ParsedRequest]) -> list[Outcome]:
        out: list[Outcome | None] = [None] * len(items)
        groups: dict[str, list[int]] = {}
        for i, parsed in enumerate(items):
            key = self.batch_key(parsed)
            if key is None:
                out[i] = self._single(parsed)
            else:
                groups.setdefault(key, []).append(i)
        for idx in groups.values():
            for i, res in zip(idx, self._batched([items[i] for i in idx]), strict=True):
                out[i] = res
        return [o for o in out if o is not None]

    # --- one request through the backend ------------------------------------------------

    def _single(self, parsed: ParsedRequest) -> Outcome:
        start = time.perf_counter()
        try:
            sampler = self.sampler_for(parsed.sampler)
            if sampler is not None:
                self.backend.sampler = sampler  # only this worker thread calls the backend
            reply = self.backend.infer(parsed.request)
        except Exception as exc:
            return Outcome(error=f"{type(exc).__name__}: {exc}")
        finally:
            self.backend.sampler = self.default_sampler
        total = time.perf_counter() - start
        cond = reply.timing.get("cond_s", 0.0)
        actions = np.asarray(reply.actions, dtype=np.float64)
        post_start = time.perf_counter()
        model_actions = self._model_space(actions) if parsed.want_model_actions else None
        post = time.perf_counter() - post_start
        return Outcome(
            actions=actions,
            model_actions=model_actions,
            timing={
                "preprocess_s": reply.timing.get("pre_s", 0.0),
                "condition_s": cond,
                "sampling_s": max(0.0, total - cond),
                "postprocess_s": post,
            },
            nfe=int(reply.info.get("nfe", 0)),
        )

    def _model_space(self, actions: np.ndarray) -> np.ndarray | None:
        if self.flow is None:
            return None
        x = torch.from_numpy(actions.astype(np.float32))[None]
        return self.flow.normalizer.action(x)[0].numpy()

    # --- a batched forward pass (flow backends) ---------------------------------------------

    @torch.no_grad()
    def _batched(self, items: list[ParsedRequest]) -> list[Outcome]:
        flow = self.flow
        assert flow is not None
        c = flow.config
        n = len(items)
        t0 = time.perf_counter()
        outcomes: list[Outcome | None] = [None] * n
        inputs: list[PrefixInputs] = []
        ok: list[int] = []
        for i, parsed in enumerate(items):
            req = parsed.request
            try:
                state = flow.model_state(req.state, req.extras)
                inputs.append(flow.prefix_inputs(state, req.images, req.prompt))
                ok.append(i)
            except Exception as exc:
                outcomes[i] = Outcome(error=f"{type(exc).__name__}: {exc}")
        if ok:
            try:
                sampler = self.sampler_for(items[ok[0]].sampler)
            except Exception as exc:
                for i in ok:
                    outcomes[i] = Outcome(error=f"{type(exc).__name__}: {exc}")
                ok = []
        if ok:
            batch = PrefixInputs(
                state=torch.cat([p.state for p in inputs]),
                prompt_ids=torch.cat([p.prompt_ids for p in inputs]),
                prompt_mask=torch.cat([p.prompt_mask for p in inputs]),
                images={cam: torch.cat([p.images[cam] for p in inputs]) for cam in c.cameras},
            )
            t1 = time.perf_counter()
            cache = flow.model.encode(batch)
            t2 = time.perf_counter()
            nfe = 0

            def velocity(x: torch.Tensor, t: float, s: float) -> torch.Tensor:
                nonlocal nfe
                nfe += 1
                return flow.model.velocity(cache, x, t, s, None)

            noise = [
                torch.randn(
                    (1, c.horizon, c.action_dim),
                    generator=torch.Generator().manual_seed(int(items[i].request.noise_seed)),
                )
                for i in ok
            ]
            x1 = torch.cat(noise).to(flow.device)
            x0 = sampler.sample(velocity, x1, None)
            t3 = time.perf_counter()
            actions = flow.normalizer.unaction(x0).cpu().numpy().astype(np.float64)
            model = x0.cpu().numpy()
            t4 = time.perf_counter()
            timing = {
                "preprocess_s": t1 - t0,
                "condition_s": t2 - t1,
                "sampling_s": t3 - t2,
                "postprocess_s": t4 - t3,
            }
            for row, i in enumerate(ok):
                outcomes[i] = Outcome(
                    actions=actions[row],
                    model_actions=model[row] if items[i].want_model_actions else None,
                    timing=dict(timing),
                    nfe=nfe,
                    batch_size=len(ok),
                )
        flow.calls += len(ok)
        return [o for o in outcomes if o is not None]
