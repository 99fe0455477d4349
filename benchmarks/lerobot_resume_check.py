"""Check by hand that LeRobot can resume (append to) an rtvla camera dataset and load it
again, and that rtvla then reads every episode. LeRobot is not a dependency of rtvla: this
runs in a separate environment that has it (LeRobot 0.6.1 needs Python >= 3.12), e.g.

    python3.12 -m venv /tmp/lrvenv && /tmp/lrvenv/bin/pip install "lerobot[dataset]==0.6.1"
    python benchmarks/lerobot_resume_check.py --lerobot-python /tmp/lrvenv/bin/python

Steps: rtvla collects 2 camera demonstrations (`rtvla collect`, one 64x48 camera); LeRobot's
`LeRobotDataset.resume` appends one episode built from episode 0's frames and finalizes;
LeRobot loads the dataset anew and reads a frame of the first and of the appended episode;
rtvla reads all three episodes (the appended one equals episode 0's values) and then
appends a fourth (`rtvla collect --resume`), which LeRobot loads once more.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

LEROBOT_APPEND = r"""
import sys, numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root, src = sys.argv[1], sys.argv[2]
data = np.load(src)
ds = LeRobotDataset.resume("local/rtvla", root=root)
n = len(data["action"])
for i in range(n):
    ds.add_frame({
        "observation.state": data["state"][i],
        "action": data["action"][i],
        "observation.images.top": data["top"][i],
        "task": str(data["task"]),
    })
ds.save_episode()
ds.finalize()
print("appended; total_episodes", ds.meta.total_episodes)
"""

LEROBOT_LOAD = r"""
import sys, json
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/rtvla", root=sys.argv[1])
first = ds[0]
last = ds[len(ds) - 1]
print(json.dumps({
    "episodes": ds.meta.total_episodes,
    "frames": len(ds),
    "last_episode_index": int(last["episode_index"]),
    "image_shape": list(first["observation.images.top"].shape),
    "stats_q01_top": ds.meta.stats["observation.images.top"]["q01"].tolist(),
}))
"""


def run(cmd: list[str]) -> str:
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    return out.stdout


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lerobot-python", required=True, help="a Python with lerobot installed")
    ap.add_argument("--dir", type=Path, help="work directory (default: a temporary one)")
    args = ap.parse_args()
    import numpy as np

    from rtvla.datasets import LeRobotDataset

    work = args.dir or Path(tempfile.mkdtemp(prefix="lerobot_resume_"))
    root = work / "ds"
    cams = ["--set", "robot.params.cameras=[top]", "--set", "robot.params.width=64"]
    cams += ["--set", "robot.params.height=48", "--no-progress"]
    collect = [sys.executable, "-m", "rtvla.cli.main", "collect"]
    collect += ["configs/collect_transfer_cube.yaml", "--out", str(root), *cams]
    run([*collect, "--episodes", "2"])
    ep0 = LeRobotDataset(root).episode(0)
    src = work / "ep0.npz"
    np.savez(
        src,
        state=ep0["observation.state"],
        action=ep0["action"],
        top=ep0["observation.images.top"],
        task=ep0["task"],
    )
    print(run([args.lerobot_python, "-c", LEROBOT_APPEND, str(root), str(src)]).strip())
    loaded = json.loads(run([args.lerobot_python, "-c", LEROBOT_LOAD, str(root)]))
    print("LeRobot loads it:", loaded)
    ds = LeRobotDataset(root)
    assert ds.episode_indices == [0, 1, 2], ds.episode_indices
    appended = ds.episode(2)
    assert np.array_equal(appended["action"], ep0["action"]), "appended actions differ"
    print(f"rtvla reads it: {ds.num_episodes} episodes, appended episode's actions equal")
    run([*collect, "--episodes", "1", "--resume"])
    again = json.loads(run([args.lerobot_python, "-c", LEROBOT_LOAD, str(root)]))
    print("after rtvla collect --resume, LeRobot loads it:", again)
    assert again["episodes"] == 4 and again["last_episode_index"] == 3
    print("OK")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
