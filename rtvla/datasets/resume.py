"""Open a finished LeRobot v3.0 dataset for appending (`LeRobotWriter(..., resume=True)`).

The writer's state is rebuilt from the dataset's metadata: its episodes' rows, tasks,
per-episode camera stats, the data and video files in use and the totals. New episodes then
go to the next data and video files. What would make the appended dataset inconsistent is
refused with the difference named: another fps, other features or shapes, another codec.
Rows that lack LeRobot's camera quantile stats (rtvla datasets made before they were
written) get them from their decoded frames, so every row has the same columns; rtvla's own
columns found in `meta/episodes` (success, seed, ...) move to the extras file.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rtvla.datasets import layout
from rtvla.datasets.stats import QUANTILES, image_stats
from rtvla.datasets.video import VideoOptions

# The writer is typed loosely: resume.py must not import writer.py (which imports this).
LeRobotWriter = Any

_STAT_NAMES = ("min", "max", "mean", "std", "count", *QUANTILES)


def _is_lerobot_column(name: str) -> bool:
    return name in layout.EPISODE_COLUMNS or name.startswith(layout.EPISODE_COLUMN_PREFIXES)


def load_existing(writer: LeRobotWriter, video_given: bool) -> None:
    root = writer.root
    info_path = root / layout.INFO_PATH
    if not info_path.exists():
        what = "does not exist" if not root.exists() else f"has no {layout.INFO_PATH}"
        raise FileNotFoundError(
            f"cannot resume {root}: it {what} (resume appends to a finished dataset; "
            "start a new one without --resume)"
        )
    info = layout.read_json(info_path)
    version = info.get("codebase_version")
    if version != layout.V30:
        raise ValueError(f"cannot resume {root}: codebase_version {version!r}, need v3.0")
    if int(info.get("fps", -1)) != writer.fps:
        raise ValueError(
            f"cannot resume {root}: it is recorded at {info.get('fps')} fps, not {writer.fps}"
        )
    _check_features(writer, info)
    _adopt_codec(writer, info, video_given)

    rows = _read_rows(writer)
    writer._episodes = rows
    writer._next_episode = max(int(r["episode_index"]) for r in rows) + 1
    writer._total_frames = max(int(r["dataset_to_index"]) for r in rows)
    writer.resumed_episodes = len(rows)
    writer._tasks = _read_tasks(root)
    for key in writer.image_shapes:
        writer._image_stats[key] = [
            {s: np.asarray(r[f"stats/{key}/{s}"]) for s in _STAT_NAMES} for r in rows
        ]
    data = sorted({(int(r["data/chunk_index"]), int(r["data/file_index"])) for r in rows})
    writer._data_files = [
        root / layout.DATA_PATH.format(chunk_index=c, file_index=f) for c, f in data
    ]
    schema = pq.read_schema(writer._data_files[-1])
    want = {f.name: f.type for f in writer._schema}
    have = {f.name: f.type for f in schema}
    if want != have:
        diff = sorted(k for k in set(want) | set(have) if want.get(k) != have.get(k))
        raise ValueError(f"cannot resume {root}: its data columns differ in {diff}")
    writer._data_chunk, writer._data_file = layout.next_chunk_file(*data[-1], writer.chunks_size)
    for key, slot in writer._videos.items():
        last = max(
            (int(r[f"videos/{key}/chunk_index"]), int(r[f"videos/{key}/file_index"])) for r in rows
        )
        slot.chunk_index, slot.file_index = layout.next_chunk_file(*last, writer.chunks_size)


def _check_features(writer: LeRobotWriter, info: dict[str, Any]) -> None:
    feats = {k: v for k, v in info["features"].items() if k not in layout.INDEX_FEATURES}
    numeric = {k: v for k, v in feats.items() if v.get("dtype") not in layout.VISUAL_DTYPES}
    visual = {k: v for k, v in feats.items() if v.get("dtype") in layout.VISUAL_DTYPES}
    problems = []
    for name in sorted(set(numeric) | set(writer.specs)):
        spec, ft = writer.specs.get(name), numeric.get(name)
        if spec is None or ft is None:
            problems.append(f"{name} {'only in the dataset' if spec is None else 'not in it'}")
        elif ft.get("dtype") != spec.dtype or tuple(ft.get("shape") or (1,)) != spec.shape:
            problems.append(
                f"{name} is {ft.get('dtype')} {tuple(ft.get('shape') or ())} there, "
                f"{spec.dtype} {spec.shape} here"
            )
    for key in sorted(set(visual) | set(writer.image_shapes)):
        shape, ft = writer.image_shapes.get(key), visual.get(key)
        if shape is None or ft is None:
            problems.append(
                f"camera {key} {'only in the dataset' if shape is None else 'not in it'}"
            )
        elif ft.get("dtype") != "video":
            problems.append(f"camera {key} is stored as {ft.get('dtype')}, not video")
        elif tuple(ft.get("shape") or ()) != tuple(shape):
            problems.append(f"camera {key} is {tuple(ft['shape'])} there, {tuple(shape)} here")
    if problems:
        raise ValueError(f"cannot resume {writer.root}: features differ: " + "; ".join(problems))


def _adopt_codec(writer: LeRobotWriter, info: dict[str, Any], video_given: bool) -> None:
    codecs = {
        (info["features"][k].get("info") or {}).get("video.codec") for k in writer.image_shapes
    } - {None}
    if not codecs:
        return
    if len(codecs) > 1:
        raise ValueError(f"cannot resume {writer.root}: its cameras use several codecs {codecs}")
    codec = codecs.pop()
    if codec not in ("h264", "av1"):
        raise ValueError(
            f"cannot resume {writer.root}: its videos are {codec}; rtvla writes h264 or av1"
        )
    if not video_given:
        writer.video = VideoOptions(codec=codec)
    elif writer.video.codec != codec:
        raise ValueError(
            f"cannot resume {writer.root}: its videos are {codec}, not {writer.video.codec} "
            f"(append with --codec {codec})"
        )


def _read_rows(writer: LeRobotWriter) -> list[dict[str, Any]]:
    root = writer.root
    files = sorted((root / layout.EPISODES_DIR).glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"cannot resume {root}: no {layout.EPISODES_DIR} files")
    table = pa.concat_tables([pq.read_table(p) for p in files], promote_options="default")
    rows = sorted(table.to_pylist(), key=lambda r: int(r["episode_index"]))
    extras_path = root / layout.EPISODE_EXTRAS_PATH
    extras = {}
    if extras_path.exists():
        extras = {int(r["episode_index"]): r for r in pq.read_table(extras_path).to_pylist()}
    for row in rows:
        moved = {k: row.pop(k) for k in list(row) if not _is_lerobot_column(k)}
        moved = {k: v for k, v in moved.items() if v is not None}
        index = int(row["episode_index"])
        if moved or index in extras:
            extras[index] = {**moved, **extras.get(index, {}), "episode_index": index}
    writer._extras = [extras[i] for i in sorted(extras)]
    _fill_image_quantiles(writer, rows)
    return rows


def _fill_image_quantiles(writer: LeRobotWriter, rows: list[dict[str, Any]]) -> None:
    """Camera quantile stats for rows written without them, from the decoded frames."""
    missing = [
        (row, key)
        for row in rows
        for key in writer.image_shapes
        if any(row.get(f"stats/{key}/{q}") is None for q in QUANTILES)
    ]
    if not missing:
        return
    from rtvla.datasets.reader import LeRobotDataset

    dataset = LeRobotDataset(writer.root)
    for row, key in missing:
        frames = dataset.episode(int(row["episode_index"]), keys=[key])[key]
        for stat, value in image_stats(frames, writer.image_stats_samples).items():
            if stat in QUANTILES or row.get(f"stats/{key}/{stat}") is None:
                row[f"stats/{key}/{stat}"] = np.asarray(value).tolist()


def _read_tasks(root) -> dict[str, int]:
    from rtvla.datasets.reader import LeRobotDataset

    tasks = LeRobotDataset(root).tasks
    return {text: i for i, text in enumerate(tasks) if text}
