"""`rtvla report RUN_DIR` on a hand-built trace: continuity, Eq. 1 and Table 1 from the records."""

from __future__ import annotations

import json

import pytest

from rtvla.cli.main import main
from rtvla.evaluation.timing import eq1_table, sensor_delays
from rtvla.evaluation.trace_io import load_run
from tests.eval_traces import action, chunk, write_run


def build(tmp_path):
    c0 = chunk(0, 0, [[0.0]] * 6)
    c1 = chunk(1, 3, [[0.3]] * 6)
    acts = [action(k, [0.0], [(0, k, 1.0)]) for k in range(3)]
    acts += [action(k, [0.3], [(1, k - 3, 1.0)]) for k in range(3, 9)]
    reqs = [
        {"request": i, "T_pre": 0.001, "T_up": None, "T_model": m, "T_down": None,
         "T_queue": 0.002, "T_roundtrip": m + 0.003, "sent": 0.1 * i, "received": 0.1 * i + m}
        for i, m in enumerate([0.050, 0.060, 0.070, 0.080])
    ]  # fmt: skip
    obs = []
    for i in range(5):
        t = 0.1 * i
        obs.append(
            {
                "seq": i,
                "stamp": t,
                "received": t,
                # state: host receipt t, truly acquired 25 ms before; camera: acquired at
                # t - 0.06, stamped 20 ms after acquisition, received 30 ms after its stamp
                "sensor_stamps": {"state": t, "top": t - 0.04, "top.received": t - 0.01},
                "true_times": {"state": t - 0.025, "top": t - 0.06},
            }
        )
    cfg = {"robot": {"name": "mujoco_aloha", "params": {"latency": {
        "command": {"kind": "normal", "mean_ms": 15.3, "std_ms": 5.4}}}}}  # fmt: skip
    return write_run(tmp_path / "run", [c0, c1], acts, 10.0, reqs, obs, config=cfg)


def test_eq1_components_and_sensor_delays_from_the_trace(tmp_path):
    trace = load_run(build(tmp_path))
    eq1 = eq1_table(trace)
    assert eq1["T_model"]["median"] == pytest.approx(65.0)
    assert eq1["T_model"]["n"] == 4
    assert eq1["T_up"] is None  # null everywhere: unknown, not zero
    assert eq1["T_queue"]["p99"] == pytest.approx(2.0)
    s = sensor_delays(trace)
    top = s["cameras"]["top"]
    assert top["timestamp_offset_true"]["mean"] == pytest.approx(20.0)
    assert top["readout_true"]["median"] == pytest.approx(30.0)
    assert top["timestamp_offset_reported"] is None
    assert s["state"]["proprio_true"]["mean"] == pytest.approx(25.0)
    assert s["state"]["proprio_reported"]["mean"] == pytest.approx(0.0)
    assert s["configured"]["command"]["mean_ms"] == 15.3


def test_report_command_writes_markdown_json_and_figure(tmp_path, capsys):
    run = build(tmp_path)
    out = tmp_path / "rep"
    assert main(["report", str(run), "--out", str(out), "--joint", "j0"]) == 0
    doc = json.loads((out / "report.json").read_text())
    assert doc["pooled"]["n_omega"] == 3 and doc["pooled"]["tail_gap"] == pytest.approx(0.3)
    md = (out / "report.md").read_text()
    assert "Eq. 1" in md and "Table 1" in md and "command-to-motion" in md
    assert (out / "local_trajectory.png").stat().st_size > 1000
    assert "Tail Gap 0.3000 rad (n(Omega) 3)" in capsys.readouterr().out


def test_report_names_a_bad_run_directory(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "run directory not found" in capsys.readouterr().err
