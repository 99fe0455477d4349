"""LeRobotDataset file layout: path templates, info.json, feature specs.

The constants follow LeRobot's published layouts so datasets written here load in LeRobot
and datasets recorded with LeRobot load here:

- v3.0 packs many episodes per file (`data/chunk-NNN/file-NNN.parquet`,
  `videos/<key>/chunk-NNN/file-NNN.mp4`) and locates each episode through
  `meta/episodes/chunk-NNN/file-NNN.parquet`.
- v2.1 stores one parquet and one mp4 per episode and describes episodes in JSON lines.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

V30 = "v3.0"
V21 = "v2.1"
SUPPORTED_VERSIONS = ("v3.0", "v2.1", "v2.0")

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
EPISODES_PATH = EPISODES_DIR + "/" + CHUNK_FILE + ".parquet"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
# rtvla's own per-episode columns (success, seed, condition, ...): kept out of meta/episodes,
# whose files LeRobot loads as one table (an appended file must have the same columns)
EPISODE_EXTRAS_PATH = "meta/rtvla_episode_metadata.parquet"
# the columns meta/episodes rows have in LeRobot's layout (plus stats/, data/, videos/, meta/)
EPISODE_COLUMNS = ("episode_index", "tasks", "length", "dataset_from_index", "dataset_to_index")
EPISODE_COLUMN_PREFIXES = ("stats/", "data/", "videos/", "meta/episodes/")

LEGACY_EPISODES_PATH = "meta/episodes.jsonl"
LEGACY_EPISODES_STATS_PATH = "meta/episodes_stats.jsonl"
LEGACY_TASKS_PATH = "meta/tasks.jsonl"
LEGACY_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
LEGACY_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"

DEFAULT_CHUNKS_SIZE = 1000  # files per chunk directory
DEFAULT_DATA_FILE_MB = 100
DEFAULT_VIDEO_FILE_MB = 500

IMAGE_PREFIX = "observation.images."

# Per-frame bookkeeping columns every LeRobot dataset has; the writer fills them in.
INDEX_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
GENERATED_COLUMNS = ("frame_index", "episode_index", "index", "task_index")
VISUAL_DTYPES = ("video", "image")


@dataclass(frozen=True)
class FeatureSpec:
    """One numeric per-frame feature: dtype, per-frame shape and optional component names."""

    dtype: str = "float32"
    shape: tuple[int, ...] = (1,)
    names: list[str] | None = field(default=None)

    def to_json(self) -> dict[str, Any]:
        return {"dtype": self.dtype, "shape": list(self.shape), "names": self.names}


def feature_spec(name: str, value: Any) -> FeatureSpec:
    """Accept `(14,)` or `{"shape": (14,), "dtype": "float32", "names": [...]}` for a feature."""
    if "/" in name:
        raise ValueError(f"feature name {name!r} must not contain '/'")
    if name in INDEX_FEATURES:
        raise ValueError(f"feature {name!r} is a bookkeeping column and is written automatically")
    if isinstance(value, Mapping):
        unknown = set(value) - {"shape", "dtype", "names"}
        if unknown:
            raise ValueError(f"feature {name!r}: unknown keys {sorted(unknown)}")
        shape, dtype, names = value.get("shape"), value.get("dtype", "float32"), value.get("names")
    else:
        shape, dtype, names = value, "float32", None
    if isinstance(shape, int):
        shape = (shape,)
    try:
        shape = tuple(int(s) for s in shape)
    except TypeError as exc:
        raise ValueError(f"feature {name!r}: shape must be a tuple of ints, got {shape!r}") from exc
    if not shape or any(s <= 0 for s in shape):
        raise ValueError(f"feature {name!r}: shape must be non-empty and positive, got {shape}")
    try:
        kind = np.dtype(dtype).kind
    except TypeError as exc:
        raise ValueError(f"feature {name!r}: unknown dtype {dtype!r}") from exc
    if kind not in "fiub":
        raise ValueError(f"feature {name!r}: dtype must be numeric or bool, got {dtype!r}")
    if names is not None:
        names = list(names)
        if len(names) != int(np.prod(shape)):
            raise ValueError(f"feature {name!r}: {len(names)} names for shape {shape}")
    return FeatureSpec(dtype=np.dtype(dtype).name, shape=shape, names=names)


def video_key(camera: str) -> str:
    """`top` -> `observation.images.top`; a full key is kept as it is."""
    if not camera or "/" in camera:
        raise ValueError(f"camera name {camera!r} must be non-empty and contain no '/'")
    return camera if camera.startswith(IMAGE_PREFIX) else IMAGE_PREFIX + camera


def camera_name(key: str) -> str:
    """`observation.images.top` -> `top`; other visual keys are returned whole."""
    return key[len(IMAGE_PREFIX) :] if key.startswith(IMAGE_PREFIX) else key


def next_chunk_file(chunk_index: int, file_index: int, chunks_size: int) -> tuple[int, int]:
    """The (chunk, file) pair after this one: a chunk holds `chunks_size` files."""
    if file_index + 1 >= chunks_size:
        return chunk_index + 1, 0
    return chunk_index, file_index + 1


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temporary file and rename it, so readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=4, ensure_ascii=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_json(path: Path) -> Any:
    with open(path) as f:
        return json.load(f)


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """JSON lines, skipping blank lines; a bad line is reported with its number."""
    rows = []
    with open(path) as f:
        for n, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not valid JSON ({exc})") from exc
    return rows
