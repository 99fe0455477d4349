"""The loop's scheduling is rtvla's to set: native libraries may not change it behind its back."""

import os

import numpy as np

from rtvla.datasets.video import VideoFileEncoder, VideoOptions
from rtvla.scheduling import current_scheduling, keep_scheduling


def test_av1_encoding_leaves_the_thread_scheduling_alone(tmp_path):
    before = current_scheduling()
    enc = VideoFileEncoder(tmp_path / "v.mp4", 10, 32, 32, VideoOptions(codec="av1"))
    frames = np.random.default_rng(0).integers(0, 255, (4, 32, 32, 3), dtype=np.uint8)
    enc.add_episode(frames)
    enc.close()
    assert current_scheduling() == before
    assert (tmp_path / "v.mp4").stat().st_size > 0


def test_keep_scheduling_restores_a_changed_affinity():
    before = current_scheduling()
    cpus = sorted(os.sched_getaffinity(0))
    with keep_scheduling():
        os.sched_setaffinity(0, cpus[:1])
    assert current_scheduling() == before
