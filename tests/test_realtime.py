"""A short real-time run: rate, lateness on every tick, status endpoint during the run."""

import json
import os
import threading
import time
import urllib.request

import pytest

from rtvla.runtime.agent import Agent
from tests.helpers import PauseSentinel, make_config, trace

DURATION = 6.0  # long enough that this VM's pauses (tens of ms, in bursts) stay under 5%


def _get(url: str) -> tuple[int, str]:
    with urllib.request.urlopen(url, timeout=5) as resp:
        return resp.status, resp.read().decode()


@pytest.mark.parametrize("executor", ["thread", "process"])
def test_real_time_run_with_status_endpoint(tmp_path, executor):
    config = make_config(
        duration_s=DURATION,
        clock={"kind": "real", "start_delay_s": 0.1},
        status={"enabled": True, "port": 0},
        executor={"kind": executor},
        policy={"params": {"compute_ms": 5.0}},
        # A control loop on a shared machine runs under SCHED_FIFO where it may (root here);
        # other processes then cannot starve it, only the VM's own pauses remain.
        realtime={"priority": 20 if os.geteuid() == 0 else None},
    )
    agent = Agent(config, run_dir=tmp_path)
    result = {}
    thread = threading.Thread(target=lambda: result.update(r=agent.run()))
    sentinel = PauseSentinel(50)  # runs from before start-up to after the stop
    with sentinel:
        thread.start()
        _check_status_while_running(agent, thread)
        thread.join(timeout=20)
    assert not thread.is_alive()
    summary = result["r"].summary
    actions = trace(tmp_path)["actions"]
    expected = DURATION * 50
    # Count within 5%, beyond the ticks the machine's own pauses cost a bare sleep loop
    # (measured beside the run; twice that, since pauses do not hit both loops alike).
    lost = expected - summary["ticks_published"]
    assert lost <= 0.05 * expected + 2 * sentinel.missed, (lost, sentinel.missed)
    assert summary["ticks_published"] + summary["missed_ticks"] == expected
    assert len(actions) == summary["ticks_published"]
    assert all(a["lateness"] is not None and a["lateness"] >= 0 for a in actions)
    ticks = [a["tick"] for a in actions]
    assert ticks == sorted(set(ticks))
    assert summary["chunks_received"] > 5


def _check_status_while_running(agent: Agent, thread: threading.Thread) -> None:
    """The status endpoints answer during the run (the thread is joined on failure)."""
    try:
        deadline = time.monotonic() + 10
        while agent.status_url is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert agent.status_url is not None
        code, body = _get(agent.status_url + "/healthz")
        assert code == 200
        while time.monotonic() < deadline:  # a process executor takes a moment to spawn
            code, body = _get(agent.status_url + "/status")
            status = json.loads(body)
            if status["ticks_published"] > 10:
                break
            time.sleep(0.1)
        assert status["clock"] == "real" and status["strategy"] == "naive_async"
        assert status["ticks_published"] > 0
        for key in (
            "sampler",
            "robot",
            "policy",
            "uptime_s",
            "publish_lateness_ms",
            "inference_latency_ms",
            "chunks_received",
            "buffer_depth",
            "holds",
            "errors",
        ):
            assert key in status
        assert set(status["publish_lateness_ms"]) == {"p50", "p99", "max"}
        code, metrics = _get(agent.status_url + "/metrics")
        assert "rtvla_ticks_published_total" in metrics
        assert 'rtvla_publish_lateness_ms{quantile="p99"}' in metrics
    finally:
        thread.join(timeout=20)


def test_realtime_priority_for_the_loop_only(tmp_path):
    """SCHED_FIFO for the loop thread (root here), normal scheduling for the compute thread."""
    seen = {}
    before = os.sched_getscheduler(0)
    from rtvla.policies.scripted import ScriptedPolicy

    original = ScriptedPolicy.infer

    def spy(self, request):
        seen["policy"] = os.sched_getscheduler(0)
        return original(self, request)

    ScriptedPolicy.infer = spy
    try:
        config = make_config(
            duration_s=1.0,
            clock={"kind": "real", "start_delay_s": 0.05},
            executor={"kind": "thread"},
            realtime={"priority": 10},
        )
        result = Agent(config, run_dir=tmp_path).run()
    finally:
        ScriptedPolicy.infer = original
    if os.geteuid() != 0:
        assert result.stop_reason == "error" and "CAP_SYS_NICE" in result.error
        return
    assert result.error is None
    events = [e for e in trace(tmp_path)["events"] if e["event"] == "realtime"]
    assert events and events[0]["priority"] == 10
    assert seen["policy"] == os.SCHED_OTHER
    assert result.summary["ticks_published"] >= 25  # 50 due; VM pauses skip some (missed)
    assert os.sched_getscheduler(0) == before  # restored after the run
