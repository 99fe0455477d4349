"""Camera streams as mp4 files through PyAV: encode many episodes into one file, decode one back.

Each episode starts on a forced keyframe, so reading an episode seeks straight to its first
frame instead of decoding the file from the beginning. Frames are placed by presentation
time (frame index = round(pts_seconds * fps)), which also reads files concatenated by other
tools whose episodes do not start on keyframes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

import av
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rtvla.scheduling import keep_scheduling

# codec name in info.json (as ffprobe reports it) -> (encoder, default crf, default preset)
_CODECS: dict[str, tuple[str, int, str]] = {
    "h264": ("libx264", 18, "veryfast"),
    "av1": ("libsvtav1", 30, "8"),
}


class VideoOptions(BaseModel):
    """How camera streams are encoded. Defaults keep smooth images within ~2 grey levels."""

    model_config = ConfigDict(extra="forbid")

    codec: Literal["h264", "av1"] = "h264"
    crf: int | None = Field(None, ge=0, le=63, description="quality; lower is better")
    preset: str | None = Field(None, description="speed/size trade-off of the encoder")
    gop: int | None = Field(None, ge=1, description="keyframe interval in frames; default fps")
    pix_fmt: Literal["yuv420p"] = "yuv420p"

    @property
    def encoder(self) -> str:
        return _CODECS[self.codec][0]

    def encoder_options(self, fps: int) -> dict[str, str]:
        _, crf, preset = _CODECS[self.codec]
        opts = {
            "crf": str(self.crf if self.crf is not None else crf),
            "preset": str(self.preset if self.preset is not None else preset),
            "g": str(self.gop if self.gop is not None else fps),
        }
        if self.codec == "h264":
            opts["forced-idr"] = "1"  # a forced keyframe is a real IDR: seekable
        return opts


def video_info(options: VideoOptions, fps: int, height: int, width: int) -> dict[str, Any]:
    """The `info` block LeRobot keeps for a video feature in info.json."""
    return {
        "video.height": height,
        "video.width": width,
        "video.codec": options.codec,
        "video.pix_fmt": options.pix_fmt,
        "is_depth_map": False,  # LeRobot >= 0.5's key (it migrates "video.is_depth_map")
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": False,
    }


class VideoFileEncoder:
    """One mp4 file that grows episode by episode; `close()` makes it playable."""

    def __init__(
        self, path: Path, fps: int, height: int, width: int, options: VideoOptions
    ) -> None:
        if height % 2 or width % 2:
            raise ValueError(
                f"{options.pix_fmt} video needs an even height and width, got {height}x{width}"
            )
        if options.codec == "av1":
            os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its banner unless told not to
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.height, self.width = fps, height, width
        self._pix_fmt = options.pix_fmt
        self._time_base = Fraction(1, fps)
        self._container = av.open(str(self.path), mode="w")
        try:
            self._stream = self._container.add_stream(options.encoder, rate=fps)
            self._stream.width, self._stream.height = width, height
            self._stream.pix_fmt = options.pix_fmt
            self._stream.options = options.encoder_options(fps)
            self._stream.thread_type = "AUTO"
        except Exception:
            self._container.close()
            raise
        self.frames_written = 0
        self.bytes_written = 0  # muxed packet bytes: exact even while the muxer buffers
        self._closed = False

    def add_episode(self, frames: Sequence[np.ndarray] | np.ndarray) -> tuple[float, float]:
        """Append frames (each HxWx3 uint8); returns the episode's (from, to) timestamps."""
        if self._closed:
            raise RuntimeError(f"{self.path}: encoder already closed")
        with keep_scheduling():
            return self._encode_episode(frames)

    def _encode_episode(self, frames: Sequence[np.ndarray] | np.ndarray) -> tuple[float, float]:
        start = self.frames_written
        for i, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame = frame.reformat(format=self._pix_fmt)
            frame.pts = self.frames_written
            frame.time_base = self._time_base
            if i == 0:
                frame.pict_type = av.video.frame.PictureType.I
            self._mux(self._stream.encode(frame))
            self.frames_written += 1
        return start / self.fps, self.frames_written / self.fps

    def _mux(self, packets: list[av.Packet]) -> None:
        for packet in packets:
            self.bytes_written += packet.size
            self._container.mux(packet)

    def close(self) -> None:
        """Flush the encoder and write the index; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            with keep_scheduling():
                self._mux(self._stream.encode())
        finally:
            self._container.close()


def decode_frames(path: Path, from_timestamp: float, count: int, fps: float) -> np.ndarray:
    """`count` frames starting at `from_timestamp` as (count, H, W, 3) uint8, seeking first."""
    if count <= 0:
        raise ValueError(f"{path}: frame count must be positive, got {count}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"video file missing: {path}")
    first = round(from_timestamp * fps)
    out: np.ndarray | None = None
    filled = np.zeros(count, dtype=bool)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        time_base = stream.time_base
        if from_timestamp > 0:
            # a quarter frame late: float round-off can then never land before the keyframe
            # that starts the episode (seeking goes to the keyframe at or before the target)
            target = Fraction(from_timestamp + 0.25 / fps) / time_base
            container.seek(int(target), stream=stream, backward=True)
        for n, frame in enumerate(container.decode(stream)):
            if frame.pts is not None:
                idx = round(float(frame.pts * time_base) * fps) - first
            elif from_timestamp == 0:
                idx = n  # unstamped frames can only be counted from the file start
            else:
                raise ValueError(f"{path}: frames carry no timestamps, cannot seek to an episode")
            if idx < 0:
                continue
            if idx >= count:
                break
            image = frame.to_ndarray(format="rgb24")
            if out is None:
                out = np.empty((count, *image.shape), dtype=np.uint8)
            out[idx] = image
            filled[idx] = True
    got = int(filled.sum())
    if out is None or got != count:
        raise ValueError(
            f"{path}: expected {count} frames from t={from_timestamp:.4f}s, decoded {got}"
        )
    return out


def probe(path: Path) -> dict[str, Any]:
    """Codec, size, frame count and duration of an mp4, for summaries."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        duration = (
            float(stream.duration * stream.time_base)
            if stream.duration is not None
            else (container.duration or 0) / av.time_base
        )
        return {
            "codec": stream.codec_context.name,
            "width": stream.codec_context.width,
            "height": stream.codec_context.height,
            "pix_fmt": stream.codec_context.pix_fmt,
            "frames": stream.frames,
            "duration_s": duration,
            "size_mb": path.stat().st_size / 2**20,
        }
