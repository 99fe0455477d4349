"""The agent: builds the components of a run and drives them on one event loop."""

from __future__ import annotations

import asyncio
import contextlib
import datetime as _dt
import gc
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import structlog

from rtvla.clock import make_clock
from rtvla.clock.base import Clock
from rtvla.config.models import RunConfig
from rtvla.core.buffer import ActionBuffer
from rtvla.core.history import PublishedHistory
from rtvla.core.resample import grid_positions
from rtvla.core.ticks import TickGrid
from rtvla.interfaces.policy import PolicySpec
from rtvla.interfaces.robot import RobotContext
from rtvla.interfaces.strategy import StrategyContext
from rtvla.plugins.factory import build_policy, build_robot, build_strategy
from rtvla.runtime.collector import Collector
from rtvla.runtime.delay import DelayEstimator
from rtvla.runtime.errors import EpisodeStop
from rtvla.runtime.executor import (
    BackendRecipe,
    InlineRunner,
    ProcessRunner,
    RemoteRunner,
    Runner,
    ThreadRunner,
)
from rtvla.runtime.ids import RunIds
from rtvla.runtime.inference import InferenceLoop
from rtvla.runtime.model_latency import ModelLatency
from rtvla.runtime.publisher import Publisher
from rtvla.runtime.safety import SafetyEnvelope
from rtvla.runtime.stats import EpisodeResult, RunStats
from rtvla.runtime.watchdog import Watchdog
from rtvla.scheduling import current_scheduling, make_loop_realtime, restore_scheduling
from rtvla.signals import install_stop_handlers
from rtvla.trace.writer import TraceWriter

log = structlog.get_logger("rtvla.agent")

TIME_EPS = 1e-9  # asyncio's clock resolution: timers may fire this much early


class StartupError(RuntimeError):
    """The run cannot start (e.g. a strategy needs a feature the backend lacks)."""


@dataclass
class RunResult:
    run_dir: Path | None
    summary: dict
    stop_reason: str
    error: str | None = None


def default_run_dir(config: RunConfig) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return Path(config.trace.dir) / f"{stamp}-{config.name}"


class Agent:
    """One run: a robot, a policy backend, a strategy and the four coroutines."""

    def __init__(
        self,
        config: RunConfig,
        run_dir: Path | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.config = config
        self.clock = clock or make_clock(config.clock.kind)
        self.stats = RunStats()
        if config.trace.enabled:
            self.run_dir: Path | None = run_dir or default_run_dir(config)
        else:
            self.run_dir = None
        self.rng = np.random.default_rng(config.seed)
        self.grid: TickGrid | None = None  # anchored when the run starts
        self.status_url: str | None = None
        self._stop: asyncio.Event | None = None  # created on the loop
        self._early_stop: str | None = None
        self._stop_reason = "completed"
        self.error: str | None = None
        self._build()
        # Opened only once everything is built: a run refused at start-up leaves no empty trace.
        try:
            self.trace = TraceWriter(self.run_dir, self.clock.now, self._trace_failed)
            self.trace.write_config(self.resolved_config())
        except OSError as exc:  # not writable, disk full: refuse before anything moves
            if getattr(self, "trace", None) is not None:
                self.trace.discard()
            raise StartupError(f"cannot write the trace to {self.run_dir}: {exc}") from exc

    # --- construction --------------------------------------------------------------------

    def _build(self) -> None:
        c = self.config
        self.robot = build_robot(
            c.robot.name, c.robot.params, RobotContext(self.clock, c.seed, self.stats.count)
        )
        spec = self.robot.spec
        self.policy_spec = PolicySpec(
            action_dim=spec.action_dim,
            state_dim=spec.state_dim,
            control_period=1.0 / c.rates.publish_hz,
            cameras=spec.cameras,
        )
        sampler_name = c.sampler.name if c.sampler else None
        sampler_params = c.sampler.params if c.sampler else None
        self.backend = build_policy(
            c.policy.name, c.policy.params, sampler_name, sampler_params, self.policy_spec
        )
        self.horizon = self.backend.horizon
        self.buffer = ActionBuffer(spec.action_dim)
        self.history = PublishedHistory()
        self.ids = RunIds()
        # The real context (grid anchored at the run's start) is set in _build_loop.
        self.strategy = build_strategy(
            c.strategy.name,
            c.strategy.params,
            StrategyContext(self.horizon, spec.action_dim, TickGrid(0.0, c.rates.publish_hz)),
        )
        missing = self.strategy.requires - self.backend.features
        if missing:
            raise StartupError(
                f"strategy {c.strategy.name!r} needs {sorted(missing)} from the policy backend, "
                f"but {c.policy.name!r} offers {sorted(self.backend.features) or 'nothing'}"
            )
        if c.episodes is not None and not spec.has_tasks:
            raise StartupError(
                f"episodes={c.episodes} needs a robot with tasks; {c.robot.name!r} has none "
                "(use duration_s)"
            )
        try:
            self.envelope = SafetyEnvelope(
                c.safety, spec.action_dim, spec.position_limits, 1.0 / c.rates.publish_hz
            )
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        self.runner = self._make_runner(sampler_name, sampler_params)

    def _make_runner(self, sampler_name: str | None, sampler_params: dict | None) -> Runner:
        c = self.config
        if self.backend.remote:
            return RemoteRunner(self.backend)
        if self.clock.kind == "virtual":
            return InlineRunner(
                self.backend, self.clock, ModelLatency(c.clock.model_latency, self.rng)
            )
        if c.executor.kind == "process":
            recipe = BackendRecipe(
                c.policy.name,
                c.policy.params,
                sampler_name,
                sampler_params or {},
                self.policy_spec,
            )
            return ProcessRunner(recipe, c.executor.torch_threads, c.executor.cpus, c.executor.nice)
        backend_chose = c.policy.params.get("torch_threads") is not None
        return ThreadRunner(self.backend, c.executor.torch_threads, backend_chose)

    # --- running -------------------------------------------------------------------------

    def resolved_config(self) -> dict:
        return self.config.model_dump(mode="json")

    def _trace_failed(self, why: str) -> None:
        self.error = why
        log.error("trace failed: stopping the run", error=why)
        self.request_stop("trace_failed")

    def request_stop(self, reason: str) -> None:
        if self._stop is None:  # before the loop runs: honoured as soon as it does
            self._early_stop = self._early_stop or reason
        elif not self._stop.is_set():
            self._stop_reason = reason
            self._stop.set()

    def run(self) -> RunResult:
        """Run on the configured clock's own event loop (blocking)."""
        return self.clock.run(self.arun)

    async def arun(self) -> RunResult:
        self._stop = asyncio.Event()
        if self._early_stop is not None:
            self.request_stop(self._early_stop)
        loop = asyncio.get_running_loop()
        installed = install_stop_handlers(loop, lambda sig: self.request_stop(f"signal:{sig.name}"))
        status = None
        saved_scheduling = None
        try:
            self.trace.event("start", clock=self.clock.kind, config=self.config.name)
            if self.config.status.enabled:
                from rtvla.status.server import StatusServer

                sc = self.config.status
                status = StatusServer(
                    self.status_document, sc.host, sc.port, self.request_stop, sc.token
                )
                self.status_url = await status.start()
                self.trace.event("status_server", url=self.status_url)
                log.info("status server", url=self.status_url)
            await self.robot.start()
            await self.runner.start()
            if self.clock.kind == "real":  # after start-up: threads made so far stay normal
                rt = self.config.realtime
                saved_scheduling = current_scheduling()
                applied = make_loop_realtime(rt.priority, rt.cpus)
                if applied:
                    self.trace.event("realtime", **applied)
                # A full collection scans every live object (tens of ms with torch and
                # mujoco loaded): collect once now and exempt what start-up built.
                gc.collect()
                gc.freeze()
            await self._run_episodes()
        except Exception as exc:  # recorded, the robot stopped, the trace completed
            self.stats.errors += 1
            self._stop_reason = "error"
            self.error = f"{type(exc).__name__}: {exc}"
            self.trace.event("error", source="agent", error=repr(exc))
            log.error("run failed", error=repr(exc))
        finally:
            if saved_scheduling is not None:
                restore_scheduling(saved_scheduling)
            with contextlib.suppress(Exception):
                await self.robot.stop()
            self.runner.close()
            if status is not None:
                await status.stop()
            for sig in installed:
                loop.remove_signal_handler(sig)
            summary = self.summary()
            self.trace.event("stop", reason=self._stop_reason)
            self.trace.write_summary(summary)
            self.trace.close()
        return RunResult(self.run_dir, summary, self._stop_reason, self.error)

    def _action_period(self) -> float:
        """Seconds between a chunk's actions as published: the policy's own period (the
        robot's control period if it names none), divided by a deliberate `time_scale`."""
        declared = self.backend.action_period
        period = declared if declared is not None else self.policy_spec.control_period
        return period / self.config.resample.time_scale

    def _build_loop(self, start: float) -> None:
        """The run's tick grid and the three coroutines' objects, built once per run."""
        c = self.config
        spec = self.robot.spec
        self.grid = TickGrid(start, c.rates.publish_hz)
        action_period = self._action_period()
        grid_horizon = len(grid_positions(self.horizon, action_period, self.grid.period))
        self.strategy.ctx = StrategyContext(
            grid_horizon, spec.action_dim, self.grid, self.horizon, action_period
        )
        self.collector = Collector(
            self.robot, self.clock, c.rates.observation_hz, self.trace, self.stats
        )
        watchdog = Watchdog(c.safety.watchdog)
        self.publisher = Publisher(
            clock=self.clock,
            grid=self.grid,
            buffer=self.buffer,
            history=self.history,
            strategy=self.strategy,
            robot=self.robot,
            trace=self.trace,
            stats=self.stats,
            envelope=self.envelope,
            watchdog=watchdog,
        )
        self.inference = InferenceLoop(
            clock=self.clock,
            grid=self.grid,
            collector=self.collector,
            strategy=self.strategy,
            buffer=self.buffer,
            history=self.history,
            runner=self.runner,
            estimator=DelayEstimator(c.delay),
            rate_hz=c.rates.inference_hz,
            horizon=self.horizon,
            action_dim=spec.action_dim,
            action_period=action_period,
            resampling=c.resample,
            gripper_dims=[i for i, n in enumerate(spec.joint_names) if "gripper" in n],
            required_inputs=self.backend.required_inputs,
            config=c.inference,
            ids=self.ids,
            seed=c.seed,
            trace=self.trace,
            stats=self.stats,
            watchdog=watchdog,
        )
        self.trace.event(
            "timing",
            stamp_rule=spec.stamp_rule,
            publish_period=self.grid.period,
            action_period=action_period,
            policy_action_period=self.backend.action_period,
            time_scale=c.resample.time_scale,
            model_horizon=self.horizon,
            grid_horizon=grid_horizon,
        )

    async def _run_episodes(self) -> None:
        c = self.config
        start = self.clock.now() + (c.clock.start_delay_s if self.clock.kind == "real" else 0.0)
        self._build_loop(start)
        deadline = None if c.duration_s is None else start + c.duration_s
        episode = 0
        while not self._stop.is_set():
            if c.episodes is not None and episode >= c.episodes:
                self._stop_reason = "episodes"
                break
            if deadline is not None and self.clock.now() >= deadline - TIME_EPS:
                self._stop_reason = "duration"
                break
            await self._run_episode(episode, deadline)
            episode += 1
            if not self.robot.spec.has_tasks:
                break

    async def _run_episode(self, episode: int, deadline: float | None) -> None:
        seed = self.config.seed + episode
        prompt = await self.robot.reset(episode, seed)
        self.trace.event("episode_start", episode=episode, seed=seed, prompt=prompt)
        self.buffer.clear()
        self.history.clear()
        self.strategy.reset()
        self.collector.reset(episode)
        self.publisher.reset(episode)
        self.inference.reset(episode, seed)
        tasks = [
            asyncio.create_task(self.collector.run(deadline), name="collector"),
            asyncio.create_task(self.inference.run(), name="inference"),
            asyncio.create_task(self.publisher.run(deadline), name="publisher"),
        ]
        end_reason = await self._supervise(tasks, deadline)
        for task in tasks:
            task.cancel()
        results = await asyncio.gather(*tasks, return_exceptions=True)
        for task, res in zip(tasks, results, strict=True):
            if isinstance(res, EpisodeStop):
                self.trace.event("episode_stopped", reason=res.reason, detail=res.detail)
                log.warning("episode stopped", reason=res.reason, detail=res.detail)
            elif isinstance(res, Exception) and not isinstance(res, asyncio.CancelledError):
                raise RuntimeError(f"{task.get_name()} failed: {res!r}") from res
        status = self.robot.episode_status()
        if status is not None:
            result = EpisodeResult(
                episode, seed, status.success, status.reward, status.elapsed_s, end_reason
            )
            self.stats.episodes.append(result)
            self.trace.event("episode_end", **result.to_json())
            log.info("episode", **result.to_json())

    async def _supervise(self, tasks: list[asyncio.Task], deadline: float | None) -> str:
        """Wait until the episode ends, the run's time is up, a stop is asked or a task dies."""
        timer = self.clock.timer()
        check = 1.0 / self.config.rates.observation_hz
        try:
            while True:
                if self._stop.is_set():
                    return self._stop_reason
                now = self.clock.now()
                # asyncio fires timers up to its clock resolution early; compare with it.
                if deadline is not None and now >= deadline - TIME_EPS:
                    self._stop_reason = "duration"
                    return "duration"
                for task in tasks:
                    if task.done():
                        exc = task.exception()
                        if isinstance(exc, EpisodeStop):
                            return exc.reason
                        if exc is not None:
                            self._stop_reason = "error"
                            return "error"
                        return "task_ended"
                status = self.robot.episode_status()
                if status is not None and status.done:
                    return "success" if status.success else "time_limit"
                wake = now + check
                if deadline is not None:
                    wake = min(wake, deadline)
                stop_wait = asyncio.ensure_future(self._stop.wait())
                sleep = asyncio.ensure_future(timer.wait_until(wake))
                await asyncio.wait({stop_wait, sleep, *tasks}, return_when=asyncio.FIRST_COMPLETED)
                for p in (stop_wait, sleep):
                    if not p.done():
                        p.cancel()
                        with contextlib.suppress(asyncio.CancelledError):
                            await p
        finally:
            timer.close()

    def status_document(self) -> dict:
        """The run summary as it stands now, with the live buffer depth."""
        return {**self.summary(), "buffer_depth": len(self.buffer)}

    def summary(self) -> dict:
        snap = self.stats.snapshot()
        c = self.config
        snap.update(
            {
                "name": c.name,
                "clock": self.clock.kind,
                "clock_time_s": self.clock.now() - self.grid.t0 if self.grid else 0.0,
                "strategy": c.strategy.name,
                "sampler": c.sampler.name if c.sampler else None,
                "robot": c.robot.name,
                "policy": c.policy.name,
                "runner": self.runner.name,
                "stop_reason": self._stop_reason,
                "error": self.error,
                "episode_results": [e.to_json() for e in self.stats.episodes],
                "run_dir": str(self.run_dir) if self.run_dir else None,
            }
        )
        return snap
