"""`python -m rtvla.datasets.inspect DIR [--episode I] [--check] [--json]`: what a dataset holds.

Prints version, robot, rate, episode/frame/task counts, features with shapes and stats,
cameras with their video files, and episode lengths. `--episode I` loads one episode and
prints its arrays; `--check` loads every episode (videos decoded) and reports any that fail,
exiting non-zero, which is how to vet a recording before training on it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import av
import numpy as np

from rtvla.datasets.reader import LeRobotDataset
from rtvla.datasets.video import probe


def _size_mb(paths: list[Path]) -> float:
    return sum(p.stat().st_size for p in paths) / 2**20


def summary(ds: LeRobotDataset) -> dict[str, Any]:
    """The dataset's vital signs as plain JSON-able values."""
    lengths = ds.lengths
    stats = ds.stats
    features = {}
    for name, ft in ds.features.items():
        entry: dict[str, Any] = {"dtype": ft.get("dtype"), "shape": list(ft["shape"])}
        s = stats.get(name)
        if s is not None and "mean" in s and ft.get("dtype") not in ("video", "image"):
            entry["mean_range"] = [float(np.min(s["mean"])), float(np.max(s["mean"]))]
            entry["min"] = float(np.min(s["min"])) if "min" in s else None
            entry["max"] = float(np.max(s["max"])) if "max" in s else None
        features[name] = entry
    cameras = {}
    for key in ds.video_keys:
        ft = ds.features[key]
        info = ft.get("info") or ft.get("video_info") or {}
        videos = ds.root / "videos"  # v3.0: videos/<key>/chunk-*/; v2.x: videos/chunk-*/<key>/
        files = sorted(set(videos.glob(f"{key}/*/*.mp4")) | set(videos.glob(f"*/{key}/*.mp4")))
        probes = []
        for f in files:
            try:
                probes.append(probe(f))
            except (av.error.FFmpegError, IndexError):  # unreadable: --check reports it
                probes.append({"codec": None, "frames": 0})
        cameras[key] = {
            "shape": list(ft["shape"]),
            "codec": info.get("video.codec") or next((p["codec"] for p in probes), None),
            "files": len(files),
            "frames": sum(p["frames"] for p in probes),
            "size_mb": round(_size_mb(files), 3),
        }
    data_files = sorted((ds.root / "data").rglob("*.parquet"))
    return {
        "root": str(ds.root),
        "version": ds.version,
        "robot_type": ds.robot_type,
        "fps": ds.fps,
        "episodes": ds.num_episodes,
        "frames": ds.num_frames,
        "duration_s": round(ds.num_frames / ds.fps, 3),
        "tasks": ds.tasks,
        "episode_length": {
            "min": int(lengths.min()) if len(lengths) else 0,
            "median": float(np.median(lengths)) if len(lengths) else 0.0,
            "max": int(lengths.max()) if len(lengths) else 0,
        },
        "features": features,
        "cameras": cameras,
        "data_files": {"count": len(data_files), "size_mb": round(_size_mb(data_files), 3)},
    }


def _print_summary(s: dict[str, Any]) -> None:
    print(f"{s['root']}  (LeRobot {s['version']})")
    print(f"robot {s['robot_type']}  fps {s['fps']}")
    length = s["episode_length"]
    print(
        f"episodes {s['episodes']}  frames {s['frames']}  ({s['duration_s']} s)  "
        f"length min/median/max {length['min']}/{length['median']:g}/{length['max']}"
    )
    print(f"tasks {len(s['tasks'])}:")
    for i, task in enumerate(s["tasks"]):
        print(f"  [{i}] {task}")
    print("features:")
    for name, ft in s["features"].items():
        extra = ""
        if "mean_range" in ft:
            extra = f"  min {ft['min']:.4g}  max {ft['max']:.4g}"
        print(f"  {name:<36} {ft['dtype']:<8} {tuple(ft['shape'])!s:<14}{extra}")
    if s["cameras"]:
        print("cameras:")
        for key, cam in s["cameras"].items():
            print(
                f"  {key:<36} {tuple(cam['shape'])!s:<14} {cam['codec']}  "
                f"{cam['files']} file(s), {cam['frames']} frames, {cam['size_mb']} MB"
            )
    print(f"data: {s['data_files']['count']} parquet file(s), {s['data_files']['size_mb']} MB")


def _print_episode(ds: LeRobotDataset, index: int) -> None:
    ep = ds.episode(index)
    print(f"episode {index}: task {ep['task']!r}")
    for key, value in ep.items():
        if isinstance(value, np.ndarray):
            print(f"  {key:<36} {value.dtype!s:<8} {value.shape}")


def check(ds: LeRobotDataset) -> list[str]:
    """Load every episode; returns one line per episode that failed."""
    problems = []
    for index in ds.episode_indices:
        try:
            ep = ds.episode(index)
            length = int(ds.episode_meta(index)["length"])
            bad = [k for k, v in ep.items() if isinstance(v, np.ndarray) and len(v) != length]
            if bad:
                problems.append(f"episode {index}: {bad} do not have {length} frames")
        except Exception as exc:
            problems.append(f"episode {index}: {type(exc).__name__}: {exc}")
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rtvla.datasets.inspect", description=__doc__)
    parser.add_argument("root", type=Path, help="dataset directory")
    parser.add_argument("--episode", type=int, default=None, help="also load and show this episode")
    parser.add_argument("--check", action="store_true", help="load every episode, report failures")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = parser.parse_args(argv)
    try:
        ds = LeRobotDataset(args.root)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    s = summary(ds)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        _print_summary(s)
    if args.episode is not None:
        _print_episode(ds, args.episode)
    if args.check:
        problems = check(ds)
        for line in problems:
            print(f"FAIL {line}")
        print(f"check: {ds.num_episodes - len(problems)}/{ds.num_episodes} episodes load")
        return 1 if problems else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
