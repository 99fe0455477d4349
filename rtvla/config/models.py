"""The schema of a run config. Unknown keys are errors everywhere."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PluginRef(Strict):
    """A plugin by entry-point name, with its own parameters (validated by the plugin)."""

    name: str
    params: dict[str, Any] = Field(default_factory=dict)


class LatencyModelConfig(Strict):
    """How long model compute takes in virtual time.

    fixed: `ms`; normal: N(ms, std_ms) truncated at min_ms; measured: the measured compute
    time times `factor` (not reproducible across runs).
    """

    kind: Literal["fixed", "normal", "measured"] = "fixed"
    ms: float = Field(61.6, ge=0)
    std_ms: float = Field(0.0, ge=0)
    min_ms: float = Field(0.0, ge=0)
    factor: float = Field(1.0, gt=0)
    spike_probability: float = Field(
        0.0, ge=0, le=1, description="chance that a call takes spike_ms instead (a stall)"
    )
    spike_ms: float = Field(1000.0, ge=0)


class ClockConfig(Strict):
    kind: Literal["real", "virtual"] = "virtual"
    model_latency: LatencyModelConfig = Field(default_factory=LatencyModelConfig)
    start_delay_s: float = Field(0.2, ge=0, description="real clock: lead before tick 0")


class RatesConfig(Strict):
    observation_hz: float = Field(30.0, gt=0)
    inference_hz: float | None = Field(None, gt=0, description="None: back-to-back")
    publish_hz: float = Field(50.0, gt=0)


class DelayEstimateConfig(Strict):
    """How the inference delay d (ticks) is estimated before a request.

    The expected round trip is `statistic` over the last `window` round trips plus `margin_ms`
    (`initial_ms` before any reply); d counts from k0, so the observation's age is included.
    """

    statistic: Literal["max", "mean", "median", "p90", "last"] = "max"
    window: int = Field(10, ge=1)
    initial_ms: float = Field(100.0, ge=0)
    margin_ms: float = Field(0.0, ge=0)


class InferenceConfig(Strict):
    """How the inference loop treats failures and incomplete observations."""

    max_consecutive_failures: int = Field(
        5, ge=1, description="failed requests in a row that stop the episode"
    )
    error_backoff_s: float = Field(0.5, ge=0, description="wait after a failed request")
    input_wait_s: float = Field(
        2.0, gt=0, description="how long to wait for an observation with every required input"
    )
    max_input_age_s: float | None = Field(
        None,
        gt=0,
        description="a required sensor whose reported stamp is older than this counts as "
        "missing (stale camera frames); None: any age",
    )


class WatchdogConfig(Strict):
    """No fresh chunk for `degraded_after_s`: hold and report `degraded`; for `stop_after_s`:
    stop the episode. None turns a stage off. Counted from the episode's start too."""

    degraded_after_s: float | None = Field(None, gt=0)
    stop_after_s: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> WatchdogConfig:
        d, s = self.degraded_after_s, self.stop_after_s
        if d is not None and s is not None and s <= d:
            raise ValueError("stop_after_s must be longer than degraded_after_s")
        return self


class SafetyConfig(Strict):
    """The envelope the publisher applies to every command, whatever the strategy wrote.

    Position limits come from the robot driver's spec; velocity (units/s) and acceleration
    (units/s^2) limits are one number for every joint or one per action dimension (null: no
    limit). A violating command is clipped (`on_violation: clip`) or replaced by a hold
    (`hold`); non-finite values never reach the robot. When the buffer runs dry the robot
    repeats its last command (`hold: last`) or moves to `safe_pose` within the limits.
    """

    enabled: bool = True
    max_velocity: float | list[float | None] | None = None
    max_acceleration: float | list[float | None] | None = None
    on_violation: Literal["clip", "hold"] = "clip"
    hold: Literal["last", "safe_pose"] = "last"
    safe_pose: list[float] | None = None
    watchdog: WatchdogConfig = Field(default_factory=WatchdogConfig)

    @model_validator(mode="after")
    def _safe_pose_needs_a_pose_and_a_speed(self) -> SafetyConfig:
        if self.hold == "safe_pose":
            if self.safe_pose is None:
                raise ValueError("hold: safe_pose needs safety.safe_pose")
            if self.max_velocity is None:
                raise ValueError(
                    "hold: safe_pose needs safety.max_velocity (the decay moves at that speed)"
                )
        return self


class ResampleConfig(Strict):
    """How chunks move from the policy's action period onto the publish grid."""

    method: Literal["linear", "spline"] = "linear"
    gripper: Literal["hold", "nearest", "linear"] = "hold"
    time_scale: float = Field(
        1.0, gt=0, description="deliberate speed-up: actions play time_scale times faster"
    )


class ExecutorConfig(Strict):
    """Where local model compute runs under the real clock (virtual time runs it inline)."""

    kind: Literal["thread", "process"] = "thread"
    torch_threads: int | None = Field(
        None, ge=1, description="torch intra-op threads (None: the backend's, else CPUs - 1)"
    )
    cpus: list[int] | None = Field(None, description="pin the compute worker to these CPUs")
    nice: int = Field(0, ge=0, le=19, description="niceness of the compute worker")


class RealtimeConfig(Strict):
    """Scheduling of the event loop under the real clock (Linux).

    `priority` runs the loop's thread under SCHED_FIFO at that priority (needs root or
    CAP_SYS_NICE; refused clearly otherwise), so compute and other processes cannot delay a
    publication. Executor threads and processes are reset to normal scheduling. `cpus` pins
    the loop's process.
    """

    priority: int | None = Field(None, ge=1, le=99)
    cpus: list[int] | None = None


class TraceConfig(Strict):
    enabled: bool = True
    dir: str = "runs"


class StatusConfig(Strict):
    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = Field(8765, ge=0, le=65535)
    token: str | None = Field(
        None, description="bearer token that allows POST /stop (None: no HTTP control)"
    )


class LogConfig(Strict):
    format: Literal["console", "json"] = "console"
    level: Literal["debug", "info", "warning", "error"] = "info"


class RunConfig(Strict):
    name: str = "run"
    seed: int = 0
    duration_s: float | None = Field(10.0, gt=0, description="None: until episodes end")
    episodes: int | None = Field(None, ge=1)
    clock: ClockConfig = Field(default_factory=ClockConfig)
    rates: RatesConfig = Field(default_factory=RatesConfig)
    robot: PluginRef
    policy: PluginRef
    strategy: PluginRef
    sampler: PluginRef | None = None
    delay: DelayEstimateConfig = Field(default_factory=DelayEstimateConfig)
    inference: InferenceConfig = Field(default_factory=InferenceConfig)
    resample: ResampleConfig = Field(default_factory=ResampleConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    executor: ExecutorConfig = Field(default_factory=ExecutorConfig)
    realtime: RealtimeConfig = Field(default_factory=RealtimeConfig)
    trace: TraceConfig = Field(default_factory=TraceConfig)
    status: StatusConfig = Field(default_factory=StatusConfig)
    log: LogConfig = Field(default_factory=LogConfig)

    @model_validator(mode="after")
    def _needs_an_end(self) -> RunConfig:
        if self.duration_s is None and self.episodes is None and self.clock.kind == "virtual":
            raise ValueError("a virtual run needs duration_s or episodes, or it never ends")
        return self
