"""Wrist-camera streams as MP4 files (PyAV, which bundles FFmpeg): encoded once, as H.264 that
browsers and LeRobot play, when a demo is imported or generated; decoded from a file or from
bytes in memory; copied packet for packet (no re-encode) into the concatenated files of an
export. Streams of older datasets (MPEG-4 Part 2, OpenCV's `mp4v`) still decode."""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from core.data.atomic import atomic_write_bytes
from core.data.conventions import FPS
from core.data.errors import DemoFormatError

CODEC = "h264"  # stream codec name; encoded by libx264
ENCODER = "libx264"
PIX_FMT = "yuv420p"  # 8-bit 4:2:0: what every browser's H.264 decoder takes
GOP = 2  # a key frame every 2nd frame, as LeRobot encodes: cheap seeks for training loaders
CRF = 18  # x264 quality (0 lossless .. 51); 18 is visually lossless for wrist views
ENCODER_OPTIONS = {"crf": str(CRF), "preset": "fast", "bf": "0"}  # no B-frames: pts == dts

FASTSTART = {"movflags": "+faststart"}  # index first: a browser plays while it loads

Source = str | os.PathLike[str] | bytes


class VideoInfo(NamedTuple):
    """What the container header says about a stream (read without decoding)."""

    n_frames: int
    height: int
    width: int
    fps: float
    codec: str


def _open(source: Source, what: Any) -> Any:
    import av

    if isinstance(source, bytes | bytearray | memoryview):
        handle: Any = io.BytesIO(bytes(source))
    else:
        if not Path(source).exists():
            raise DemoFormatError(source, "missing file")
        handle = str(source)
    try:
        container = av.open(handle, "r")
    except av.error.FFmpegError as exc:
        raise DemoFormatError(what, f"cannot be opened as a video ({exc})") from None
    if not container.streams.video:
        container.close()
        raise DemoFormatError(what, "has no video stream")
    return container


def encode_mp4(frames: np.ndarray, fps: float = FPS, what: Any = "<frames>") -> bytes:
    """H.264 MP4 bytes of RGB frames (T, H, W, 3) uint8 (H and W even, as 4:2:0 needs)."""
    import av

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[3] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise DemoFormatError(what, f"frames must be (T,H,W,3) uint8 with T>0, got {frames.shape}")
    h, w = frames.shape[1:3]
    if h % 2 or w % 2:
        raise DemoFormatError(what, f"frame size {w}x{h}: H.264 4:2:0 needs an even width/height")
    buf = io.BytesIO()
    rate = Fraction(fps).limit_denominator(1001)
    with av.open(buf, "w", format="mp4") as out:
        stream = out.add_stream(ENCODER, rate=rate, options=ENCODER_OPTIONS)
        stream.width, stream.height, stream.pix_fmt = w, h, PIX_FMT
        stream.codec_context.gop_size = GOP
        stream.codec_context.time_base = 1 / rate
        for i, rgb in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            frame.pts = i
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
    return buf.getvalue()


def write_mp4(path: str | os.PathLike[str], frames: np.ndarray, fps: float = FPS) -> Path:
    """Encode RGB frames (T, H, W, 3) uint8 to an H.264 MP4 at `path` (atomically)."""
    return atomic_write_bytes(path, encode_mp4(frames, fps, what=path))


def video_info(source: Source) -> VideoInfo:
    """(n_frames, height, width, fps, codec) from the container header, without decoding."""
    with _open(source, _name(source)) as c:
        s = c.streams.video[0]
        n = s.frames or sum(1 for p in c.demux(s) if p.size)
        rate = s.average_rate or s.guessed_rate or 0
        return VideoInfo(int(n), s.height, s.width, float(rate), s.codec_context.name)


def read_mp4(source: Source, indices: Sequence[int] | None = None) -> np.ndarray:
    """Decode an MP4 (a path, or its bytes: no temp file) into (T, H, W, 3) uint8 RGB, or only
    the frames at `indices` (sorted, in decode order; the others are decoded, not converted)."""
    import av

    what = _name(source)
    wanted = None if indices is None else set(int(i) for i in indices)
    with _open(source, what) as c:
        stream = c.streams.video[0]
        stream.thread_type = "AUTO"  # frame and slice threads of the decoder
        try:
            frames = [
                f.to_ndarray(format="rgb24")
                for i, f in enumerate(c.decode(stream))
                if wanted is None or i in wanted
            ]
        except av.error.FFmpegError as exc:
            raise DemoFormatError(what, f"cannot be decoded ({exc})") from None
    if not frames:
        raise DemoFormatError(what, "video has no decodable frames")
    if wanted is not None and len(frames) != len(wanted):
        raise DemoFormatError(what, f"has {len(frames)} of the {len(wanted)} frames asked for")
    return np.stack(frames)


def h264_mp4(source: Source, fps: float = FPS) -> bytes:
    """The MP4 bytes of `source` if it is already H.264 in 4:2:0, else re-encoded once (a
    stream of an older dataset)."""
    data = source if isinstance(source, bytes) else Path(source).read_bytes()
    with _open(data, _name(source)) as c:
        s = c.streams.video[0]
        if s.codec_context.name == CODEC and s.codec_context.pix_fmt == PIX_FMT:
            return data
    return encode_mp4(read_mp4(data), fps, what=source)


def _name(source: Source) -> Any:
    return "<video bytes>" if isinstance(source, bytes | bytearray | memoryview) else source


class Mp4Concat:
    """Append the packets of whole MP4 streams to one MP4 file, each after the last (stream
    copy, no re-encode): the concatenated videos of a LeRobot export. All parts must share
    codec, size and codec parameters (`accepts` says whether the next one does)."""

    def __init__(self, path: str | os.PathLike[str], fps: float = FPS) -> None:
        self.path, self.fps = Path(path), fps
        self.n_frames = 0  # frames written so far
        self._out: Any = None
        self._stream: Any = None
        self._key: tuple | None = None

    @staticmethod
    def _params(stream: Any) -> tuple:
        cc = stream.codec_context
        return (cc.name, cc.width, cc.height, cc.pix_fmt, bytes(cc.extradata or b""))

    def accepts(self, data: bytes) -> bool:
        """Whether the stream of `data` can be appended here (same codec parameters)."""
        if self._key is None:
            return True
        with _open(data, "<video bytes>") as c:
            return self._params(c.streams.video[0]) == self._key

    def add(self, data: bytes) -> tuple[float, int]:
        """Append one MP4's stream; returns (start time in this file in seconds, its frames)."""
        import av

        start_frames = self.n_frames
        with _open(data, "<video bytes>") as c:
            src = c.streams.video[0]
            if self._out is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._out = av.open(str(self.path), "w", format="mp4", options=FASTSTART)
                self._stream = self._out.add_stream_from_template(src)
                self._key = self._params(src)
            elif self._params(src) != self._key:
                raise DemoFormatError(self.path, "stream parameters differ from the first part")
            offset = round(Fraction(start_frames) / Fraction(self.fps) / src.time_base)
            n = 0
            for pkt in c.demux(src):
                if pkt.dts is None:  # the demuxer's end-of-stream marker
                    continue
                pkt.pts += offset
                pkt.dts += offset
                pkt.stream = self._stream
                self._out.mux(pkt)
                n += 1
        self.n_frames += n
        return start_frames / self.fps, n

    def close(self) -> None:
        """Finish the file (writes the moov index)."""
        if self._out is not None:
            self._out.close()
            self._out = None
