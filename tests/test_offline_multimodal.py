"""Integration error against the model's own ODE solution and mode coverage (issue 14): the
arithmetic on fields and demonstrations where the answer is known, then `rtvla offline` end to
end on a small bimodal dataset and a checkpoint trained on it in the test."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import yaml

from rtvla.cli.main import main
from rtvla.datasets import LeRobotWriter
from rtvla.evaluation.integration_error import (
    IntegrationAccumulator,
    LocalGridParams,
    LocalVelocityGrid,
    chunk_error,
)
from rtvla.evaluation.mode_coverage import ModeCoverage, ModePool
from rtvla.flow.integrate import integrate, uniform_steps
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401
from tests.test_training import small_config

# --- integration error on a field with a known solution --------------------------------


def _solve(steps, x1):
    """dx/dt = x from t = 1 to 0 (local velocity; s is ignored): x_0 = x1 / e exactly."""
    return integrate(lambda x, t, s: x, x1, steps)


def test_integration_error_against_euler100_on_a_known_field():
    x1 = np.random.default_rng(0).normal(size=(3, 8, 4))  # 3 draws of an (8, 4) chunk
    ref = _solve(uniform_steps(100), x1)
    np.testing.assert_allclose(ref, x1 * 0.99**100)
    local = LocalVelocityGrid(LocalGridParams(tau=0.3, clip=None))
    assert [s.as_tuple() for s in local.steps()] == [(1.0, 1.0, 0.3), (0.3, 0.3, 0.0)]
    chunks = {
        "euler2": _solve(uniform_steps(2), x1),  # x1 (1 - 1/2)^2
        "euler10": _solve(uniform_steps(10), x1),
        "local_v": _solve(local.steps(), x1),  # x1 * 0.3 * 0.7
        "euler200": _solve(uniform_steps(200), x1),
    }
    acc = IntegrationAccumulator(scale=np.full(4, 2.0), reference="euler100")
    acc.add(7, chunks, ref)
    s = acc.summarize(draws=3)
    mean_abs = np.abs(x1).mean() / 2.0  # the scale divides every dimension
    for label, factor in [
        ("euler2", 0.25),
        ("euler10", 0.9**10),
        ("local_v", 0.21),
        ("euler200", 0.995**200),
    ]:
        want = abs(factor - 0.99**100) * mean_abs
        assert s["samplers"][label]["mean"] == pytest.approx(want, rel=1e-9), label
        assert s["samplers"][label]["per_frame"] == [pytest.approx(want, rel=1e-9)]
    assert s["frames"] == [7] and s["windows"] == 1 and s["draws"] == 3
    # a straight field (Euler is exact at any NFE): every sampler's error is zero
    target = np.ones((8, 4))
    straight = integrate(lambda x, t, s: (x - target) / max(t, 1e-9), x1[0], uniform_steps(2))
    assert chunk_error(straight, target, np.ones(4)) == pytest.approx(0.0, abs=1e-12)


def test_chunk_error_rejects_bad_shapes():
    with pytest.raises(ValueError, match="must be"):
        chunk_error(np.zeros((3, 2)), np.zeros((3, 3)), np.ones(2))
    with pytest.raises(ValueError, match="positive"):
        chunk_error(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(2))


# --- mode coverage on hand-made demonstrations -------------------------------------------

H, D = 4, 2


def _pool():
    """Four episodes, two per mode, identical states; mode 0 acts +1 from frame 5, mode 1
    acts -1 from frame 5 (before that both hold 0: not multimodal)."""
    episodes = {}
    for i in range(4):
        mode = i % 2
        states = np.tile(np.arange(20, dtype=np.float64)[:, None], (1, 3))
        actions = np.zeros((20, D))
        actions[5:] = 1.0 if mode == 0 else -1.0
        episodes[i] = (mode, states, actions)
    return ModePool(episodes, horizon=H)


def test_mode_references_come_from_other_episodes_of_each_mode():
    pool = _pool()
    refs = pool.references(np.full(3, 10.0), exclude=0)
    np.testing.assert_array_equal(refs[0], np.ones((H, D)))
    np.testing.assert_array_equal(refs[1], -np.ones((H, D)))
    assert pool.data_freq == {0: 0.5, 1: 0.5}
    with pytest.raises(ValueError, match="at least two modes"):
        ModePool({0: (0, np.zeros((3, 1)), np.zeros((3, 1)))}, horizon=2)


def test_coverage_counts_collapse_coverage_and_between():
    pool = _pool()
    cov = ModeCoverage(pool, min_gap=0.2, between=0.25)
    assert cov.frame(np.zeros(3), episode=0) is None  # frame 0: both modes hold still
    up, down, mid = np.ones((H, D)), -np.ones((H, D)), np.zeros((H, D))
    for episode, state in [(0, 10.0), (1, 12.0)]:  # one frame of each mode
        refs = cov.frame(np.full(3, state), episode)
        assert refs is not None
        mode = episode % 2
        cov.add("collapsed", np.stack([up] * 4), refs, mode)
        cov.add("faithful", np.stack([up, down, up, down]), refs, mode)
        cov.add("mean", np.stack([mid + 0.01] * 4), refs, mode)
    s = cov.summarize(draws=4)
    assert s["frames"] == 2 and s["skipped_unimodal"] == 1
    # distances are in action-std units: the actions' std is sqrt(15/20) (5 of 20 frames at 0)
    assert s["gap_mean"] == pytest.approx(2.0 / math.sqrt(0.75))
    c, f, m = (s["samplers"][k] for k in ("collapsed", "faithful", "mean"))
    assert c["covered"] == 0.0 and c["on_mode"] == 1.0 and c["match"] == 0.5
    assert c["sampled_freq"] == {"0": 1.0, "1": 0.0}
    assert f["covered"] == 1.0 and f["match"] == 0.5 and f["sampled_freq"] == {"0": 0.5, "1": 0.5}
    # the mean of the modes is nearest mode 0 by a hair but lies between them (0.5 x gap away)
    assert m["on_mode"] == 0.0 and m["covered"] == 0.0


# --- end to end --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bimodal_setup(tmp_path_factory):
    """Six 4-D episodes: the same state ramp, actions +a or -a by the episode's mode (in the
    metadata), and a checkpoint trained on them for a few steps."""
    root = tmp_path_factory.mktemp("bimodal")
    writer = LeRobotWriter(
        root / "ds", fps=50, robot_type="toy", features={"observation.state": (4,), "action": (4,)}
    )
    rng = np.random.default_rng(1)
    for i in range(6):
        mode = i % 2
        t = np.linspace(0, 1, 40, dtype=np.float32)[:, None]
        state = np.tile(t, (1, 4)) + rng.normal(0, 0.01, (40, 4)).astype(np.float32)
        action = (1 if mode == 0 else -1) * np.tile(t, (1, 4)) * np.array([1, 2, 1, 0.5])
        frames = {
            "observation.state": state,
            "action": action.astype(np.float32),
            "timestamp": np.arange(40, dtype=np.float32) / 50,
        }
        writer.add_episode(frames, task="toy", metadata={"mode": mode, "seed": i})
    writer.finalize()
    cfg = small_config(
        root / "train",
        objective="two_stage",
        steps=6,
        dataset={"kind": "lerobot", "root": str(root / "ds"), "val_episodes": 2},
        model=tiny_config(action_dim=4, state_dim=4).model_dump(),
    )
    with torch.random.fork_rng(devices=[]):
        result = Trainer(cfg).run()
    return root, result.checkpoint


def _yaml(root, ckpt, **extra) -> str:
    raw = {
        "name": "bimodal",
        "checkpoint": str(ckpt),
        "dataset": str(root / "ds"),
        "windows": 6,
        "samplers": [
            {"name": "euler", "params": {"steps": 10}, "label": "euler10"},
            {"name": "euler", "params": {"steps": 2}, "label": "euler2"},
            {"name": "two_stage"},
        ],
        "velocity_field": {"enabled": False},
        "fk": None,
        "layout": {"arm_joints": [0, 1, 2], "grippers": {"g": 3}},
        "integration": {
            "enabled": True,
            "reference_steps": 20,
            "check_steps": 40,
            "windows": 3,
            "draws": 2,
        },
        "modes": {"enabled": True, "windows": 4, "draws": 4, "min_gap": 0.0},
        "out_dir": str(root / "out"),
        "progress": False,
    }
    raw.update(extra)
    path = root / "offline.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def test_offline_reports_integration_error_and_mode_coverage(bimodal_setup, capsys):
    root, ckpt = bimodal_setup
    assert main(["offline", _yaml(root, ckpt)]) == 0
    out = capsys.readouterr().out
    assert "integration error vs euler20" in out and "mode coverage over" in out
    report = json.loads((root / "out" / "offline.json").read_text())
    ie = report["integration"]
    assert ie["reference"] == "euler20" and ie["windows"] == 3 and ie["draws"] == 2
    rows = ie["samplers"]
    assert set(rows) == {"euler10", "euler2", "two_stage", "euler40 (check)", "two_stage local-v"}
    for m in rows.values():
        assert len(m["per_frame"]) == 3 and 0 <= m["median"] <= m["max"]
        assert math.isfinite(m["mean"])
    # more steps on the same noise converge to the reference: Euler-40 is nearest, Euler-2 far
    assert rows["euler40 (check)"]["mean"] < rows["euler10"]["mean"] < rows["euler2"]["mean"]
    mc = report["mode_coverage"]
    assert mc["frames"] + mc["skipped_unimodal"] == 4 and mc["frames"] > 0
    assert mc["data_freq"] == {"0": 0.5, "1": 0.5}
    assert set(mc["samplers"]) == {"euler10", "euler2", "two_stage", "two_stage local-v"}
    for m in mc["samplers"].values():
        assert 0 <= m["covered"] <= 1 and 0 <= m["on_mode"] <= 1 and 0 <= m["match"] <= 1
        assert sum(m["sampled_freq"].values()) == pytest.approx(1.0)


def test_mode_coverage_names_a_missing_mode_column(bimodal_setup, capsys):
    root, ckpt = bimodal_setup
    path = _yaml(root, ckpt, modes={"enabled": True, "column": "handedness"})
    assert main(["offline", path]) != 0
    err = capsys.readouterr().err
    assert "'handedness'" in err and "collect_multimodal" in err


def test_offline_reports_the_energy_distance_per_sampler(bimodal_setup, capsys):
    root, ckpt = bimodal_setup
    distance = {"enabled": True, "windows": 3, "draws": 4, "references": 3}
    assert main(["offline", _yaml(root, ckpt, distance=distance)]) == 0
    out = capsys.readouterr().out
    assert "energy distance to the demonstrations, 3 frames" in out
    report = json.loads((root / "out" / "offline.json").read_text())
    ed = report["distance"]
    assert ed["windows"] == 3 and ed["draws"] == 4 and ed["references"] == 3
    assert ed["estimator"] == "u" and ed["multimodal_frames"] is not None  # modes are on
    rows = ed["samplers"]
    want = {"euler10", "euler2", "two_stage", "two_stage local-v", "demo mean (collapsed)"}
    assert set(rows) == want  # the Euler-40 check is no sampler
    for m in rows.values():
        assert len(m["per_frame"]) == 3 and all(math.isfinite(v) for v in m["per_frame"])
    # the first frames of each held-out episode instead of evenly spaced ones
    start = _yaml(root, ckpt, distance=distance, start_frames=2, windows=None)
    assert main(["offline", start]) == 0
    report = json.loads((root / "out" / "offline.json").read_text())
    assert report["start_frames"] == 2 and report["windows"] == 4  # 2 held-out episodes
    assert report["distance"]["windows"] == 3 and report["mode_coverage"]["draws"] == 4
    capsys.readouterr()
    # six episodes, each frame's own left out: five others, 6 references are too many
    path = _yaml(root, ckpt, distance={**distance, "references": 6})
    assert main(["offline", path]) != 0
    assert "distance.references=6" in capsys.readouterr().err


def test_velocity_fields_side_by_side():
    from rtvla.evaluation.velocity_field import format_side_by_side, summarize

    straight = [[np.ones((4, 2)) * (1 + 0.01 * k) for k in range(3)] for _ in range(2)]
    turning = [[np.array([[1.0, 0.0]] * 4), np.array([[1.0, 0.0]] * 4), np.array([[0.0, 1.0]] * 4)]]
    lines = format_side_by_side({"unimodal": summarize(straight), "bimodal": summarize(turning)})
    assert "unimodal 2 windows" in lines[0] and "bimodal 1 windows" in lines[0]
    rows = [line.split() for line in lines[3:]]
    assert [r[0] for r in rows] == ["1", "2", "3"]
    # k = 3: the straight field keeps its direction (0 deg), the turning one turns 90 deg
    assert float(rows[2][2]) == pytest.approx(0.0, abs=1e-3) and float(rows[2][4]) == 90.0
    with pytest.raises(ValueError, match="step counts"):
        format_side_by_side({"a": summarize(straight), "b": summarize([turning[0][:2]])})
