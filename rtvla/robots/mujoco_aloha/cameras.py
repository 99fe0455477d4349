"""Simulated cameras: frames acquired on a fixed-rate grid, delayed like a real camera.

Frame k of an episode shows the physics state at the step nearest `t0 + k / fps` (its true
acquisition time). The camera reports stamp = acquisition + timestamp offset, and the host
receives the frame at stamp + readout. Frames are rendered on demand from the qpos recorded at
acquisition, so a frame nobody looks at costs nothing. Three frames "before" the episode (the
robot standing in its start pose) make images available from the first observation on.
"""

from __future__ import annotations

import collections
import os
import queue
import threading
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; set before the renderer loads

import mujoco
import numpy as np

from rtvla.robots.delays import DelayProcess, DelaySpec
from rtvla.robots.mujoco_aloha.render_worker import ProcessRenderer, SceneKey
from rtvla.robots.mujoco_aloha.renderer import FrameRenderer

PREROLL_FRAMES = 3


@dataclass
class Frame:
    index: int
    t_acq: float  # true acquisition time (analysis only)
    stamp: float  # what the camera reports
    received: float  # when the host has the image
    qpos: np.ndarray
    image: np.ndarray | None = None
    ready: threading.Event = field(default_factory=threading.Event)


class CameraRig:
    """All cameras of the robot, their frame schedules and delays."""

    def __init__(
        self,
        model: mujoco.MjModel,
        names: list[str],
        width: int,
        height: int,
        fps: float,
        offset: DelaySpec,
        readout: DelaySpec,
        dt: float,
        scene: SceneKey | None = None,
    ) -> None:
        for name in names:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
                cams = [model.camera(i).name for i in range(model.ncam)]
                raise ValueError(f"robot.params.cameras: the scene has no camera {name!r} ({cams})")
        self.model = model
        self.scene = scene  # lets a render subprocess rebuild the model
        self.names = list(names)
        self.width, self.height, self.fps = width, height, fps
        self.offset, self.readout = offset, readout
        self.dt = dt
        self.frames: dict[str, collections.deque[Frame]] = {
            n: collections.deque(maxlen=16) for n in self.names
        }
        self.rng = np.random.default_rng(0)
        self._offset: dict[str, DelayProcess] = {}
        self._readout: dict[str, DelayProcess] = {}
        self.t0 = 0.0
        self._next_index = 0
        self._next_step = 0
        self._last_received = {n: -np.inf for n in self.names}
        self.renderer: FrameRenderer | None = None
        self._frames_lock = threading.Lock()  # frames are appended and read by several threads
        self._work = threading.Event()
        self._closing = False
        self._thread: threading.Thread | None = None
        self.render_late = 0  # observations that found their newest frame not yet rendered
        self.frames_skipped = 0  # frames the render thread skipped for a newer one
        self.error: BaseException | None = None  # why the render thread stopped, if it did
        self.pool_size = 0  # virtual clock: render ahead in this many subprocesses
        self._pool_queue: queue.Queue | None = None
        self._pool: list[tuple[threading.Thread, ProcessRenderer]] = []

    @property
    def enabled(self) -> bool:
        return bool(self.names)

    def frame_step(self, k: int) -> int:
        return round(k / self.fps / self.dt)

    def reset(self, t0: float, qpos0: np.ndarray, rng: np.random.Generator) -> None:
        self.rng = rng
        self.t0 = t0
        # per camera, its timestamp offset and readout as delay processes (frames in order)
        self._offset = {
            n: DelayProcess(self.offset, r, t0)
            for n, r in zip(self.names, rng.spawn(len(self.names)), strict=True)
        }
        self._readout = {
            n: DelayProcess(self.readout, r, t0)
            for n, r in zip(self.names, rng.spawn(len(self.names)), strict=True)
        }
        self._next_index = 0
        self._next_step = 0
        with self._frames_lock:
            for name in self.names:
                self.frames[name].clear()
                self._last_received[name] = -np.inf
        for k in range(-PREROLL_FRAMES, 0):
            self._acquire(k, t0 + k / self.fps, qpos0)

    def on_step(self, step: int, t: float, qpos: np.ndarray) -> None:
        """Called after each physics step (and once for step 0 at reset)."""
        if step < self._next_step or not self.names:
            return  # the common case: no frame is due at this step
        while self._next_step <= step:
            if self._next_step == step:
                self._acquire(self._next_index, t, qpos)
            self._next_index += 1
            self._next_step = self.frame_step(self._next_index)

    def _acquire(self, k: int, t_acq: float, qpos: np.ndarray) -> None:
        if self.pool_size and self._pool_queue is None and self.scene is not None:
            self._start_pool()
        for name in self.names:
            stamp = t_acq + self._offset[name].at(t_acq)
            received = max(stamp + self._readout[name].at(t_acq), self._last_received[name])
            self._last_received[name] = received
            frame = Frame(k, t_acq, stamp, received, qpos.copy())
            with self._frames_lock:
                self.frames[name].append(frame)
            if self._pool_queue is not None:
                self._pool_queue.put((name, frame))
        if self._thread is not None:
            self._work.set()

    def latest(self, name: str, now: float) -> Frame | None:
        """The newest frame of camera `name` the host has received by `now`, rendered."""
        if self.error is not None:
            raise RuntimeError(f"camera rendering failed: {self.error!r}")
        with self._frames_lock:
            frames = list(self.frames[name])
        for frame in reversed(frames):
            if frame.received > now + 1e-9:
                continue
            if frame.image is None:
                if self._thread is not None:  # real time: never wait for the render thread
                    self.render_late += 1
                    continue
                if self._pool_queue is not None:  # virtual time: wait, the result is the same
                    frame.ready.wait(60.0)
                    if self.error is not None or frame.image is None:
                        raise RuntimeError(f"camera rendering failed: {self.error!r}")
                else:
                    self._render_inline(name, frame)
            return frame
        return None

    def _render_inline(self, name: str, frame: Frame) -> None:
        if self.renderer is None:
            self.renderer = FrameRenderer(self.model, self.width, self.height)
        frame.image = self.renderer.render(frame.qpos, name)
        frame.ready.set()

    # --- virtual time: render ahead in subprocesses ----------------------------------------

    def _start_pool(self) -> None:
        """Every acquired frame goes to a pool of render subprocesses as soon as it exists,
        so rendering overlaps the physics and the policy. An image is a pure function of the
        recorded joint configuration, so results do not depend on timing; `latest()` waits
        for a frame that is not done yet."""
        assert self.scene is not None
        renderers = [
            ProcessRenderer(self.scene, self.width, self.height, nice=0, wait=False)
            for _ in range(self.pool_size)
        ]
        for r in renderers:
            r.wait_ready()
        self._pool_queue = queue.Queue()

        def work(renderer: ProcessRenderer, jobs: queue.Queue) -> None:
            while True:
                item = jobs.get()
                if item is None:
                    return
                name, frame = item
                try:
                    frame.image = renderer.render(frame.qpos, name)
                except BaseException as exc:
                    self.error = exc
                finally:
                    frame.ready.set()

        for r in renderers:
            t = threading.Thread(target=work, args=(r, self._pool_queue), daemon=True)
            t.start()
            self._pool.append((t, r))

    def _stop_pool(self) -> None:
        if self._pool_queue is not None:
            for _ in self._pool:
                self._pool_queue.put(None)
            for t, r in self._pool:
                t.join(timeout=5)
                r.close()
        self._pool = []
        self._pool_queue = None

    # --- real time: a render thread ------------------------------------------------------

    def wait_first_frames(self, timeout: float = 5.0) -> bool:
        """Block until each camera's newest frame (the last pre-episode one, after a reset)
        has been rendered by the render thread; False on timeout."""
        with self._frames_lock:
            newest = [self.frames[n][-1] for n in self.names if self.frames[n]]
        return all(f.ready.wait(timeout) for f in newest)

    @property
    def running(self) -> bool:
        """The render thread is up (or there is nothing to render)."""
        return not self.enabled or self._thread is not None

    def start_thread(self, worker: str = "process", now=None) -> None:
        """Render acquired frames in the background (real clock).

        A thread always renders the newest unrendered frame of each camera and skips older
        ones: when rendering cannot keep up with the frame rate, images get sparser, never
        staler. With `worker="process"` the thread only dispatches to a low-priority render
        subprocess (see render_worker.py); with "thread" it renders itself.
        """
        if not self.enabled or self._thread is not None:
            return
        started = threading.Event()
        errors: list[BaseException] = []
        self._closing = False

        def work() -> None:
            try:
                if worker == "process" and self.scene is not None:
                    renderer = ProcessRenderer(self.scene, self.width, self.height)
                else:
                    renderer = FrameRenderer(self.model, self.width, self.height)
            except BaseException as exc:
                errors.append(exc)
                started.set()
                return
            started.set()
            try:
                while not self._closing:
                    self._work.wait(0.1)
                    self._work.clear()
                    for name in self.names:
                        with self._frames_lock:
                            todo = [
                                f
                                for f in self.frames[name]
                                if f.image is None and not f.ready.is_set()
                            ]
                        if not todo:
                            continue
                        for old in todo[:-1]:
                            if not old.ready.is_set():
                                old.ready.set()  # skipped: it will never have an image
                                self.frames_skipped += 1
                        newest = todo[-1]
                        image = renderer.render(newest.qpos, name)
                        if now is not None:  # the host has it from now, if later than due
                            newest.received = max(newest.received, now())
                        newest.image = image  # after `received`: a reader sees both or none
                        newest.ready.set()
            except BaseException as exc:  # surfaced by the next observation
                self.error = exc
            finally:
                renderer.close()

        self._thread = threading.Thread(target=work, name="mujoco-render", daemon=True)
        self._thread.start()
        started.wait()
        if errors:
            self._thread = None
            raise errors[0]
        self._work.set()  # frames acquired before the thread existed

    def close(self) -> None:
        if self._thread is not None:
            self._closing = True
            self._work.set()
            self._thread.join(timeout=5)
        self._thread = None
        self._stop_pool()
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
