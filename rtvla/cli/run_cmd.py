"""`rtvla run CONFIG`: run the agent and print a summary."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from rtvla import logs
from rtvla.cli.common import ConfigError, add_config_args, fail, flag_overrides, load
from rtvla.interfaces.base import ParamsError
from rtvla.plugins.registry import PluginError


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run the agent")
    add_config_args(p)
    p.add_argument("--clock", choices=["real", "virtual"], help="override clock.kind")
    p.add_argument("--duration", type=float, metavar="SECONDS", help="override duration_s")
    p.add_argument("--episodes", type=int, metavar="N", help="override episodes")
    p.add_argument("--out", type=Path, metavar="DIR", help="run directory (default runs/...)")
    p.add_argument("--log-format", choices=["console", "json"], help="override log.format")
    p.add_argument("--no-status", action="store_true", help="do not start the status server")
    p.add_argument("--status-port", type=int, help="override status.port (0: any free port)")
    p.set_defaults(handler=handle)


FLAGS = {
    "clock": "clock.kind",
    "duration": "duration_s",
    "episodes": "episodes",
    "log_format": "log.format",
    "status_port": "status.port",
}


def _overrides(args: argparse.Namespace) -> list[str]:
    return flag_overrides(args, FLAGS) + (["status.enabled=false"] if args.no_status else [])


def format_summary(s: dict) -> str:
    def ms(d: dict, key: str) -> str:
        v = d.get(key)
        return "-" if v is None else f"{round(v, 2) + 0.0:.2f}"  # no "-0.00"

    lines = [
        f"run {s['name']}: {s['clock']} clock, {s['clock_time_s']:.2f} s, "
        f"strategy {s['strategy']}, robot {s['robot']}, policy {s['policy']} "
        f"({s['runner']}), stopped: {s['stop_reason']}",
        f"  ticks due {s['ticks_due']}: published {s['ticks_published']} (holds {s['holds']}), "
        f"missed {s['missed_ticks']}, no command {s['no_command_ticks']}, "
        f"between episodes {s['between_episode_ticks']}",
        "  publish lateness ms: p50 {} p99 {} max {}".format(
            ms(s["publish_lateness_ms"], "p50"),
            ms(s["publish_lateness_ms"], "p99"),
            ms(s["publish_lateness_ms"], "max"),
        ),
        "  inference latency ms: p50 {} p99 {}, chunks {} (rejected {}), errors {}".format(
            ms(s["inference_latency_ms"], "p50"),
            ms(s["inference_latency_ms"], "p99"),
            s["chunks_received"],
            s["chunks_rejected"],
            s["errors"],
        ),
    ]
    if s["episode_results"]:
        lines.append(f"  episodes {s['episodes']}, success {s['successes']}/{s['episodes']}")
    if s["run_dir"]:
        lines.append(f"  trace: {s['run_dir']}")
    return "\n".join(lines)


# Exit codes: 0 the run ended as configured; 1 an error; 2 a bad config or start-up refusal;
# 74 (EX_IOERR) the trace could not be written; 128 + N a signal N stopped it (130 SIGINT,
# 143 SIGTERM), as shells report a process killed by that signal.
EXIT_CODES = {"trace_failed": 74, "signal:SIGINT": 130, "signal:SIGTERM": 143, "error": 1}


def exit_code(stop_reason: str, error: str | None) -> int:
    return EXIT_CODES.get(stop_reason, 1 if error else 0)


def _terminate_during_start_up(signum, frame) -> None:
    raise SystemExit(128 + signum)


def handle(args: argparse.Namespace) -> int:
    try:
        config = load(args, _overrides(args))
    except ConfigError as exc:
        return fail(str(exc))
    logs.configure(config.log.format, config.log.level)
    from rtvla.runtime.agent import Agent, StartupError

    # Until the agent's loop installs its own handlers, SIGTERM ends start-up (model loading)
    # at once, before the robot was touched; SIGINT does so as KeyboardInterrupt.
    previous = signal.signal(signal.SIGTERM, _terminate_during_start_up)
    try:
        agent = Agent(config, run_dir=args.out)
    except (StartupError, PluginError, ParamsError, ValueError) as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        return fail("interrupted during start-up, before the robot was started", code=130)
    finally:
        signal.signal(signal.SIGTERM, previous)
    result = agent.run()
    print(format_summary(result.summary))
    code = exit_code(result.stop_reason, result.error)
    if result.error:
        fail(f"run stopped by an error: {result.error}")
    elif code:
        fail(f"run stopped: {result.stop_reason}", code=code)
    return code
