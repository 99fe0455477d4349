"""Offline evaluation: metric arithmetic, ALOHA forward kinematics, velocity-field statistics,
and `rtvla offline` end to end on a checkpoint and a LeRobot dataset made in the test."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import torch
import yaml

from rtvla.cli.main import main
from rtvla.datasets import LeRobotDataset, LeRobotWriter
from rtvla.evaluation.config import OfflineConfig
from rtvla.evaluation.fk import AlohaFK, rotation_error_deg, tcp_errors
from rtvla.evaluation.metrics import ActionLayout, gripper_metrics, joint_metrics, tcp_metrics
from rtvla.evaluation.offline import select_episodes, select_windows
from rtvla.evaluation.velocity_field import RecordingSampler, rms_and_angles, summarize
from rtvla.plugins.factory import build_sampler
from rtvla.robots.mujoco_aloha.scene import START_ACTION
from rtvla.training.synthetic import generate_episodes
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401
from tests.test_training import small_config

ARM = [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]


@pytest.fixture(scope="module")
def fk() -> AlohaFK:
    return AlohaFK()


# --- joint and gripper metrics ---------------------------------------------------------


def test_joint_metrics_on_hand_made_errors():
    ref = np.zeros((5, 14))
    pred = np.zeros((5, 14))
    # errors on arm joints: 20 values 0.01 * (1..20) spread over frames and joints
    errs = 0.01 * np.arange(1, 21, dtype=np.float64)
    flat = pred[:, ARM].reshape(-1)
    flat[:20] = errs * np.where(np.arange(20) % 2, 1, -1)  # signs must not matter
    pred[:, ARM] = flat.reshape(5, 12)
    pred[:, 6] = 0.5  # grippers are not joints
    pred[:, 13] = -0.25
    m = joint_metrics(pred, ref)
    all_err = np.concatenate([errs, np.zeros(40)])
    assert m["joint_mae"] == pytest.approx(all_err.mean())
    assert m["joint_rmse"] == pytest.approx(np.sqrt((all_err**2).mean()))
    assert m["joint_p95"] == pytest.approx(np.percentile(all_err, 95))
    assert m["joint_max"] == pytest.approx(0.20)
    assert len(m["joint_mae_per_joint"]) == 12
    assert sum(m["joint_mae_per_joint"]) / 12 == pytest.approx(m["joint_mae"])
    g = gripper_metrics(pred, ref)
    assert g == {"gripper_mae_left": pytest.approx(0.5), "gripper_mae_right": pytest.approx(0.25)}


def test_joint_metrics_known_values_small():
    ref = np.zeros((2, 14))
    pred = ref.copy()
    pred[0, 0] = 0.3  # one error of 0.3 rad among 24 joint values
    pred[1, 12] = -0.1
    m = joint_metrics(pred, ref)
    assert m["joint_mae"] == pytest.approx(0.4 / 24)
    assert m["joint_rmse"] == pytest.approx(np.sqrt((0.09 + 0.01) / 24))
    assert m["joint_max"] == pytest.approx(0.3)
    assert m["joint_mae_per_joint"][0] == pytest.approx(0.15)
    assert m["joint_mae_per_joint"][11] == pytest.approx(0.05)


def test_metrics_reject_bad_shapes_and_layouts():
    with pytest.raises(ValueError, match="must both be"):
        joint_metrics(np.zeros((3, 14)), np.zeros((2, 14)))
    with pytest.raises(ValueError, match="outside the 4-D"):
        joint_metrics(np.zeros((3, 4)), np.zeros((3, 4)))
    custom = ActionLayout(arm_joints=(0, 1), grippers={"only": 3})
    m = joint_metrics(np.ones((3, 4)), np.zeros((3, 4)), custom)
    assert m["joint_mae"] == 1.0
    assert gripper_metrics(np.ones((3, 4)), np.zeros((3, 4)), custom) == {"gripper_mae_only": 1.0}


# --- forward kinematics ------------------------------------------------------------------


def test_tcp_error_is_zero_for_identical_joints_and_grows_with_a_perturbation(fk):
    q = np.tile(START_ACTION, (3, 1))
    q[:, 6] = q[:, 13] = 0.5
    m = tcp_metrics(fk, q, q)
    assert all(v == pytest.approx(0.0, abs=1e-9) for v in m.values()), m
    pred = q.copy()
    pred[:, 1] += 0.05  # left shoulder only
    m = tcp_metrics(fk, pred, q)
    assert m["tcp_trans_mm_left"] > 5.0 and m["tcp_rot_deg_left"] == pytest.approx(
        np.degrees(0.05), rel=1e-6
    )  # shoulder pitch is a rotation about one axis: the geodesic angle is exactly 0.05 rad
    assert m["tcp_trans_mm_right"] == pytest.approx(0.0, abs=1e-9)
    assert m["tcp_rot_deg_right"] == pytest.approx(0.0, abs=1e-9)


def test_tcp_is_the_finger_midpoint_whatever_the_gripper_opening(fk):
    q = START_ACTION.copy()
    q[6] = 0.0
    open_ = q.copy()
    open_[6] = 1.0
    trans, rot = tcp_errors(fk.poses(q), fk.poses(open_))
    assert trans.max() < 1e-9 and rot.max() < 1e-6
    # and the fingers did move apart: the slides are set from the gripper command
    fk.set_joints(open_)
    mujoco.mj_kinematics(fk.model, fk.data)
    l_id, r_id = fk.finger_bodies[0, 0], fk.finger_bodies[1, 0]
    gap = np.linalg.norm(fk.data.xpos[l_id] - fk.data.xpos[r_id])
    assert gap == pytest.approx(2 * 0.058, abs=1e-6)


def test_wrist_rotate_turns_the_tcp_in_place(fk):
    """The TCP lies on the wrist_rotate axis: turning it rotates the frame, not the point."""
    q = START_ACTION.copy()
    turned = q.copy()
    turned[12] += 0.3  # right wrist_rotate
    trans, rot = tcp_errors(fk.poses(q), fk.poses(turned))
    assert trans[0, 1] < 1e-6 and rot[0, 1] == pytest.approx(np.degrees(0.3), rel=1e-6)
    assert trans[0, 0] == 0.0 and rot[0, 0] == 0.0


def test_waist_rotation_moves_the_tcp_on_a_circle(fk):
    """A pure waist turn by a: the TCP moves by the chord 2 r sin(a/2) around the waist axis."""
    q = START_ACTION.copy()
    turned = q.copy()
    turned[0] += 0.2
    p0, p1 = fk.poses(q).position[0, 0], fk.poses(turned).position[0, 0]
    base = fk.data.xpos[fk.model.body("vx300s_left/shoulder_link").id]
    radius = np.linalg.norm((p0 - base)[:2])
    assert np.linalg.norm(p1 - p0) == pytest.approx(2 * radius * np.sin(0.1), rel=1e-6)
    assert p1[2] == pytest.approx(p0[2])


def test_rotation_error_is_the_geodesic_angle():
    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    assert rotation_error_deg(rz(0.1), rz(0.4)) == pytest.approx(np.degrees(0.3))
    assert rotation_error_deg(rz(0.0), rz(np.pi)) == pytest.approx(180.0)
    assert rotation_error_deg(np.eye(3), np.eye(3)) == 0.0


def test_fk_rejects_bad_vectors(fk):
    with pytest.raises(ValueError, match=r"\(N, 14\)"):
        fk.poses(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        fk.poses(np.full(14, np.nan))


# --- velocity field ----------------------------------------------------------------------


def test_rms_and_angles_by_hand():
    v1 = np.zeros((2, 3))
    v1[0, 0] = 2.0
    v2 = np.zeros((2, 3))
    v2[0, 0] = 1.0
    v2[1, 1] = 1.0  # 45 degrees from v1
    v3 = -v2
    r, theta = rms_and_angles([v1, v2, v3])
    np.testing.assert_allclose(r, [2 / np.sqrt(6), np.sqrt(2) / np.sqrt(6), np.sqrt(2 / 6)])
    np.testing.assert_allclose(theta, [45.0, 180.0])
    s = summarize([[v1, v2, v3], [v1, v1, v1]])
    assert s["steps"] == 3 and s["windows"] == 2
    np.testing.assert_allclose(s["theta_deg_mean"], [22.5, 90.0])
    with pytest.raises(ValueError, match="different numbers of steps"):
        summarize([[v1, v2], [v1]])


def test_recording_sampler_records_each_euler_velocity():
    inner = build_sampler("euler", {"steps": 4})
    rec = RecordingSampler(inner)
    assert rec.nfe == 4 and rec.steps() == inner.steps()

    def velocity(x, t, s):
        return x * 0 + torch.tensor(t)  # v = t everywhere

    x1 = torch.zeros(1, 3, 2)
    out = rec.sample(velocity, x1)
    assert len(rec.calls) == 1 and len(rec.calls[0]) == 4
    assert [float(v[0, 0]) for v in rec.calls[0]] == [1.0, 0.75, 0.5, 0.25]
    # integrating v = t from 1 to 0 with 4 Euler steps: -(1 + .75 + .5 + .25) / 4
    assert float(out[0, 0, 0]) == pytest.approx(-0.625)


# --- selection ---------------------------------------------------------------------------


def test_episode_and_window_selection():
    cfg = OfflineConfig(checkpoint="c", dataset="d", samplers=[{"name": "euler"}])
    eps, how = select_episodes(cfg, [0, 1, 2, 3], {"dataset": {"val_episodes": 2}})
    assert (
        eps == [2, 3] and "but the checkpoint was trained on" in how
    )  # the split may not be this data's
    same = {"dataset": {"val_episodes": 1, "kind": "lerobot", "root": "d"}}
    assert select_episodes(cfg, [0, 1, 2, 3], same) == ([3], "last 1 (checkpoint val_episodes)")
    # a checkpoint that records its held-out episodes (one per condition) is evaluated on them
    recorded = select_episodes(cfg, [0, 1, 2, 3], same, held_out_episodes=[1, 3])
    assert recorded == ([1, 3], "the checkpoint's held-out episodes")
    other = {"dataset": {"val_episodes": 1, "kind": "lerobot", "root": "elsewhere"}}
    assert select_episodes(cfg, [0, 1, 2, 3], other, held_out_episodes=[1, 3])[0] == [3]
    with pytest.raises(ValueError, match="no held-out episodes"):
        select_episodes(cfg, [0, 1], {})
    cfg = cfg.model_copy(update={"episodes": [1, 7]})
    with pytest.raises(ValueError, match=r"episodes \[7\] are not in the dataset"):
        select_episodes(cfg, [0, 1, 2], {})
    w = select_windows({3: 4, 5: 2}, None)
    assert w == [(3, 0), (3, 1), (3, 2), (3, 3), (5, 0), (5, 1)]
    assert select_windows({3: 4, 5: 2}, 3) == [(3, 0), (3, 2), (5, 1)]
    # the first frames of every episode (a multimodal expert's mode is not yet in the state)
    assert select_windows({3: 4, 5: 2}, 3, start_frames=3) == [
        (3, 0),
        (3, 1),
        (3, 2),
        (5, 0),
        (5, 1),
    ]


def test_config_errors_name_the_problem():
    base = {"checkpoint": "c", "dataset": "d"}
    with pytest.raises(ValueError, match="duplicate labels"):
        OfflineConfig(**base, samplers=[{"name": "euler"}, {"name": "euler"}])
    with pytest.raises(ValueError, match="either episodes or held_out"):
        OfflineConfig(**base, samplers=[{"name": "euler"}], episodes=[0], held_out=1)
    with pytest.raises(ValueError, match="reference 'x'"):
        OfflineConfig(**base, samplers=[{"name": "euler"}], reference="x")
    with open("configs/offline_transfer_cube.yaml") as f:
        shipped = OfflineConfig.model_validate(yaml.safe_load(f))
    assert [s.display for s in shipped.samplers] == ["euler10", "uniform2", "two_stage"]


# --- end to end ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_setup(tmp_path_factory):
    """A 14-D LeRobot dataset with a camera and a checkpoint trained on it for a few steps."""
    root = tmp_path_factory.mktemp("offline")
    source = generate_episodes(4, length=30, dim=14, cameras=("top",), image_size=16, seed=3)
    writer = LeRobotWriter(
        root / "ds",
        fps=50,
        robot_type="aloha",
        features={"observation.state": (14,), "action": (14,)},
        cameras=["top"],
        image_shape=(16, 16, 3),
    )
    for i in range(source.num_episodes):
        ep = source.episode(i)
        writer.add_episode(frames={k: v for k, v in ep.items() if k != "task"}, task=ep["task"])
    writer.finalize()
    cfg = small_config(
        root / "train",
        steps=6,
        dataset={"kind": "lerobot", "root": str(root / "ds"), "val_episodes": 1},
        model=tiny_config(action_dim=14, state_dim=14, cameras=["top"]).model_dump(),
    )
    with torch.random.fork_rng(devices=[]):
        result = Trainer(cfg).run()
    return root, result.checkpoint, source


def offline_yaml(root, ckpt, **extra) -> str:
    raw = {
        "name": "tiny",
        "checkpoint": str(ckpt),
        "dataset": str(root / "ds"),
        "windows": 12,
        "samplers": [
            {"name": "euler", "params": {"steps": 10}, "label": "euler10"},
            {"name": "uniform2"},
            {"name": "two_stage"},
        ],
        "velocity_field": {"steps": 10, "windows": 4},
        "out_dir": str(root / "out"),
        "progress": False,
    }
    raw.update(extra)
    path = root / "offline.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


SAMPLER_KEYS = {
    "sampler",
    "params",
    "nfe",
    "joint_mae",
    "joint_rmse",
    "joint_p95",
    "joint_max",
    "joint_mae_per_joint",
    "gripper_mae_left",
    "gripper_mae_right",
    "tcp_trans_mm_left",
    "tcp_trans_mm_right",
    "tcp_rot_deg_left",
    "tcp_rot_deg_right",
    "infer_ms_mean",
    "infer_ms_median",
    "timed_calls",
    "joint_mae_ratio",
    "speedup",
}


def test_offline_command_end_to_end(tiny_setup, capsys):
    root, ckpt, _ = tiny_setup
    assert main(["offline", offline_yaml(root, ckpt)]) == 0
    out = capsys.readouterr().out
    for label in ("euler10", "uniform2", "two_stage"):
        assert label in out
    assert "MAE rad" in out and "TCP L mm" in out and "theta_k" in out
    report = json.loads((root / "out" / "offline.json").read_text())
    assert report["episodes"] == [3]  # the checkpoint's held-out episode
    assert report["windows"] == 12 and report["compared_actions"] == 12
    for label in ("euler10", "uniform2", "two_stage"):
        m = report["samplers"][label]
        assert set(m) == SAMPLER_KEYS, set(m) ^ SAMPLER_KEYS
        assert m["timed_calls"] == 11 and m["infer_ms_mean"] > 0
        assert 0 < m["joint_mae"] <= m["joint_rmse"] <= m["joint_max"]
        assert m["joint_p95"] <= m["joint_max"]
        assert m["tcp_trans_mm_left"] > 0 and m["tcp_rot_deg_right"] > 0
    assert [report["samplers"][k]["nfe"] for k in ("euler10", "uniform2", "two_stage")] == [
        10,
        2,
        2,
    ]
    assert report["samplers"]["euler10"]["joint_mae_ratio"] == 1.0
    vf = report["velocity_field"]
    assert vf["steps"] == 10 and vf["windows"] == 4
    assert len(vf["r_mean"]) == 10 and len(vf["theta_deg_mean"]) == 9
    assert all(r > 0 for r in vf["r_mean"]) and all(0 <= a <= 180 for a in vf["theta_deg_mean"])
    png = root / "out" / "velocity_field.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def episode_2_evaluator(root, ckpt, windows: int, out: str, **patch):
    """An evaluator on held-out episode 2, no FK, no velocity field; `patch` sets more keys."""
    from rtvla.evaluation.offline import OfflineEvaluator

    path = offline_yaml(root, ckpt, windows=windows, episodes=[2], fk=None, out_dir=str(root / out))
    with open(path) as f:
        raw = yaml.safe_load(f)
    raw["velocity_field"]["enabled"] = False
    raw.update(patch)
    return OfflineEvaluator(OfflineConfig.model_validate(raw))


def test_offline_metrics_match_a_direct_computation(tiny_setup):
    """The reported MAE is the one computed from the policy's own chunk[0] on those frames."""
    from rtvla.core.types import PolicyRequest, RequestPlan

    root, ckpt, source = tiny_setup
    ev = episode_2_evaluator(root, ckpt, windows=5, out="o2")
    result = ev.run()
    policy = ev.policies["two_stage"]
    ep = LeRobotDataset(root / "ds").episode(2)  # decoded video frames, not the originals
    np.testing.assert_array_equal(ep["action"], source.episode(2)["action"])
    preds, refs = [], []
    for w, (e, t) in enumerate(ev.windows):
        assert e == 2
        reply = policy.infer(
            PolicyRequest(
                request_id=0,
                state=np.array(ep["observation.state"][t], dtype=np.float64),
                images={"top": ep["observation.images.top"][t]},
                prompt=ep["task"],
                plan=RequestPlan(delay=0, horizon=8),
                noise_seed=w,  # seed 0: the window index
            )
        )
        preds.append(reply.actions[0])
        refs.append(ep["action"][t])
    err = np.abs(np.array(preds) - np.array(refs))[:, ARM]
    m = result.report["samplers"]["two_stage"]
    assert m["joint_mae"] == pytest.approx(err.mean(), rel=1e-5)
    assert m["joint_max"] == pytest.approx(err.max(), rel=1e-5)
    assert "tcp_trans_mm_left" not in m and "velocity_field" not in result.report


def test_sampling_spread_splits_the_error_into_bias_and_draw_variation(tiny_setup):
    """Spread numbers equal a direct computation from the policy's draws on those frames."""
    from dataclasses import replace

    from rtvla.evaluation.spread import spread_seed

    root, ckpt, _ = tiny_setup
    spread = {"enabled": True, "draws": 3, "windows": 2}
    ev = episode_2_evaluator(root, ckpt, windows=4, out="o3", spread=spread)
    captured = []
    original = ev.add_spread

    def recording_add_spread(request, ref, window):
        captured.append((request, ref, window))
        original(request, ref, window)

    ev.add_spread = recording_add_spread
    result = ev.run()
    spread = result.report["spread"]
    assert spread["draws"] == 3 and spread["windows"] == 2 == len(captured)
    policy = ev.policies["euler10"]
    single, bias, var = [], [], []
    for request, ref, w in captured:
        draws = np.stack(
            [
                policy.infer(replace(request, noise_seed=spread_seed(0, w, j))).actions[:1]
                for j in range(3)
            ]
        )[..., ARM]
        mean = draws.mean(axis=0)
        single.append(np.abs(draws - ref[:, ARM]).mean())
        bias.append(np.abs(mean - ref[:, ARM]).mean())
        var.append(np.abs(draws - mean).mean())
    s = spread["samplers"]["euler10"]
    assert s["single_mae"] == pytest.approx(np.mean(single), rel=1e-6)
    assert s["seed_mean_mae"] == pytest.approx(np.mean(bias), rel=1e-6)
    assert s["spread"] == pytest.approx(np.mean(var), rel=1e-6) and s["spread"] > 0
    assert s["seed_mean_mae"] <= s["single_mae"]  # the mean of draws is never further off
    assert set(spread["samplers"]) == {"euler10", "uniform2", "two_stage"}


def test_offline_command_reports_bad_input(tiny_setup, capsys):
    root, ckpt, _ = tiny_setup
    assert main(["offline", offline_yaml(root, ckpt, episodes=[9])]) == 2
    assert "episodes [9] are not in the dataset" in capsys.readouterr().err
    assert main(["offline", offline_yaml(root, ckpt, samplers=[{"name": "nope"}])]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["offline", offline_yaml(root, ckpt), "--checkpoint", str(root / "x.pt")]) == 2
    assert "checkpoint not found" in capsys.readouterr().err


def test_several_actions_per_window_stop_at_the_episode_end(tiny_setup):
    from rtvla.evaluation.offline import OfflineEvaluator

    root, ckpt, _ = tiny_setup
    path = offline_yaml(
        root, ckpt, windows=None, actions_per_window=3, fk=None, out_dir=str(root / "o3")
    )
    with open(path) as f:
        raw = yaml.safe_load(f)
    raw["velocity_field"]["enabled"] = False
    raw["samplers"] = [{"name": "uniform2"}]
    report = OfflineEvaluator(OfflineConfig.model_validate(raw)).run().report
    assert report["windows"] == 30  # every frame of the held-out episode
    assert report["compared_actions"] == 28 * 3 + 2 + 1
    raw["actions_per_window"] = 9
    with pytest.raises(ValueError, match="exceeds the chunk length 8"):
        OfflineEvaluator(OfflineConfig.model_validate(raw))


def test_offline_requests_carry_the_recorded_object_poses():
    """A state + object-pose checkpoint reads the poses the dataset recorded, as a robot's
    extras, so offline evaluation sees what the policy saw online."""
    from rtvla.evaluation.offline import recorded_extras

    poses = np.arange(14, dtype=np.float32).reshape(2, 7)
    data = {"observation.state": np.zeros((2, 14)), "observation.environment_state": poses}
    extras = recorded_extras(data, 1)
    np.testing.assert_array_equal(extras["object_poses"], poses[1])
    assert recorded_extras({"observation.state": np.zeros((2, 14))}, 0) == {}
