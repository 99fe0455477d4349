"""`rtvla calibrate`: the MuJoCo calibration scene and the estimation recover injected delays."""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import yaml

from rtvla.cli.main import main
from rtvla.evaluation.calibrate import (
    CalibrateConfig,
    acquisition_time,
    calibrate,
    comparison,
    fit_phasor,
    lag_s,
    read_code,
    truth_lag_ms,
)


def test_time_code_reads_back_and_unwraps_against_the_receipt():
    cells = np.array([[5.0, 5.0 + 10 * i] for i in range(4)])
    img = np.zeros((12, 45, 3), dtype=np.uint8)
    for i in (0, 2, 3):  # code 0b1101 = 13
        img[3:8, 3 + 10 * i : 8 + 10 * i] = 255
    assert read_code(img, cells, 4.0) == 13
    img[3:8, 13:16] = 255  # half a cell lit: unreadable, not a guess
    assert read_code(img, cells, 4.0) is None
    # code 13 of a 4-bit, 2 ms code: 0.026 s + k * 0.032 s; the latest before receipt
    assert acquisition_time(13, 0.100, 0.002, 4) == pytest.approx(0.090)


def test_phase_lag_of_a_delayed_sinusoid():
    t = np.arange(0, 4, 0.02)
    a = fit_phasor(t, np.sin(2 * np.pi * t), 1.0)
    b = fit_phasor(t, 3 + 0.5 * np.sin(2 * np.pi * (t - 0.037)), 1.0)
    assert lag_s(b, a, 1.0) == pytest.approx(0.037, abs=1e-9)


def small_config(frequencies=(2.0,), seconds=2.5, **latency) -> CalibrateConfig:
    return CalibrateConfig.model_validate(
        {
            "robot": {
                "name": "mujoco_aloha",
                "params": {"cameras": ["top"], "width": 320, "height": 240, "latency": latency},
            },
            "frequencies_hz": list(frequencies),
            "seconds_per_frequency": seconds,
            "settle_s": 0.5,
            "rest_s": 0.6,
            "static_s": 1.0,
        }
    )


def check_recovered(cfg: CalibrateConfig, tol_ms: float = 2.0) -> list[dict]:
    result, rec = calibrate(cfg, truth=True)
    rows = comparison(result, cfg, None, truth_lag_ms(rec, cfg))
    for r in rows:
        assert r["error_ms"] is not None, r
        assert abs(r["error_ms"]) < tol_ms, r
    assert result["offsets_ms"]["state"] == pytest.approx(result["components"]["proprio"]["mean"])
    return rows


def test_calibration_recovers_the_default_latencies_top_camera():
    rows = check_recovered(small_config())
    names = [r["component"] for r in rows]
    assert "camera timestamp offset top" in names and "proprioceptive feedback" in names
    assert sum(n.startswith("command-to-motion") for n in names) == 1


@pytest.mark.slow
@pytest.mark.parametrize("config", ["configs/calibrate.yaml", "configs/calibrate_other.yaml"])
def test_calibration_recovers_injected_delays_on_every_camera(config):
    """The acceptance table: defaults and another injected set, all three cameras."""
    cfg = CalibrateConfig.model_validate(yaml.safe_load(Path(config).read_text()))
    rows = check_recovered(cfg)
    assert len(rows) == 3 + 3 + 1 + 3


def test_calibrate_command_writes_the_offsets_file(tmp_path, capsys):
    cfg = small_config(seconds=1.5).model_dump()
    path = tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--out", str(out), "--no-servo-reference"]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    assert set(doc["offsets_ms"]) == {"state", "top"}
    assert doc["offsets_ms"]["top"] == pytest.approx(17.7, abs=2.0)
    assert doc["components"]["camera_readout"]["top"]["std"] > 0
    assert "| command-to-motion at 2 Hz |" in (out / "calibration.md").read_text()
    assert "offsets_ms" in capsys.readouterr().out


def test_calibration_refuses_a_robot_without_a_calibration_scene():
    cfg = CalibrateConfig.model_validate({"robot": {"name": "kinematic"}})
    with pytest.raises(ValueError, match="only mujoco_aloha has a calibration scene"):
        calibrate(cfg)
