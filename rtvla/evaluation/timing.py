"""Timing from a trace: the report's Eq. 1 per request and its Table 1 sensor delays.

Eq. 1: T_e2e = T_pre + T_up + T_model + T_down + T_queue, per request from `requests.jsonl`
(median, p90, p99; components a runner cannot split are null and left out).

Table 1, from `observations.jsonl`: for each camera the true timestamp offset (camera stamp -
true acquisition) and the readout (host receipt - camera stamp); for the state the true
proprioceptive delay (reported stamp - true acquisition). The true times exist only for
simulated robots; beside them stands what the driver's stamps alone say (the readout is
visible to a host, the offset and the proprioceptive delay are not: they need calibration) and
what the run's config injected. The command-to-motion delay happens inside the robot and is
not in the trace: its configured value is shown, and `rtvla calibrate` measures it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rtvla.evaluation.trace_io import RunTrace

EQ1 = ("T_pre", "T_up", "T_model", "T_down", "T_queue", "T_transfer", "T_roundtrip")


def quantiles_ms(values: list[float]) -> dict[str, float | int] | None:
    vals = np.array([v for v in values if v is not None], dtype=np.float64)
    if vals.size == 0:
        return None
    return {
        "n": int(vals.size),
        "mean": float(vals.mean() * 1e3),
        "median": float(np.median(vals) * 1e3),
        "p90": float(np.percentile(vals, 90) * 1e3),
        "p99": float(np.percentile(vals, 99) * 1e3),
        "std": float(vals.std() * 1e3),
    }


def eq1_table(trace: RunTrace) -> dict[str, Any]:
    reqs = [r for ep in trace.episodes.values() for r in ep.requests]
    return {k: quantiles_ms([r.get(k) for r in reqs]) for k in EQ1}


def _configured(trace: RunTrace, key: str) -> dict | None:
    lat = (((trace.config.get("robot") or {}).get("params") or {}).get("latency")) or {}
    spec = lat.get(key)
    if not isinstance(spec, dict):
        return None
    return spec


def sensor_delays(trace: RunTrace) -> dict[str, Any]:
    """True vs reported sensor delays (ms) from the observations' stamps."""
    obs = [o for ep in trace.episodes.values() for o in ep.observations]
    cams = sorted(
        {
            k
            for o in obs
            for k in (o.get("sensor_stamps") or {})
            if k != "state" and not k.endswith(".received")
        }
    )
    out: dict[str, Any] = {"cameras": {}, "state": None}
    for cam in cams:
        offset, readout = [], []
        seen = set()
        for o in obs:
            st, tt = o.get("sensor_stamps") or {}, o.get("true_times") or {}
            if cam not in st or f"{cam}.received" not in st:
                continue
            key = (st[cam], st[f"{cam}.received"])
            if key in seen:  # the same frame in several observations counts once
                continue
            seen.add(key)
            readout.append(st[f"{cam}.received"] - st[cam])
            if tt.get(cam) is not None:
                offset.append(st[cam] - tt[cam])
        out["cameras"][cam] = {
            "timestamp_offset_true": quantiles_ms(offset),
            "timestamp_offset_reported": None,  # a camera's own stamp cannot reveal it
            "readout_true": quantiles_ms(readout),
            "readout_reported": quantiles_ms(readout),  # both stamps are the driver's
        }
    proprio_true, proprio_rep = [], []
    for o in obs:
        st, tt = o.get("sensor_stamps") or {}, o.get("true_times") or {}
        if "state" in st and tt.get("state") is not None:
            proprio_true.append(st["state"] - tt["state"])
        if "state" in st and o.get("received") is not None:
            proprio_rep.append(o["received"] - st["state"])
    out["state"] = {
        "proprio_true": quantiles_ms(proprio_true),
        "proprio_reported": quantiles_ms(proprio_rep),  # the age the driver's stamp admits
    }
    out["configured"] = {
        k: _configured(trace, k) for k in ("camera_offset", "camera_readout", "proprio", "command")
    }
    return out


def _q(d: dict | None, key: str = "median") -> str:
    return "-" if d is None else f"{d[key]:.2f}"


def render_timing(eq1: dict, sensors: dict) -> list[str]:
    lines = [
        "## End-to-end latency per request (the report's Eq. 1), ms",
        "",
        "| component | n | median | p90 | p99 | mean |",
        "|---|---|---|---|---|---|",
    ]
    for k, q in eq1.items():
        if q is not None:
            lines.append(
                f"| {k} | {q['n']} | {q['median']:.2f} | {q['p90']:.2f} | {q['p99']:.2f} | "
                f"{q['mean']:.2f} |"
            )
    lines += [
        "",
        "## Sensor and actuator delays (the report's Table 1), ms",
        "",
        "True values come from the simulator's acquisition times (analysis only); 'reported' is "
        "what the driver's stamps alone show; 'configured' is the injected latency model.",
        "",
        "| component | true mean +- std | true median | reported median | configured |",
        "|---|---|---|---|---|",
    ]
    conf = sensors.get("configured") or {}

    def cfg(key: str) -> str:
        c = conf.get(key)
        if not c:
            return "-"
        if c.get("kind") == "off":
            return "off"
        return f"{c.get('kind')} {c.get('mean_ms', c.get('ms', '?'))} +- {c.get('std_ms', 0)}"

    def row(name: str, true: dict | None, rep: dict | None, key: str) -> str:
        tm = "-" if true is None else f"{true['mean']:.2f} +- {true['std']:.2f}"
        return f"| {name} | {tm} | {_q(true)} | {_q(rep)} | {cfg(key)} |"

    for cam, d in sensors["cameras"].items():
        lines.append(
            row(
                f"{cam}: timestamp offset",
                d["timestamp_offset_true"],
                d["timestamp_offset_reported"],
                "camera_offset",
            )
        )
        lines.append(
            row(f"{cam}: readout", d["readout_true"], d["readout_reported"], "camera_readout")
        )
    s = sensors["state"]
    if s:
        lines.append(
            row("proprioceptive feedback", s["proprio_true"], s["proprio_reported"], "proprio")
        )
    lines.append(f"| command-to-motion (robot-side, not traced) | - | - | - | {cfg('command')} |")
    return lines
