"""Appending to a dataset (LeRobot's `resume`), camera quantile stats, LeRobot's columns."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rtvla.datasets import LeRobotDataset, LeRobotWriter, layout
from rtvla.datasets.stats import QUANTILES, image_stats

FEATURES = {"observation.state": (3,), "action": (3,)}
SHAPE = (16, 24, 3)
STATS = ("min", "max", "mean", "std", "count", *QUANTILES)


def episode(i: int, n: int = 12) -> dict:
    rng = np.random.default_rng(i)
    x = (i + rng.normal(0, 1, (n, 3))).astype(np.float32)
    yy = np.arange(SHAPE[0])[None, :, None, None]
    img = np.broadcast_to(
        (yy * 8 + 40 * i + 5 * np.arange(n)[:, None, None, None]) % 256, (n, *SHAPE)
    ).astype(np.uint8)
    return {"observation.state": x, "action": x + 1, "observation.images.top": img.copy()}


def writer(root, **kw) -> LeRobotWriter:
    return LeRobotWriter(
        root, fps=10, robot_type="t", features=FEATURES, cameras=["top"], image_shape=SHAPE, **kw
    )


def record(root, episodes, **kw) -> LeRobotWriter:
    w = writer(root, **kw)
    for i in episodes:
        w.add_episode(episode(i), task=f"task {i % 2}", metadata={"seed": i, "success": True})
    w.finalize()
    return w


def meta_rows(root) -> list[dict]:
    files = sorted((root / layout.EPISODES_DIR).glob("*/*.parquet"))
    return pa.concat_tables([pq.read_table(p) for p in files]).to_pylist()


def test_resume_appends_episodes_that_read_back_exactly(tmp_path):
    root = tmp_path / "ds"
    record(root, [0, 1, 2])
    w = record(root, [3, 4], resume=True)
    assert w.resumed_episodes == 3
    ds = LeRobotDataset(root)
    assert ds.episode_indices == [0, 1, 2, 3, 4] and ds.num_frames == 60
    for i in range(5):
        ep = ds.episode(i)
        want = episode(i)
        np.testing.assert_array_equal(ep["action"], want["action"])
        assert ep["task"] == f"task {i % 2}"
        diff = np.abs(ep["observation.images.top"].astype(int) - want["observation.images.top"])
        assert diff.mean() < 2  # the episode's own frames (lossy video)
        meta = ds.episode_meta(i)
        assert meta["seed"] == i and meta["success"] is True
    assert ds.tasks == ["task 0", "task 1"]
    assert sorted(p.name for p in (root / "data").glob("*/*.parquet")) == [
        "file-000.parquet",
        "file-001.parquet",
    ]
    stats = json.loads((root / layout.STATS_PATH).read_text())
    assert stats["action"]["count"] == [60]
    all_actions = np.concatenate([episode(i)["action"] for i in range(5)])
    np.testing.assert_allclose(stats["action"]["mean"], all_actions.mean(0), rtol=1e-6)
    info = json.loads((root / layout.INFO_PATH).read_text())
    assert info["total_episodes"] == 5 and info["splits"] == {"train": "0:5"}


def test_every_meta_row_has_lerobots_columns_and_camera_quantiles(tmp_path):
    """LeRobot appends rows with stats/<feature>/{min..q99} for every feature, images
    included, and loads meta/episodes as one table: our rows must have exactly those."""
    root = tmp_path / "ds"
    record(root, [0, 1])
    info = json.loads((root / layout.INFO_PATH).read_text())
    assert info["features"]["observation.images.top"]["info"]["is_depth_map"] is False
    assert "video.is_depth_map" not in info["features"]["observation.images.top"]["info"]
    rows = meta_rows(root)
    for row in rows:
        stat_cols = {k for k in row if k.startswith("stats/")}
        assert stat_cols == {f"stats/{f}/{s}" for f in info["features"] for s in STATS}
        extra = [k for k in row if not k.startswith(layout.EPISODE_COLUMN_PREFIXES)]
        assert sorted(extra) == sorted(layout.EPISODE_COLUMNS)  # no rtvla columns in there
        assert np.asarray(row["stats/observation.images.top/q50"]).shape == (3, 1, 1)
    stats = json.loads((root / layout.STATS_PATH).read_text())
    for q in QUANTILES:
        assert np.asarray(stats["observation.images.top"][q]).shape == (3, 1, 1)


def test_image_quantiles_are_the_sampled_pixels_quantiles():
    frames = episode(3, n=20)["observation.images.top"]
    s = image_stats(frames, max_samples=100)
    pixels = frames.reshape(-1, 3).astype(np.float64)
    for name, q in QUANTILES.items():
        np.testing.assert_allclose(s[name].reshape(3), np.quantile(pixels, q, axis=0) / 255)
    assert (s["q01"] <= s["q50"]).all() and (s["q50"] <= s["q99"]).all()


def test_resume_fills_quantiles_and_moves_extra_columns_of_older_datasets(tmp_path):
    """A dataset written before: no camera quantiles, rtvla columns inside meta/episodes."""
    root = tmp_path / "ds"
    record(root, [0, 1])
    (root / layout.EPISODE_EXTRAS_PATH).unlink()
    path = next((root / layout.EPISODES_DIR).glob("*/*.parquet"))
    table = pq.read_table(path)
    keep = [
        c
        for c in table.column_names
        if not (c.startswith("stats/observation.images") and c.split("/")[-1] in QUANTILES)
    ]
    table = table.select(keep).append_column("success", pa.array([True, False]))
    pq.write_table(table, path)
    record(root, [2], resume=True)
    rows = meta_rows(root)
    assert all(
        f"stats/observation.images.top/{q}" in r
        and r[f"stats/observation.images.top/{q}"] is not None
        for r in rows
        for q in QUANTILES
    )
    assert all("success" not in r for r in rows)
    ds = LeRobotDataset(root)
    assert [ds.episode_meta(i)["success"] for i in range(3)] == [True, False, True]


def test_resume_refuses_what_would_make_the_dataset_inconsistent(tmp_path):
    root = tmp_path / "ds"
    with pytest.raises(FileNotFoundError, match=r"cannot resume .* does not exist"):
        writer(root, resume=True)
    record(root, [0])
    with pytest.raises(FileExistsError, match=r"overwrite=True.*--overwrite.*--resume"):
        writer(root)
    with pytest.raises(ValueError, match="10 fps, not 20"):
        LeRobotWriter(
            root, fps=20, features=FEATURES, cameras=["top"], image_shape=SHAPE, resume=True
        )
    with pytest.raises(ValueError, match=r"action is float32 \(3,\) there, float32 \(4,\) here"):
        LeRobotWriter(
            root,
            fps=10,
            features={"observation.state": (3,), "action": (4,)},
            cameras=["top"],
            image_shape=SHAPE,
            resume=True,
        )
    with pytest.raises(ValueError, match=r"camera observation\.images\.wrist not in it"):
        LeRobotWriter(
            root,
            fps=10,
            features=FEATURES,
            cameras=["top", "wrist"],
            image_shape=SHAPE,
            resume=True,
        )
    with pytest.raises(ValueError, match="videos are h264, not av1"):
        writer(root, resume=True, video={"codec": "av1"})
    with pytest.raises(ValueError, match="exclude each other"):
        writer(root, resume=True, overwrite=True)
    assert LeRobotDataset(root).num_episodes == 1  # refused appends changed nothing
