"""Record episodes into a LeRobotDataset v3.0 directory.

Episodes stream to disk as they are added: per-frame values append to the current
`data/chunk-NNN/file-NNN.parquet` (one row group per episode) and camera frames to one open
mp4 per camera, so only the episode being added is held in memory. Files roll over to the
next index when they pass the configured size. `finalize()` writes stats, tasks, the
episode index and, last and atomically, `meta/info.json`: a directory without info.json is
an unfinished recording and the reader refuses it.

`resume=True` appends to a finished v3.0 dataset (as LeRobot's `resume` does): the new
episodes go to new data and video files after the existing ones, and `finalize()` rewrites
the metadata over old and new episodes. Until then the dataset reads as it was.
Episode metadata beyond LeRobot's columns (`success`, `seed`, `condition`, ...) goes to
`meta/rtvla_episode_metadata.parquet`, so `meta/episodes` keeps exactly LeRobot's columns.
"""

from __future__ import annotations

import contextlib
import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rtvla.datasets import layout
from rtvla.datasets.columns import arrow_type, from_arrow, to_arrow
from rtvla.datasets.layout import FeatureSpec
from rtvla.datasets.stats import aggregate, array_stats, image_stats, to_json
from rtvla.datasets.video import VideoFileEncoder, VideoOptions, video_info

_RESERVED_EPISODE_COLUMNS = {
    "episode_index",
    "tasks",
    "length",
    "dataset_from_index",
    "dataset_to_index",
}
MetaValue = bool | int | float | str
TIMESTAMP_TOLERANCE_S = 1e-4  # LeRobot's default tolerance when it checks frame timestamps


class _VideoSlot:
    """The open mp4 of one camera and where it sits in the chunk/file grid."""

    def __init__(self) -> None:
        self.encoder: VideoFileEncoder | None = None
        self.chunk_index = 0
        self.file_index = 0


class LeRobotWriter:
    """Writes episodes of one robot at one rate; see the module docstring for the layout."""

    def __init__(
        self,
        root: str | Path,
        fps: int,
        robot_type: str | None = None,
        features: Mapping[str, Any] | None = None,
        cameras: Sequence[str] = (),
        image_shape: Sequence[int] | Mapping[str, Sequence[int]] | None = None,
        *,
        video: VideoOptions | Mapping[str, Any] | None = None,
        chunks_size: int = layout.DEFAULT_CHUNKS_SIZE,
        data_files_size_in_mb: float = layout.DEFAULT_DATA_FILE_MB,
        video_files_size_in_mb: float = layout.DEFAULT_VIDEO_FILE_MB,
        image_stats_samples: int = 100,
        overwrite: bool = False,
        resume: bool = False,
    ) -> None:
        if isinstance(fps, float) and fps.is_integer():
            fps = int(fps)
        if not isinstance(fps, int) or isinstance(fps, bool) or fps <= 0:
            raise ValueError(f"fps must be a positive integer, got {fps!r}")
        if chunks_size < 1 or data_files_size_in_mb <= 0 or video_files_size_in_mb <= 0:
            raise ValueError("chunks_size and file size limits must be positive")
        self.root = Path(root)
        self.fps = fps
        self.robot_type = robot_type
        self.video = video if isinstance(video, VideoOptions) else VideoOptions(**(video or {}))
        self.chunks_size = int(chunks_size)
        self.data_files_size_in_mb = data_files_size_in_mb
        self.video_files_size_in_mb = video_files_size_in_mb
        self.image_stats_samples = image_stats_samples

        self.specs: dict[str, FeatureSpec] = {
            name: layout.feature_spec(name, value) for name, value in (features or {}).items()
        }
        self.image_shapes = self._camera_shapes(cameras, image_shape)
        clash = set(self.specs) & set(self.image_shapes)
        if clash:
            raise ValueError(f"{sorted(clash)} declared both as a feature and as a camera")
        if not self.specs and not self.image_shapes:
            raise ValueError("declare at least one feature or camera")
        if overwrite and resume:
            raise ValueError("overwrite and resume exclude each other: replace or append?")
        if not resume:
            self._prepare_root(overwrite)

        self._schema = pa.schema(
            [(name, arrow_type(s.dtype, s.shape)) for name, s in self.specs.items()]
            + [
                (name, arrow_type(f["dtype"], f["shape"]))
                for name, f in layout.INDEX_FEATURES.items()
            ]
        )
        self._tasks: dict[str, int] = {}
        self._episodes: list[dict[str, Any]] = []
        self._extras: list[dict[str, Any]] = []
        self._image_stats: dict[str, list[dict[str, np.ndarray]]] = {
            k: [] for k in self.image_shapes
        }
        self._data_writer: pq.ParquetWriter | None = None
        self._data_chunk, self._data_file = 0, 0
        self._data_files: list[Path] = []
        self._data_bytes = 0
        self._videos = {key: _VideoSlot() for key in self.image_shapes}
        self._total_frames = 0
        self._next_episode = 0
        self.resumed_episodes = 0
        if resume:
            from rtvla.datasets.resume import load_existing

            load_existing(self, video_given=video is not None)
        self._state = "open"

    # ---- set-up -------------------------------------------------------------------------

    @staticmethod
    def _camera_shapes(
        cameras: Sequence[str], image_shape: Sequence[int] | Mapping[str, Sequence[int]] | None
    ) -> dict[str, tuple[int, int, int]]:
        if isinstance(cameras, str):
            raise ValueError(f"cameras must be a list of names, got the string {cameras!r}")
        shapes: dict[str, tuple[int, int, int]] = {}
        for cam in cameras:
            key = layout.video_key(cam)
            if key in shapes:
                raise ValueError(f"camera {cam!r} listed twice")
            if isinstance(image_shape, Mapping):
                shape = image_shape.get(cam, image_shape.get(key))
            else:
                shape = image_shape
            if shape is None:
                raise ValueError(f"camera {cam!r} needs an image_shape (H, W, 3)")
            shape = tuple(int(s) for s in shape)
            if len(shape) != 3 or shape[2] != 3 or min(shape) <= 0:
                raise ValueError(f"camera {cam!r}: image_shape must be (H, W, 3), got {shape}")
            if shape[0] % 2 or shape[1] % 2:
                raise ValueError(
                    f"camera {cam!r}: yuv420p video needs an even H and W, got {shape}"
                )
            shapes[key] = shape  # type: ignore[assignment]
        return shapes

    def _prepare_root(self, overwrite: bool) -> None:
        if self.root.exists() and any(self.root.iterdir()):
            looks_like_dataset = any((self.root / d).exists() for d in ("meta", "data", "videos"))
            if not overwrite:
                raise FileExistsError(
                    f"{self.root} exists and is not empty: replace it (overwrite=True; "
                    "`rtvla collect --overwrite`) or append to it (resume=True; "
                    "`rtvla collect --resume`)"
                )
            if not looks_like_dataset:
                raise FileExistsError(
                    f"{self.root} is not empty and holds no dataset; not deleting it"
                )
            shutil.rmtree(self.root)
        self.root.mkdir(parents=True, exist_ok=True)

    # ---- adding episodes ----------------------------------------------------------------

    @property
    def num_episodes(self) -> int:
        return len(self._episodes)

    @property
    def num_frames(self) -> int:
        return self._total_frames

    @property
    def video_keys(self) -> list[str]:
        return list(self.image_shapes)

    def add_episode(
        self,
        frames: Mapping[str, Any],
        task: str,
        metadata: Mapping[str, MetaValue] | None = None,
    ) -> int:
        """Validate and append one episode; returns its episode index.

        `frames` holds every declared feature as (T, *shape) (stored in the declared dtype,
        float32 unless declared otherwise; a (1,) feature may be given as (T,)), every camera as
        `observation.images.<name>` (T, H, W, 3) uint8 (an array or a list of frames), and
        optionally `timestamp` (T,): k / fps from the episode start, within 1e-4 s (the
        default when omitted).
        `metadata` adds scalar columns (e.g. `success`) to this episode's row in
        meta/episodes.
        """
        if self._state != "open":
            raise RuntimeError(f"writer is {self._state}; no more episodes can be added")
        if not isinstance(task, str) or not task.strip():
            raise ValueError(f"task must be a non-empty string, got {task!r}")
        length, values, images, timestamp = self._validate(frames)
        meta = self._validate_metadata(metadata)
        try:
            return self._write_episode(length, values, images, timestamp, task, meta)
        except BaseException:
            self._state = "failed"
            self._close_files()
            raise

    def _validate(
        self, frames: Mapping[str, Any]
    ) -> tuple[int, dict[str, np.ndarray], dict[str, Any], np.ndarray]:
        expected = set(self.specs) | set(self.image_shapes)
        missing = expected - set(frames)
        unknown = set(frames) - expected - {"timestamp"}
        if missing or unknown:
            parts = []
            if missing:
                parts.append(f"missing {sorted(missing)}")
            if unknown:
                parts.append(f"undeclared {sorted(unknown)}")
            raise ValueError(
                "episode frames do not match the declared features: " + "; ".join(parts)
            )
        no_length = [k for k, v in frames.items() if not hasattr(v, "__len__")]
        if no_length:
            raise ValueError(f"{no_length}: expected per-frame arrays, got scalars")
        lengths = {key: len(frames[key]) for key in frames}
        length = next(iter(lengths.values()))
        if len(set(lengths.values())) != 1:
            raise ValueError(f"all frame arrays need the same length, got {lengths}")
        if length == 0:
            raise ValueError("an episode needs at least one frame")

        values: dict[str, np.ndarray] = {}
        for name, spec in self.specs.items():
            arr = np.asarray(frames[name])
            if arr.dtype.kind not in "fiub":
                raise ValueError(f"{name}: expected numbers, got dtype {arr.dtype}")
            if arr.dtype.kind == "f" and np.dtype(spec.dtype).kind != "f":
                raise ValueError(f"{name}: float values for a {spec.dtype} feature would truncate")
            if spec.shape == (1,) and arr.shape == (length,):
                arr = arr.reshape(length, 1)
            if arr.shape != (length, *spec.shape):
                raise ValueError(f"{name}: expected shape {(length, *spec.shape)}, got {arr.shape}")
            values[name] = arr.astype(spec.dtype, copy=False)

        images: dict[str, Any] = {}
        for key, shape in self.image_shapes.items():
            seq = frames[key]
            if isinstance(seq, np.ndarray):
                if seq.shape != (length, *shape) or seq.dtype != np.uint8:
                    raise ValueError(
                        f"{key}: expected uint8 {(length, *shape)}, got {seq.dtype} {seq.shape}"
                    )
            else:
                for i, img in enumerate(seq):
                    if (
                        not isinstance(img, np.ndarray)
                        or img.shape != shape
                        or img.dtype != np.uint8
                    ):
                        got = (
                            f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img)
                        )
                        raise ValueError(f"{key}[{i}]: expected uint8 {shape}, got {got}")
            images[key] = seq

        if "timestamp" in frames:
            timestamp = np.asarray(frames["timestamp"])
            if timestamp.dtype.kind not in "fiu" or timestamp.reshape(-1).shape != (length,):
                raise ValueError(f"timestamp: expected ({length},) seconds, got {timestamp.shape}")
            timestamp = timestamp.reshape(length).astype(np.float32)
            grid = np.arange(length) / self.fps
            off = np.abs(timestamp.astype(np.float64) - grid)
            if off.max() > TIMESTAMP_TOLERANCE_S + np.spacing(np.float32(grid[-1])):
                k = int(off.argmax())
                raise ValueError(
                    f"timestamp[{k}] = {timestamp[k]:.6f} s, expected {grid[k]:.6f} s: frame "
                    f"timestamps must be k / fps from the episode start (LeRobot finds video "
                    f"frames by them); store other clocks as an extra feature, e.g. "
                    f"features={{'observation.time': (1,)}}"
                )
        else:
            timestamp = (np.arange(length) / self.fps).astype(np.float32)
        return length, values, images, timestamp

    def _validate_metadata(self, metadata: Mapping[str, MetaValue] | None) -> dict[str, MetaValue]:
        meta = dict(metadata or {})
        for key, value in meta.items():
            if key in _RESERVED_EPISODE_COLUMNS or "/" in key:
                raise ValueError(f"metadata key {key!r} is reserved or contains '/'")
            if isinstance(value, np.generic):
                meta[key] = value = value.item()
            if not isinstance(value, bool | int | float | str):
                raise ValueError(
                    f"metadata {key!r} must be bool, int, float or str, got {type(value)}"
                )
        return meta

    def _write_episode(
        self,
        length: int,
        values: dict[str, np.ndarray],
        images: dict[str, Any],
        timestamp: np.ndarray,
        task: str,
        meta: dict[str, MetaValue],
    ) -> int:
        episode_index = self._next_episode
        task_index = self._tasks.setdefault(task, max(self._tasks.values(), default=-1) + 1)
        start = self._total_frames
        columns: dict[str, np.ndarray] = dict(values)
        columns["timestamp"] = timestamp
        columns["frame_index"] = np.arange(length, dtype=np.int64)
        columns["episode_index"] = np.full(length, episode_index, dtype=np.int64)
        columns["index"] = np.arange(start, start + length, dtype=np.int64)
        columns["task_index"] = np.full(length, task_index, dtype=np.int64)

        row: dict[str, Any] = {
            "episode_index": episode_index,
            "tasks": [task],
            "length": length,
            **self._write_data(columns),
            "dataset_from_index": start,
            "dataset_to_index": start + length,
        }
        for key, seq in images.items():
            row.update(self._write_video(key, seq))
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0

        for name, arr in columns.items():
            for stat, v in array_stats(arr).items():
                row[f"stats/{name}/{stat}"] = v.tolist()
        for key, seq in images.items():
            s = image_stats(seq, self.image_stats_samples)
            self._image_stats[key].append(s)
            for stat, v in s.items():
                row[f"stats/{key}/{stat}"] = v.tolist()
        if meta:
            self._extras.append({"episode_index": episode_index, **meta})

        self._episodes.append(row)
        self._total_frames += length
        self._next_episode += 1
        return episode_index

    def _write_data(self, columns: dict[str, np.ndarray]) -> dict[str, int]:
        limit = self.data_files_size_in_mb * 2**20
        if self._data_writer is not None and self._data_bytes >= limit:
            self._data_writer.close()
            self._data_writer = None
            self._data_chunk, self._data_file = layout.next_chunk_file(
                self._data_chunk, self._data_file, self.chunks_size
            )
        if self._data_writer is None:
            path = self.root / layout.DATA_PATH.format(
                chunk_index=self._data_chunk, file_index=self._data_file
            )
            path.parent.mkdir(parents=True, exist_ok=True)
            self._data_writer = pq.ParquetWriter(path, self._schema)
            self._data_files.append(path)
            self._data_bytes = 0
        arrays = [to_arrow(columns[f.name], *self._dtype_shape(f.name)) for f in self._schema]
        table = pa.Table.from_arrays(arrays, schema=self._schema)
        self._data_writer.write_table(table)
        self._data_bytes += table.nbytes  # uncompressed, as LeRobot sizes its data files
        return {"data/chunk_index": self._data_chunk, "data/file_index": self._data_file}

    def _dtype_shape(self, name: str) -> tuple[str, tuple[int, ...]]:
        if name in self.specs:
            return self.specs[name].dtype, self.specs[name].shape
        f = layout.INDEX_FEATURES[name]
        return f["dtype"], tuple(f["shape"])

    def _write_video(self, key: str, seq: Any) -> dict[str, Any]:
        slot = self._videos[key]
        limit = self.video_files_size_in_mb * 2**20
        if slot.encoder is not None and slot.encoder.bytes_written >= limit:
            slot.encoder.close()
            slot.encoder = None
            slot.chunk_index, slot.file_index = layout.next_chunk_file(
                slot.chunk_index, slot.file_index, self.chunks_size
            )
        if slot.encoder is None:
            h, w, _ = self.image_shapes[key]
            path = self.root / layout.VIDEO_PATH.format(
                video_key=key, chunk_index=slot.chunk_index, file_index=slot.file_index
            )
            slot.encoder = VideoFileEncoder(path, self.fps, h, w, self.video)
        t0, t1 = slot.encoder.add_episode(seq)
        return {
            f"videos/{key}/chunk_index": slot.chunk_index,
            f"videos/{key}/file_index": slot.file_index,
            f"videos/{key}/from_timestamp": t0,
            f"videos/{key}/to_timestamp": t1,
        }

    # ---- finishing ----------------------------------------------------------------------

    def _close_files(self) -> None:
        with contextlib.suppress(Exception):
            if self._data_writer is not None:
                self._data_writer.close()
        self._data_writer = None
        for slot in self._videos.values():
            with contextlib.suppress(Exception):
                if slot.encoder is not None:
                    slot.encoder.close()
            slot.encoder = None

    def abort(self) -> None:
        """Close open files without marking the dataset complete (no info.json)."""
        if self._state == "open":
            self._state = "aborted"
        self._close_files()

    def finalize(self) -> Path:
        """Close the streams and write the metadata; info.json goes last, atomically."""
        if self._state == "finalized":
            return self.root
        if self._state != "open":
            raise RuntimeError(f"writer is {self._state}; the dataset cannot be finalized")
        if not self._episodes:
            raise ValueError(f"no episodes were added to {self.root}; nothing to finalize")
        try:
            if self._data_writer is not None:
                self._data_writer.close()
                self._data_writer = None
            for slot in self._videos.values():
                if slot.encoder is not None:
                    slot.encoder.close()
                    slot.encoder = None
            layout.write_json_atomic(self.root / layout.STATS_PATH, to_json(self._global_stats()))
            self._write_tasks()
            self._write_episodes()
            layout.write_json_atomic(self.root / layout.INFO_PATH, self._info())
        except BaseException:
            self._state = "failed"
            self._close_files()
            raise
        self._state = "finalized"
        return self.root

    def _global_stats(self) -> dict[str, dict[str, np.ndarray]]:
        """Exact stats of every numeric column, read back one column at a time."""
        stats = {}
        for field in self._schema:
            parts = [
                from_arrow(
                    pq.read_table(p, columns=[field.name])[field.name],
                    self._dtype_shape(field.name)[1],
                )
                for p in self._data_files
            ]
            stats[field.name] = array_stats(np.concatenate(parts))
        for key, parts in self._image_stats.items():
            stats[key] = aggregate(parts)
        return stats

    def _write_tasks(self) -> None:
        names = sorted(self._tasks, key=self._tasks.__getitem__)
        table = pa.table(
            {
                "task_index": pa.array([self._tasks[n] for n in names], type=pa.int64()),
                "task": pa.array(names, type=pa.string()),
            }
        )
        # pandas metadata: LeRobot reads this file with pandas and indexes tasks by their text
        pandas_meta = {
            "index_columns": ["task"],
            "column_indexes": [],
            "columns": [
                {
                    "name": "task_index",
                    "field_name": "task_index",
                    "pandas_type": "int64",
                    "numpy_type": "int64",
                    "metadata": None,
                },
                {
                    "name": "task",
                    "field_name": "task",
                    "pandas_type": "unicode",
                    "numpy_type": "object",
                    "metadata": None,
                },
            ],
            "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.0",
        }
        table = table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
        pq.write_table(table, self.root / layout.TASKS_PATH)

    def _write_episodes(self) -> None:
        """All episodes' rows in one file (written aside, then renamed); after a resume the
        other metadata files go, their rows being in this one."""
        path = self.root / layout.EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        for row in self._episodes:
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(pa.Table.from_pylist(self._episodes), tmp)
        tmp.replace(path)
        for other in (self.root / layout.EPISODES_DIR).glob("*/*.parquet"):
            if other != path:
                other.unlink()
        extras = self.root / layout.EPISODE_EXTRAS_PATH
        if self._extras:
            tmp = extras.with_name(extras.name + ".tmp")
            pq.write_table(pa.Table.from_pylist(self._extras), tmp)
            tmp.replace(extras)

    def _info(self) -> dict[str, Any]:
        features: dict[str, Any] = {name: spec.to_json() for name, spec in self.specs.items()}
        for key, (h, w, c) in self.image_shapes.items():
            features[key] = {
                "dtype": "video",
                "shape": [h, w, c],
                "names": ["height", "width", "channels"],
                "info": video_info(self.video, self.fps, h, w),
            }
        features.update({k: dict(v) for k, v in layout.INDEX_FEATURES.items()})
        n = len(self._episodes)
        return {
            "codebase_version": layout.V30,
            "robot_type": self.robot_type,
            "total_episodes": n,
            "total_frames": self._total_frames,
            "total_tasks": len(self._tasks),
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": self.data_files_size_in_mb,
            "video_files_size_in_mb": self.video_files_size_in_mb,
            "fps": self.fps,
            "splits": {"train": f"0:{n}"},
            "data_path": layout.DATA_PATH,
            "video_path": layout.VIDEO_PATH if self.image_shapes else None,
            "features": features,
        }

    def __enter__(self) -> LeRobotWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finalize()
        else:
            self.abort()
