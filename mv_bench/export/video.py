"""Streaming MP4 writing of RGB frames with PyAV, one growing file for many episodes.

The codec is H.264 (libx264) at CRF 0 in 4:4:4 chroma (``yuv444p``): lossless in YUV, so
the only loss is the RGB -> YUV -> RGB conversion (limited-range BT.601), at most
``RGB_ROUND_TRIP_ERROR`` per channel on the 0..255 scale (measured on our renders and on
synthetic gradients; the spec tests assert it). Every ``GOP``-th frame is a key frame, so
that a reader seeking to one frame decodes at most ``GOP - 1`` others.

Frame ``i`` of a file has presentation time ``i / fps`` seconds (time base ``1/fps``):
an episode appended after ``n`` frames starts at ``n / fps`` seconds.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np

CODEC = "libx264"
#: the codec name that decoders and LeRobot's ``video.codec`` report
CODEC_NAME = "h264"
PIX_FMT = "yuv444p"
GOP = 2
#: x264 speed preset: at CRF 0 every preset is lossless, slower ones only make smaller files
PRESET = "ultrafast"
#: the largest per-channel difference, in 0..255 units, between a frame and its decoding
RGB_ROUND_TRIP_ERROR = 3


class VideoWriter:
    """Appends (T, H, W, 3) uint8 RGB frames to one MP4 file, keeping nothing but the
    encoder's own buffers in memory.

    Args:
        path: the ``.mp4`` file (its folder must exist).
        fps: frames per second (the dataset's control rate).
        width, height: frame size, pixels.
    """

    def __init__(self, path: str, fps: int, width: int, height: int):
        import av

        self.path = path
        self.fps = fps
        self.frames = 0
        self._container = av.open(path, mode="w", format="mp4")
        self._stream = self._container.add_stream(CODEC, rate=fps, options={"crf": "0", "g": str(GOP), "preset": PRESET})
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = PIX_FMT
        self._stream.codec_context.time_base = Fraction(1, fps)

    def append(self, frames: np.ndarray) -> float:
        """Encode ``frames`` after the ones already written. Returns the start time
        (seconds) of the first of them in this file."""
        import av

        start = self.frames / self.fps
        for image in np.asarray(frames, dtype=np.uint8):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = self.frames
            self._container.mux(self._stream.encode(frame))
            self.frames += 1
        return start

    def size_bytes(self) -> int:
        """Bytes written to the file so far (the encoder may hold a few frames more)."""
        import os

        return os.path.getsize(self.path)

    def close(self) -> None:
        """Flush the encoder and finish the file."""
        if self._container is not None:
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._container = None


def read_frames(path: str) -> np.ndarray:
    """Every frame of an MP4 file, decoded to (T, H, W, 3) uint8 RGB, in order."""
    import av

    with av.open(path) as container:
        return np.stack([frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)])


def probe(path: str) -> dict:
    """The stream facts LeRobot records under a video feature's ``info`` (as its
    ``get_video_info`` reads them), and the encoder settings under its ``video.<field>``
    names."""
    import av

    with av.open(path) as container:
        stream = container.streams.video[0]
        rate = float(stream.base_rate)
        info = {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.fps": int(rate) if rate.is_integer() else rate,
            "video.channels": 3,
            "has_audio": any(s.type == "audio" for s in container.streams),
        }
    info.update({"video.g": GOP, "video.crf": 0, "video.preset": PRESET, "is_depth_map": False})
    return info
