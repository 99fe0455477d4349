"""The status document in Prometheus text exposition format."""

from __future__ import annotations


def _label_value(v: str) -> str:
    return str(v).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def prometheus_text(doc: dict) -> str:
    labels = ",".join(
        f'{k}="{_label_value(doc.get(k))}"'
        for k in ("clock", "strategy", "sampler", "robot", "policy")
    )
    lines = [
        "# HELP rtvla_info Run identity.",
        "# TYPE rtvla_info gauge",
        f"rtvla_info{{{labels}}} 1",
    ]

    def metric(name: str, kind: str, help_: str, value, extra: str = "") -> None:
        if value is None:
            return
        if not any(line.startswith(f"# TYPE {name} ") for line in lines):
            lines.append(f"# HELP {name} {help_}")
            lines.append(f"# TYPE {name} {kind}")
        lines.append(f"{name}{{{extra}}} {float(value)}" if extra else f"{name} {float(value)}")

    metric("rtvla_uptime_seconds", "gauge", "Seconds since the run started.", doc["uptime_s"])
    metric(
        "rtvla_ticks_published_total", "counter", "Control ticks published.", doc["ticks_published"]
    )
    metric("rtvla_holds_total", "counter", "Ticks published as a hold.", doc["holds"])
    metric(
        "rtvla_missed_ticks_total",
        "counter",
        "Ticks skipped because their time passed.",
        doc["missed_ticks"],
    )
    metric(
        "rtvla_chunks_received_total", "counter", "Action chunks received.", doc["chunks_received"]
    )
    metric("rtvla_errors_total", "counter", "Errors recorded.", doc["errors"])
    metric("rtvla_buffer_depth", "gauge", "Actions waiting in the buffer.", doc["buffer_depth"])
    for q, v in doc["publish_lateness_ms"].items():
        metric(
            "rtvla_publish_lateness_ms",
            "gauge",
            "Publish lateness percentiles (ms).",
            v,
            f'quantile="{q}"',
        )
    for q, v in doc["inference_latency_ms"].items():
        metric(
            "rtvla_inference_latency_ms",
            "gauge",
            "Inference round-trip percentiles (ms).",
            v,
            f'quantile="{q}"',
        )
    metric("rtvla_episodes_total", "counter", "Episodes finished.", doc.get("episodes"))
    metric("rtvla_successes_total", "counter", "Episodes that succeeded.", doc.get("successes"))
    return "\n".join(lines) + "\n"
