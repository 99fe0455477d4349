"""LeRobotDataset v3.0 recording and reading (v3.0 and v2.1), for demonstrations and training.

w = LeRobotWriter(root, fps=50, robot_type="aloha", features={"action": (14,)}, ...)
w.add_episode(frames={...}, task="prompt")
w.finalize()
ds = LeRobotDataset(root); ds.episode(0)
"""

from rtvla.datasets.reader import LeRobotDataset
from rtvla.datasets.video import VideoOptions
from rtvla.datasets.writer import LeRobotWriter

__all__ = ["LeRobotDataset", "LeRobotWriter", "VideoOptions"]
