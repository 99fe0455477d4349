"""Read LeRobotDataset directories, v3.0 or v2.1 (and v2.0), one episode at a time.

The version comes from `meta/info.json` `codebase_version`. v3.0 episodes are found through
`meta/episodes/*/*.parquet` (which data file, which video file, where in it); v2.x episodes
have their own parquet and mp4 files named from the `data_path` / `video_path` templates.
Reading an episode reads only its rows (row-group statistics prune the rest) and decodes
only its frames (the video is seeked to the episode's first timestamp).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rtvla.datasets import layout
from rtvla.datasets.columns import from_arrow
from rtvla.datasets.stats import Stats, aggregate, from_json
from rtvla.datasets.video import decode_frames


class LeRobotDataset:
    """A LeRobot dataset on disk. `episode(i)` returns one episode as numpy arrays."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        info_path = self.root / layout.INFO_PATH
        if not info_path.exists():
            if not self.root.exists():
                raise FileNotFoundError(f"no dataset at {self.root}: directory does not exist")
            if (self.root / "data").exists():
                raise ValueError(
                    f"{self.root} has data but no {layout.INFO_PATH}: an unfinished recording "
                    "(the writer's finalize() never ran)"
                )
            raise FileNotFoundError(f"{self.root} has no {layout.INFO_PATH}: not a LeRobot dataset")
        self.info: dict[str, Any] = layout.read_json(info_path)
        version = self.info.get("codebase_version")
        if version not in layout.SUPPORTED_VERSIONS:
            raise ValueError(
                f"{info_path}: codebase_version {version!r} is not supported "
                f"(supported: {', '.join(layout.SUPPORTED_VERSIONS)})"
            )
        for key in ("fps", "features", "data_path"):
            if key not in self.info:
                raise ValueError(f"{info_path}: missing {key!r}")
        self.version: str = version
        self.fps: int = self.info["fps"]
        self.robot_type: str | None = self.info.get("robot_type")
        self.features: dict[str, dict[str, Any]] = {
            name: {**ft, "shape": tuple(ft.get("shape") or (1,))}
            for name, ft in self.info["features"].items()
        }
        self.video_keys = [k for k, f in self.features.items() if f.get("dtype") == "video"]
        self.image_keys = [k for k, f in self.features.items() if f.get("dtype") == "image"]
        self.cameras = [layout.camera_name(k) for k in self.video_keys + self.image_keys]
        self.chunks_size: int = int(self.info.get("chunks_size", layout.DEFAULT_CHUNKS_SIZE))
        if self.version == layout.V30:
            rows, self.tasks = self._load_v30_meta()
        else:
            rows, self.tasks = self._load_v2_meta()
        self._rows = {int(r["episode_index"]): r for r in rows}
        self.episode_indices: list[int] = sorted(self._rows)
        self._stats: dict[str, Stats] | None = None

    # ---- metadata -----------------------------------------------------------------------

    def _load_v30_meta(self) -> tuple[list[dict[str, Any]], list[str]]:
        files = sorted((self.root / layout.EPISODES_DIR).glob("*/*.parquet"))
        if not files:
            raise FileNotFoundError(f"{self.root / layout.EPISODES_DIR}: no episode metadata files")
        tables = []
        for path in files:
            names = [n for n in pq.read_schema(path).names if not n.startswith("stats/")]
            tables.append(pq.read_table(path, columns=names))
        rows = pa.concat_tables(tables, promote_options="default").to_pylist()
        extras_path = self.root / layout.EPISODE_EXTRAS_PATH
        if extras_path.exists():  # rtvla's own columns (success, seed, condition, ...)
            extras = {int(r["episode_index"]): r for r in pq.read_table(extras_path).to_pylist()}
            for row in rows:
                extra = extras.get(int(row["episode_index"]), {})
                row.update({k: v for k, v in extra.items() if v is not None})
        tasks_path = self.root / layout.TASKS_PATH
        if not tasks_path.exists():
            raise FileNotFoundError(f"{tasks_path} missing")
        table = pq.read_table(tasks_path)
        text_col = next(
            (c for c in ("task", "__index_level_0__") if c in table.column_names),
            next((f.name for f in table.schema if pa.types.is_string(f.type)), None),
        )
        if text_col is None or "task_index" not in table.column_names:
            raise ValueError(f"{tasks_path}: needs a task_index column and a task text column")
        return rows, self._task_list(table["task_index"].to_pylist(), table[text_col].to_pylist())

    def _load_v2_meta(self) -> tuple[list[dict[str, Any]], list[str]]:
        for rel in (layout.LEGACY_EPISODES_PATH, layout.LEGACY_TASKS_PATH):
            if not (self.root / rel).exists():
                raise FileNotFoundError(f"{self.root / rel} missing ({self.version} layout)")
        rows = layout.read_jsonl(self.root / layout.LEGACY_EPISODES_PATH)
        tasks = layout.read_jsonl(self.root / layout.LEGACY_TASKS_PATH)
        return rows, self._task_list([t["task_index"] for t in tasks], [t["task"] for t in tasks])

    @staticmethod
    def _task_list(indices: list[int], texts: list[str]) -> list[str]:
        out = [""] * (max(indices) + 1 if indices else 0)
        for i, text in zip(indices, texts, strict=True):
            out[int(i)] = text
        return out

    @property
    def num_episodes(self) -> int:
        return len(self._rows)

    @property
    def num_frames(self) -> int:
        return int(self.info.get("total_frames", sum(r["length"] for r in self._rows.values())))

    @property
    def lengths(self) -> np.ndarray:
        """Frames per episode, in episode-index order."""
        return np.array([self._rows[i]["length"] for i in self.episode_indices], dtype=np.int64)

    @property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {name: ft["shape"] for name, ft in self.features.items()}

    def episode_meta(self, index: int) -> dict[str, Any]:
        """The episode's metadata row (length, tasks, file locations, extra columns)."""
        return dict(self._row(index))

    def _row(self, index: int) -> dict[str, Any]:
        try:
            return self._rows[int(index)]
        except KeyError:
            raise IndexError(
                f"episode {index} not in {self.root} ({self.num_episodes} episodes)"
            ) from None

    @property
    def stats(self) -> dict[str, Stats]:
        """Dataset statistics per feature (mean, std, min, max, count, and quantiles if stored)."""
        if self._stats is None:
            self._stats = self._load_stats()
        return self._stats

    def _load_stats(self) -> dict[str, Stats]:
        path = self.root / layout.STATS_PATH
        if path.exists():
            return from_json(layout.read_json(path))
        legacy = self.root / layout.LEGACY_EPISODES_STATS_PATH
        if not legacy.exists():
            return {}
        per_key: dict[str, list[Stats]] = {}
        for line in layout.read_jsonl(legacy):
            for key, s in from_json(line["stats"]).items():
                per_key.setdefault(key, []).append(s)
        return {key: aggregate(parts) for key, parts in per_key.items()}

    # ---- episodes -----------------------------------------------------------------------

    def data_path(self, index: int) -> Path:
        row = self._row(index)
        if self.version == layout.V30:
            rel = self.info["data_path"].format(
                chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
            )
        else:
            rel = self.info["data_path"].format(
                episode_chunk=int(index) // self.chunks_size, episode_index=int(index)
            )
        return self.root / rel

    def video_location(self, index: int, key: str) -> tuple[Path, float]:
        """(mp4 path, timestamp of the episode's first frame in it) for one camera."""
        row = self._row(index)
        template = self.info.get("video_path")
        if not template:
            raise ValueError(f"{self.root}: info.json has no video_path but {key} is a video")
        if self.version == layout.V30:
            rel = template.format(
                video_key=key,
                chunk_index=row[f"videos/{key}/chunk_index"],
                file_index=row[f"videos/{key}/file_index"],
            )
            return self.root / rel, float(row[f"videos/{key}/from_timestamp"])
        rel = template.format(
            episode_chunk=int(index) // self.chunks_size, video_key=key, episode_index=int(index)
        )
        return self.root / rel, 0.0

    def episode(
        self, index: int, keys: Iterable[str] | None = None, decode_video: bool = True
    ) -> dict[str, Any]:
        """One episode: every feature as (T, *shape) arrays (cameras (T, H, W, 3) uint8),
        `timestamp` (T,), `task` (str) and `episode_index` (int).

        `keys` limits which features are loaded; `decode_video=False` skips the cameras.
        """
        row = self._row(index)
        wanted = self._wanted(keys, decode_video)
        length = int(row["length"])
        out: dict[str, Any] = {}

        columns = [k for k in wanted if self.features[k].get("dtype") != "video"]
        for extra in ("frame_index", "task_index"):
            if extra in self.features and extra not in columns:
                columns.append(extra)
        path = self.data_path(index)
        if not path.exists():
            raise FileNotFoundError(f"episode {index}: data file missing: {path}")
        filters = [("episode_index", "==", int(index))] if self.version == layout.V30 else None
        table = pq.read_table(path, columns=columns, filters=filters)
        if "frame_index" in table.column_names:
            table = table.sort_by("frame_index")
        if len(table) != length:
            raise ValueError(
                f"episode {index}: {path} has {len(table)} rows, metadata says {length}"
            )
        for key in columns:
            if key not in wanted:
                continue
            values = from_arrow(table[key], self.features[key]["shape"])
            if key in layout.INDEX_FEATURES:
                values = values.reshape(length)
            elif self.features[key].get("dtype") != "image":
                values = values.reshape(length, *self.features[key]["shape"])
            out[key] = values

        for key in wanted:
            if self.features[key].get("dtype") == "video":
                video, start = self.video_location(index, key)
                out[key] = decode_frames(video, start, length, self.fps)

        if "task_index" in table.column_names and len(table):
            task_index = int(table["task_index"][0].as_py())
            out["task"] = self.tasks[task_index] if task_index < len(self.tasks) else ""
        else:
            tasks = row.get("tasks") or [""]
            out["task"] = tasks[0]
        out["episode_index"] = int(index)
        return out

    def _wanted(self, keys: Iterable[str] | None, decode_video: bool) -> list[str]:
        bookkeeping = set(layout.GENERATED_COLUMNS)
        if keys is None:
            wanted = [k for k in self.features if k not in bookkeeping]
        else:
            wanted = list(keys)
            unknown = [k for k in wanted if k not in self.features or k in bookkeeping]
            if unknown:
                available = [k for k in self.features if k not in bookkeeping]
                raise KeyError(f"unknown features {unknown}; available: {available}")
        if not decode_video:
            wanted = [k for k in wanted if self.features[k].get("dtype") != "video"]
        return wanted

    def __len__(self) -> int:
        return self.num_episodes

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for index in self.episode_indices:
            yield self.episode(index)

    def __repr__(self) -> str:
        return (
            f"LeRobotDataset({str(self.root)!r}, version={self.version}, fps={self.fps}, "
            f"episodes={self.num_episodes}, frames={self.num_frames}, cameras={self.cameras})"
        )
