"""Camera rendering in a low-priority subprocess (real clock).

On a CPU, rendering three cameras at 30 fps keeps about a core busy; in the agent's process
that time competes with the event loop (for the GIL during scene updates and for the CPU).
A separate process at a lower scheduling priority leaves the loop alone: the parent only sends
a joint configuration (a few hundred bytes) and receives the image bytes. The child builds
the same scene from the task and condition, so nothing but numbers crosses the pipe.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SceneKey:
    """Enough to rebuild a scene model in another process."""

    task: str
    condition: str
    offscreen_samples: int = 0


def _serve(conn, key: SceneKey, width: int, height: int, nice: int) -> None:
    with contextlib.suppress(OSError):
        os.nice(nice)
    try:
        from rtvla.robots.mujoco_aloha.renderer import FrameRenderer
        from rtvla.robots.mujoco_aloha.tasks import get_task

        model = get_task(key.task).build_model(key.condition, key.offscreen_samples)
        renderer = FrameRenderer(model, width, height)
    except BaseException as exc:
        conn.send(f"render worker failed to start: {exc!r}")
        return
    conn.send("ready")
    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:  # the parent is gone
                return
            if msg is None:
                return
            camera, qpos = msg
            conn.send_bytes(renderer.render(qpos, camera).tobytes())
    finally:
        renderer.close()


class ProcessRenderer:
    """Same `render(qpos, camera)` / `close()` as FrameRenderer, done by a child process."""

    def __init__(
        self, key: SceneKey, width: int, height: int, nice: int = 5, wait: bool = True
    ) -> None:
        ctx = mp.get_context("spawn")  # no fork: the parent has threads and GL state
        self.conn, child = ctx.Pipe()
        self.shape = (height, width, 3)
        self.proc = ctx.Process(
            target=_serve, args=(child, key, width, height, nice), name="mujoco-render"
        )
        self.proc.daemon = True
        self.proc.start()
        child.close()
        if wait:
            self.wait_ready()

    def wait_ready(self) -> None:
        """Block until the child has built its scene (start several, then wait for all)."""
        try:
            status = self.conn.recv()
        except EOFError:
            self.proc.join(timeout=5)
            status = f"render worker died while starting (exit code {self.proc.exitcode})"
        if status != "ready":
            self.close()
            raise RuntimeError(status)

    def render(self, qpos: np.ndarray, camera: str) -> np.ndarray:
        self.conn.send((camera, np.asarray(qpos, dtype=np.float64)))
        return np.frombuffer(self.conn.recv_bytes(), dtype=np.uint8).reshape(self.shape)

    def close(self) -> None:
        with contextlib.suppress(OSError, BrokenPipeError, EOFError):
            self.conn.send(None)
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=5)
        self.conn.close()
