"""LeRobotDataset writer/reader: round trips through real parquet and mp4 files."""

from __future__ import annotations

import json

import av
import numpy as np
import pyarrow.parquet as pq
import pytest

from rtvla.datasets import LeRobotDataset, LeRobotWriter, VideoOptions
from rtvla.datasets import inspect as ds_inspect

H, W = 48, 64
CAMERAS = ["top", "left_wrist"]


def smooth_frames(length: int, seed: int, h: int = H, w: int = W) -> np.ndarray:
    """Low-frequency colour gradients that drift over time: what video codecs keep well."""
    y, x = np.mgrid[0:h, 0:w]
    t = np.arange(length)[:, None, None]
    r = 60 + 120 * x / w + 20 * np.sin(0.1 * t + seed)
    g = 50 + 140 * y / h + 15 * np.cos(0.07 * t + seed)
    b = 128 + 60 * np.sin(np.pi * (x / w + y / h) + 0.05 * t + seed)
    return np.clip(np.stack([r, g, b], axis=-1), 0, 255).astype(np.uint8)


def make_episode(length: int, seed: int, cameras=CAMERAS) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    frames = {
        "observation.state": rng.standard_normal((length, 14)).astype(np.float32),
        "action": rng.standard_normal((length, 14)).astype(np.float32),
        "reward": rng.random(length).astype(np.float32),
        "timestamp": (np.arange(length) / 50 + rng.random(length) * 5e-5).astype(np.float32),
    }
    for i, cam in enumerate(cameras):
        frames[f"observation.images.{cam}"] = smooth_frames(length, seed * 10 + i)
    return frames


def new_writer(root, cameras=CAMERAS, **kw) -> LeRobotWriter:
    return LeRobotWriter(
        root,
        fps=50,
        robot_type="aloha",
        features={"observation.state": (14,), "action": (14,), "reward": (1,)},
        cameras=cameras,
        image_shape=(H, W, 3),
        **kw,
    )


def mae(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def test_round_trip_with_cameras(tmp_path):
    root = tmp_path / "ds"
    lengths, tasks = [23, 5, 40], ["pick the cube", "hand over", "pick the cube"]
    episodes = [make_episode(n, seed=i) for i, n in enumerate(lengths)]
    w = new_writer(root)
    for i, (ep, task) in enumerate(zip(episodes, tasks, strict=True)):
        # list-of-frames input must work as well as a stacked array
        if i == 1:
            ep = {**ep, "observation.images.top": list(ep["observation.images.top"])}
        assert w.add_episode(ep, task=task, metadata={"success": True, "seed": i}) == i
    w.finalize()

    ds = LeRobotDataset(root)
    assert ds.version == "v3.0"
    assert ds.fps == 50 and ds.robot_type == "aloha"
    assert ds.num_episodes == 3 and ds.num_frames == sum(lengths)
    assert ds.tasks == ["pick the cube", "hand over"]
    assert ds.cameras == CAMERAS
    assert ds.features["action"]["shape"] == (14,)
    assert ds.features["observation.images.top"]["dtype"] == "video"
    assert list(ds.lengths) == lengths
    for i, ep in enumerate(episodes):
        got = ds.episode(i)
        assert got["episode_index"] == i and got["task"] == tasks[i]
        assert set(got) == set(ep) | {"task", "episode_index"}
        for key in ("observation.state", "action", "timestamp"):
            assert got[key].dtype == ep[key].dtype
            np.testing.assert_array_equal(got[key], ep[key])  # exact: no float round-off
        np.testing.assert_array_equal(got["reward"], ep["reward"].reshape(-1, 1))
        for cam in CAMERAS:
            key = f"observation.images.{cam}"
            assert got[key].shape == (lengths[i], H, W, 3) and got[key].dtype == np.uint8
            assert mae(got[key], ep[key]) < 3.0
        meta = ds.episode_meta(i)
        assert meta["success"] is True and meta["seed"] == i and meta["length"] == lengths[i]
    # only what was asked for is loaded
    part = ds.episode(2, keys=["action"])
    assert set(part) == {"action", "task", "episode_index"}
    assert "observation.images.top" not in ds.episode(2, decode_video=False)


def test_v30_files_follow_lerobot_layout(tmp_path):
    root = tmp_path / "ds"
    w = new_writer(root)
    for i, n in enumerate([7, 9]):
        w.add_episode(make_episode(n, seed=i), task=f"task {i}")
    w.finalize()

    info = json.loads((root / "meta/info.json").read_text())
    for key in (
        "codebase_version",
        "robot_type",
        "total_episodes",
        "total_frames",
        "total_tasks",
        "chunks_size",
        "data_files_size_in_mb",
        "video_files_size_in_mb",
        "fps",
        "splits",
        "data_path",
        "video_path",
        "features",
    ):
        assert key in info, key
    assert info["total_episodes"] == 2 and info["total_frames"] == 16 and info["total_tasks"] == 2
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert (
        info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    assert info["splits"] == {"train": "0:2"}
    top = info["features"]["observation.images.top"]
    assert top["shape"] == [H, W, 3] and top["info"]["video.codec"] == "h264"

    data = pq.read_table(root / "data/chunk-000/file-000.parquet")
    for col in ("index", "episode_index", "frame_index", "timestamp", "task_index", "action"):
        assert col in data.column_names
    assert data["index"].to_pylist() == list(range(16))
    assert data["episode_index"].to_pylist() == [0] * 7 + [1] * 9
    assert data["frame_index"].to_pylist() == list(range(7)) + list(range(9))

    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["dataset_from_index"] for e in episodes] == [0, 7]
    assert [e["dataset_to_index"] for e in episodes] == [7, 16]
    assert episodes[1]["videos/observation.images.top/from_timestamp"] == pytest.approx(7 / 50)
    assert episodes[1]["videos/observation.images.top/to_timestamp"] == pytest.approx(16 / 50)
    assert "stats/action/mean" in episodes[0]

    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks["task"].to_pylist() == ["task 0", "task 1"]
    assert tasks["task_index"].to_pylist() == [0, 1]
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["task"]  # LeRobot looks tasks up by their text

    with av.open(str(root / "videos/observation.images.top/chunk-000/file-000.mp4")) as c:
        assert c.streams.video[0].codec_context.name == "h264"
        assert c.streams.video[0].frames == 16


def test_round_trip_without_cameras_and_stats(tmp_path):
    root = tmp_path / "ds"
    episodes = [make_episode(n, seed=i, cameras=[]) for i, n in enumerate([12, 30, 1])]
    with new_writer(root, cameras=[]) as w:
        for ep in episodes:
            w.add_episode(ep, task="reach")
    ds = LeRobotDataset(root)
    assert ds.cameras == [] and ds.info["video_path"] is None
    assert not (root / "videos").exists()
    for i, ep in enumerate(episodes):
        np.testing.assert_array_equal(ds.episode(i)["action"], ep["action"])

    actions = np.concatenate([ep["action"] for ep in episodes]).astype(np.float64)
    s = ds.stats["action"]
    np.testing.assert_allclose(s["mean"], actions.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(s["std"], actions.std(axis=0), rtol=1e-6)
    np.testing.assert_array_equal(s["min"], actions.min(axis=0))
    np.testing.assert_array_equal(s["max"], actions.max(axis=0))
    np.testing.assert_allclose(s["q01"], np.quantile(actions, 0.01, axis=0))
    np.testing.assert_allclose(s["q99"], np.quantile(actions, 0.99, axis=0))
    assert int(s["count"][0]) == 43


def test_image_stats_are_per_channel_unit_range(tmp_path):
    root = tmp_path / "ds"
    episodes = [make_episode(n, seed=i) for i, n in enumerate([10, 20])]
    with new_writer(root) as w:
        for ep in episodes:
            w.add_episode(ep, task="t")
    s = LeRobotDataset(root).stats["observation.images.top"]
    assert s["mean"].shape == (3, 1, 1) and s["std"].shape == (3, 1, 1)
    pixels = np.concatenate([ep["observation.images.top"] for ep in episodes]) / 255.0
    np.testing.assert_allclose(s["mean"].ravel(), pixels.mean(axis=(0, 1, 2)), atol=0.02)
    np.testing.assert_allclose(s["std"].ravel(), pixels.std(axis=(0, 1, 2)), atol=0.02)
    assert np.all(s["min"] >= 0) and np.all(s["max"] <= 1)


def test_files_roll_over_into_new_files_and_chunks(tmp_path):
    """Tiny size limits force one episode per file and two files per chunk.

    Episodes are long enough for the video encoder's lookahead to have emitted packets.
    """
    root = tmp_path / "ds"
    lengths = [36, 41, 30, 39, 33]
    episodes = [make_episode(n, seed=i) for i, n in enumerate(lengths)]
    w = new_writer(root, chunks_size=2, data_files_size_in_mb=0.0001, video_files_size_in_mb=0.0001)
    for ep in episodes:
        w.add_episode(ep, task="t")
    w.finalize()
    assert (root / "data/chunk-002/file-000.parquet").exists()
    assert (root / "videos/observation.images.top/chunk-001/file-001.mp4").exists()

    ds = LeRobotDataset(root)
    for i, ep in enumerate(episodes):
        meta = ds.episode_meta(i)
        assert (meta["data/chunk_index"], meta["data/file_index"]) == divmod(i, 2)
        assert meta["videos/observation.images.top/from_timestamp"] == 0.0
        got = ds.episode(i)
        np.testing.assert_array_equal(got["observation.state"], ep["observation.state"])
        assert mae(got["observation.images.top"], ep["observation.images.top"]) < 3.0


def test_episode_frames_align_inside_a_shared_video(tmp_path):
    """Each frame's grey level encodes (episode, frame); decoding must land on the right ones."""
    root = tmp_path / "ds"
    lengths = [13, 8, 21]

    def level(ep: int, k: int) -> int:
        return 30 + 60 * ep + 4 * k

    w = LeRobotWriter(
        root, fps=30, features={"action": (2,)}, cameras=["top"], image_shape=(32, 32, 3)
    )
    for e, n in enumerate(lengths):
        frames = np.stack([np.full((32, 32, 3), level(e, k), np.uint8) for k in range(n)])
        w.add_episode(
            {"action": np.zeros((n, 2), np.float32), "observation.images.top": frames}, "t"
        )
    w.finalize()
    ds = LeRobotDataset(root)
    for e in (2, 0, 1):  # out of order: every read seeks on its own
        means = ds.episode(e)["observation.images.top"].reshape(lengths[e], -1).mean(axis=1)
        expected = np.array([level(e, k) for k in range(lengths[e])])
        assert np.abs(means - expected).max() < 1.5  # neighbours differ by 4


@pytest.mark.skipif("libsvtav1" not in av.codecs_available, reason="no SVT-AV1 encoder")
def test_av1_option(tmp_path):
    root = tmp_path / "ds"
    ep = make_episode(16, seed=3, cameras=["top"])
    with new_writer(root, cameras=["top"], video=VideoOptions(codec="av1")) as w:
        w.add_episode(ep, task="t")
    ds = LeRobotDataset(root)
    assert ds.features["observation.images.top"]["info"]["video.codec"] == "av1"
    mp4 = root / "videos/observation.images.top/chunk-000/file-000.mp4"
    with av.open(str(mp4)) as c:
        assert c.streams.video[0].codec_context.name in ("libdav1d", "av1", "libaom-av1")
    assert mae(ds.episode(0)["observation.images.top"], ep["observation.images.top"]) < 3.0


def test_unfinished_recording_is_not_a_dataset(tmp_path):
    root = tmp_path / "ds"
    w = new_writer(root)
    w.add_episode(make_episode(5, seed=0), task="t")
    w.abort()  # what a crash leaves behind: data and video files, no info.json
    assert (root / "data/chunk-000/file-000.parquet").exists()
    with pytest.raises(ValueError, match="unfinished recording"):
        LeRobotDataset(root)

    root2 = tmp_path / "ds2"
    with pytest.raises(RuntimeError, match="boom"), new_writer(root2) as w2:
        w2.add_episode(make_episode(5, seed=0), task="t")
        raise RuntimeError("boom")
    assert not (root2 / "meta/info.json").exists()
    with pytest.raises(RuntimeError, match="aborted"):
        w2.finalize()


def test_bad_input_is_a_clear_error(tmp_path):
    w = new_writer(tmp_path / "ds")
    good = make_episode(5, seed=0)
    cases = {
        "missing": ({k: v for k, v in good.items() if k != "action"}, "missing.*action"),
        "undeclared": ({**good, "extra": np.zeros(5)}, "undeclared.*extra"),
        "shape": ({**good, "action": np.zeros((5, 13), np.float32)}, "action: expected shape"),
        "length": ({**good, "reward": np.zeros(4, np.float32)}, "same length"),
        "image dtype": (
            {**good, "observation.images.top": good["observation.images.top"].astype(np.float32)},
            "observation.images.top: expected uint8",
        ),
        "text": ({**good, "action": np.array([["a"] * 14] * 5)}, "action: expected numbers"),
        "scalar": ({**good, "reward": 1.0}, "scalars"),
        "off-grid time": ({**good, "timestamp": np.arange(5) / 50 + 0.01}, "k / fps"),
    }
    for name, (frames, pattern) in cases.items():
        with pytest.raises(ValueError, match=pattern):
            w.add_episode(frames, task="t")
        assert w.num_episodes == 0, name
    with pytest.raises(ValueError, match="task"):
        w.add_episode(good, task="")
    with pytest.raises(ValueError, match="no episodes"):
        w.finalize()
    w.add_episode(good, task="t")  # bad calls left no trace: a good one still works
    w.finalize()
    assert LeRobotDataset(tmp_path / "ds").num_episodes == 1

    ds = LeRobotDataset(tmp_path / "ds")
    with pytest.raises(IndexError, match="episode 7"):
        ds.episode(7)
    with pytest.raises(KeyError, match="nope"):
        ds.episode(0, keys=["nope"])

    with pytest.raises(FileExistsError, match="not empty"):
        new_writer(tmp_path / "ds")
    new_writer(tmp_path / "ds", overwrite=True).abort()
    with pytest.raises(ValueError, match="image_shape"):
        LeRobotWriter(tmp_path / "x", fps=50, features={"a": (1,)}, cameras=["top"])
    with pytest.raises(ValueError, match="even"):
        LeRobotWriter(tmp_path / "y", fps=50, cameras=["c"], image_shape=(31, 32, 3))
    with pytest.raises(FileNotFoundError, match="not a LeRobot dataset"):
        LeRobotDataset(tmp_path)


# ---- a v2.1 dataset written by hand, file by file, as LeRobot v2.1 lays it out --------------


def write_v21_dataset(root, episodes, tasks_per_episode, fps=30):
    import pyarrow as pa

    task_names = sorted(set(tasks_per_episode))
    (root / "meta").mkdir(parents=True)
    features = {
        "observation.state": {"dtype": "float32", "shape": [6], "names": None},
        "action": {"dtype": "float32", "shape": [6], "names": None},
        "observation.images.top": {
            "dtype": "video",
            "shape": [H, W, 3],
            "names": ["height", "width", "channel"],
            "info": {
                "video.fps": float(fps),
                "video.codec": "h264",
                "video.pix_fmt": "yuv420p",
                "video.is_depth_map": False,
                "has_audio": False,
            },
        },
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    total = sum(len(ep["action"]) for ep in episodes)
    info = {
        "codebase_version": "v2.1",
        "robot_type": "so100",
        "total_episodes": len(episodes),
        "total_frames": total,
        "total_tasks": len(task_names),
        "total_videos": len(episodes),
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": (
            "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
        ),
        "features": features,
    }
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    with open(root / "meta/tasks.jsonl", "w") as f:
        for i, t in enumerate(task_names):
            f.write(json.dumps({"task_index": i, "task": t}) + "\n")
    start = 0
    with (
        open(root / "meta/episodes.jsonl", "w") as fe,
        open(root / "meta/episodes_stats.jsonl", "w") as fs,
    ):
        for e, (ep, task) in enumerate(zip(episodes, tasks_per_episode, strict=True)):
            n = len(ep["action"])
            fe.write(json.dumps({"episode_index": e, "tasks": [task], "length": n}) + "\n")
            stats = {
                k: {
                    "min": ep[k].min(0).tolist(),
                    "max": ep[k].max(0).tolist(),
                    "mean": ep[k].mean(0).tolist(),
                    "std": ep[k].std(0).tolist(),
                    "count": [n],
                }
                for k in ("observation.state", "action")
            }
            fs.write(json.dumps({"episode_index": e, "stats": stats}) + "\n")
            table = pa.table(
                {
                    # v2.1 parquet files (written through HF datasets) hold vectors as plain lists
                    "observation.state": pa.array(
                        ep["observation.state"].tolist(), pa.list_(pa.float32())
                    ),
                    "action": pa.array(ep["action"].tolist(), pa.list_(pa.float32())),
                    "timestamp": pa.array(np.arange(n, dtype=np.float32) / fps),
                    "frame_index": pa.array(np.arange(n, dtype=np.int64)),
                    "episode_index": pa.array(np.full(n, e, dtype=np.int64)),
                    "index": pa.array(np.arange(start, start + n, dtype=np.int64)),
                    "task_index": pa.array(np.full(n, task_names.index(task), dtype=np.int64)),
                }
            )
            path = root / f"data/chunk-000/episode_{e:06d}.parquet"
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
            video = root / f"videos/chunk-000/observation.images.top/episode_{e:06d}.mp4"
            video.parent.mkdir(parents=True, exist_ok=True)
            with av.open(str(video), "w") as c:
                stream = c.add_stream("libx264", rate=fps)
                stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
                stream.options = {"crf": "18"}
                for img in ep["observation.images.top"]:
                    for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                        c.mux(packet)
                for packet in stream.encode():
                    c.mux(packet)
            start += n


def test_reads_hand_made_v21_dataset(tmp_path):
    rng = np.random.default_rng(7)
    episodes = []
    for e, n in enumerate([9, 17]):
        episodes.append(
            {
                "observation.state": rng.standard_normal((n, 6)).astype(np.float32),
                "action": rng.standard_normal((n, 6)).astype(np.float32),
                "observation.images.top": smooth_frames(n, seed=e),
            }
        )
    tasks = ["stack blocks", "open drawer"]
    write_v21_dataset(tmp_path / "v21", episodes, tasks)

    ds = LeRobotDataset(tmp_path / "v21")
    assert ds.version == "v2.1" and ds.fps == 30 and ds.robot_type == "so100"
    assert ds.num_episodes == 2 and ds.num_frames == 26
    assert ds.tasks == ["open drawer", "stack blocks"] and ds.cameras == ["top"]
    for e, ep in enumerate(episodes):
        got = ds.episode(e)
        assert got["task"] == tasks[e] and got["episode_index"] == e
        np.testing.assert_array_equal(got["observation.state"], ep["observation.state"])
        np.testing.assert_array_equal(got["action"], ep["action"])
        np.testing.assert_allclose(got["timestamp"], np.arange(len(ep["action"])) / 30, rtol=1e-6)
        assert got["observation.images.top"].shape == ep["observation.images.top"].shape
        assert mae(got["observation.images.top"], ep["observation.images.top"]) < 3.0
    # dataset stats come from aggregating meta/episodes_stats.jsonl
    actions = np.concatenate([ep["action"] for ep in episodes]).astype(np.float64)
    np.testing.assert_allclose(ds.stats["action"]["mean"], actions.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ds.stats["action"]["std"], actions.std(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ds.stats["action"]["min"], actions.min(0), rtol=1e-6)


def test_inspect_summarises_and_checks(tmp_path, capsys):
    root = tmp_path / "ds"
    with new_writer(root) as w:
        for i, n in enumerate([4, 6]):
            w.add_episode(make_episode(n, seed=i), task=f"task {i}")
    assert ds_inspect.main([str(root), "--check", "--episode", "1"]) == 0
    out = capsys.readouterr().out
    assert "LeRobot v3.0" in out and "episodes 2  frames 10" in out
    assert "task 1" in out and "check: 2/2 episodes load" in out
    assert ds_inspect.main([str(root), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cameras"]["observation.images.top"]["files"] == 1
    assert summary["cameras"]["observation.images.top"]["frames"] == 10

    # a damaged video is caught by --check
    (root / "videos/observation.images.top/chunk-000/file-000.mp4").write_bytes(b"not a video")
    assert ds_inspect.main([str(root), "--check"]) == 1
    assert "FAIL episode 0" in capsys.readouterr().out
    assert ds_inspect.main([str(tmp_path / "missing")]) == 2


# ---- a v3.0 dataset written by hand, the way other tools lay it out ------------------------


def write_foreign_v30(root, lengths, fps=25, with_png_images=False):
    """Two episodes in one data file and one mp4 that has a single keyframe at the start,
    like a video concatenated by ffmpeg: episode 1 starts mid-GOP."""
    import pyarrow as pa

    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    (root / "data/chunk-000").mkdir(parents=True)
    key = "observation.images.front"
    features = {
        "observation.state": {"dtype": "float32", "shape": [3], "names": ["x", "y", "z"]},
        "next.done": {"dtype": "bool", "shape": [1], "names": None},
        key: {"dtype": "video", "shape": [32, 32, 3], "names": ["height", "width", "channels"]},
        **{
            k: {"dtype": d, "shape": [1], "names": None}
            for k, d in [
                ("timestamp", "float32"),
                ("frame_index", "int64"),
                ("episode_index", "int64"),
                ("index", "int64"),
                ("task_index", "int64"),
            ]
        },
    }
    if with_png_images:
        features["observation.images.wrist"] = {
            "dtype": "image",
            "shape": [16, 16, 3],
            "names": ["height", "width", "channels"],
        }
    total = sum(lengths)
    info = {
        "codebase_version": "v3.0",
        "robot_type": "koch",
        "total_episodes": len(lengths),
        "total_frames": total,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": fps,
        "splits": {"train": f"0:{len(lengths)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features,
    }
    (root / "meta/info.json").write_text(json.dumps(info))
    pq.write_table(
        pa.table({"task_index": [0], "__index_level_0__": ["fold the towel"]}),
        root / "meta/tasks.parquet",
    )
    rng = np.random.default_rng(1)
    state = rng.standard_normal((total, 3)).astype(np.float32)
    episode_index = np.repeat(np.arange(len(lengths)), lengths)
    frame_index = np.concatenate([np.arange(n) for n in lengths])
    columns = {
        "observation.state": pa.array(state.tolist(), pa.list_(pa.float32())),
        "next.done": pa.array(np.concatenate([np.arange(n) == n - 1 for n in lengths])),
        "timestamp": pa.array((frame_index / fps).astype(np.float32)),
        "frame_index": pa.array(frame_index.astype(np.int64)),
        "episode_index": pa.array(episode_index.astype(np.int64)),
        "index": pa.array(np.arange(total, dtype=np.int64)),
        "task_index": pa.array(np.zeros(total, dtype=np.int64)),
    }
    wrist = rng.integers(0, 256, (total, 16, 16, 3), dtype=np.uint8)
    if with_png_images:
        import io

        from PIL import Image

        blobs = []
        for img in wrist:
            buf = io.BytesIO()
            Image.fromarray(img).save(buf, format="PNG")
            blobs.append({"bytes": buf.getvalue(), "path": None})
        columns["observation.images.wrist"] = pa.array(
            blobs, pa.struct([("bytes", pa.binary()), ("path", pa.string())])
        )
    pq.write_table(pa.table(columns), root / "data/chunk-000/file-000.parquet", row_group_size=7)

    levels = 20 + 5 * np.arange(total)  # grey level encodes the global frame number
    video = root / f"videos/{key}/chunk-000/file-000.mp4"
    video.parent.mkdir(parents=True)
    with av.open(str(video), "w") as c:
        stream = c.add_stream("libx264", rate=fps)
        stream.width = stream.height = 32
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": "10", "g": "1000"}  # one keyframe for the whole file
        for level in levels:
            frame = av.VideoFrame.from_ndarray(np.full((32, 32, 3), level, np.uint8), "rgb24")
            for packet in stream.encode(frame):
                c.mux(packet)
        for packet in stream.encode():
            c.mux(packet)
    starts = np.concatenate([[0], np.cumsum(lengths)])
    rows = [
        {
            "episode_index": e,
            "tasks": ["fold the towel"],
            "length": n,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": int(starts[e]),
            "dataset_to_index": int(starts[e + 1]),
            f"videos/{key}/chunk_index": 0,
            f"videos/{key}/file_index": 0,
            f"videos/{key}/from_timestamp": float(starts[e] / fps),
            f"videos/{key}/to_timestamp": float(starts[e + 1] / fps),
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
        for e, n in enumerate(lengths)
    ]
    pq.write_table(pa.Table.from_pylist(rows), root / "meta/episodes/chunk-000/file-000.parquet")
    return state, levels, wrist


def test_reads_foreign_v30_with_mid_gop_episode_starts(tmp_path):
    lengths = [11, 19, 6]
    state, levels, _ = write_foreign_v30(tmp_path / "v30", lengths)
    ds = LeRobotDataset(tmp_path / "v30")
    assert ds.tasks == ["fold the towel"] and ds.cameras == ["front"] and ds.stats == {}
    starts = np.concatenate([[0], np.cumsum(lengths)])
    for e in (1, 2, 0):
        got = ds.episode(e)
        sl = slice(starts[e], starts[e + 1])
        np.testing.assert_array_equal(got["observation.state"], state[sl])
        assert got["next.done"].shape == (lengths[e], 1) and bool(got["next.done"][-1, 0])
        means = got["observation.images.front"].reshape(lengths[e], -1).mean(axis=1)
        assert np.abs(means - levels[sl]).max() < 2.0  # neighbours differ by 5
        assert got["task"] == "fold the towel"


def test_reads_images_embedded_in_parquet(tmp_path):
    pytest.importorskip("PIL")
    lengths = [5, 4]
    _, _, wrist = write_foreign_v30(tmp_path / "v30", lengths, with_png_images=True)
    ds = LeRobotDataset(tmp_path / "v30")
    assert ds.cameras == ["front", "wrist"]
    np.testing.assert_array_equal(
        ds.episode(1)["observation.images.wrist"], wrist[5:]
    )  # PNG: exact


def test_integer_and_bool_features_round_trip(tmp_path):
    features = {
        "action": {"shape": (2,), "dtype": "float64", "names": ["x", "y"]},
        "gripper_closed": {"shape": (1,), "dtype": "bool"},
        "contacts": {"shape": (2, 3), "dtype": "int32"},
    }
    rng = np.random.default_rng(0)
    frames = {
        "action": rng.standard_normal((9, 2)),
        "gripper_closed": rng.random(9) > 0.5,
        "contacts": rng.integers(-5, 5, (9, 2, 3)).astype(np.int32),
    }
    with LeRobotWriter(tmp_path / "ds", fps=10, features=features) as w:
        with pytest.raises(ValueError, match="contacts: float values for a int32 feature"):
            w.add_episode({**frames, "contacts": frames["contacts"] + 0.5}, task="t")
        w.add_episode(frames, task="t")
    ds = LeRobotDataset(tmp_path / "ds")
    assert ds.features["action"]["names"] == ["x", "y"]
    got = ds.episode(0)
    np.testing.assert_array_equal(got["action"], frames["action"])
    assert got["action"].dtype == np.float64
    np.testing.assert_array_equal(got["gripper_closed"][:, 0], frames["gripper_closed"])
    np.testing.assert_array_equal(got["contacts"], frames["contacts"])
    assert ds.stats["contacts"]["mean"].shape == (2, 3)
