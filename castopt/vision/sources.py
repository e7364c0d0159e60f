"""Frame sources behind one interface: an iterator of ``(timestamp, frame)``.

``SyntheticSource`` renders frames of a moving target, ``VideoFileSource`` reads a file with
``cv2.VideoCapture``, ``CameraSource`` reads a camera by index.  Each is iterable, yields
``(t, frame)`` with ``t`` in seconds and ``frame`` a BGR ``uint8`` array, and can be closed (also
as a context manager).  :func:`write_video` writes frames with ``cv2.VideoWriter``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from castopt.errors import ParameterError
from castopt.vision.render import Renderer, SceneOptions

#: Frame rate of the paper's camera (16 fps, 62.5 ms per frame).
PAPER_FPS = 16.0

Frame = tuple[float, np.ndarray]


class FrameSource:
    """Base class: iterable of ``(timestamp, frame)``, closable, usable in ``with``."""

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        """Release the underlying device or file."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_fps(fps: float) -> float:
    if not (isinstance(fps, int | float) and math.isfinite(fps) and 0 < fps <= 10000):
        raise ParameterError("fps", f"got {fps!r}, expected a number in (0, 10000] frames/s")
    return float(fps)


class SyntheticSource(FrameSource):
    """Rendered frames of a target that moves along ``trajectory``.

    Parameters
    ----------
    renderer
        The :class:`~castopt.vision.render.Renderer` (camera and markers).
    trajectory
        ``t -> (x, y)`` world position in metres (or ``None``: no target in that frame).
    n_frames
        Number of frames, >= 1.
    fps, t0
        Frame rate and time of the first frame.
    options
        Rendering options, or ``t -> SceneOptions`` to vary them per frame.
    seed
        Noise seed of the first frame; frame ``k`` uses ``seed + k``.
    """

    def __init__(self, renderer: Renderer,
                 trajectory: Callable[[float], Sequence[float] | None], n_frames: int,
                 fps: float = PAPER_FPS, t0: float = 0.0,
                 options: SceneOptions | Callable[[float], SceneOptions] | None = None,
                 seed: int = 0) -> None:
        if not isinstance(n_frames, int) or n_frames < 1:
            raise ParameterError("n_frames", f"got {n_frames!r}, expected an integer >= 1")
        self.renderer = renderer
        self.trajectory = trajectory
        self.n_frames = n_frames
        self.fps = _check_fps(fps)
        self.t0 = float(t0)
        self.options = options
        self.seed = int(seed)

    def times(self) -> np.ndarray:
        """Timestamps of the frames, seconds."""
        return self.t0 + np.arange(self.n_frames) / self.fps

    def __iter__(self) -> Iterator[Frame]:
        for k, t in enumerate(self.times()):
            opts = self.options(float(t)) if callable(self.options) else self.options
            frame = self.renderer.render(self.trajectory(float(t)), opts, seed=self.seed + k)
            yield float(t), frame


class _CaptureSource(FrameSource):
    def __init__(self, capture: cv2.VideoCapture, what: str) -> None:
        if not capture.isOpened():
            capture.release()
            raise ParameterError("source", f"cannot open {what}")
        self.capture = capture

    def close(self) -> None:
        """Release the capture."""
        self.capture.release()


class VideoFileSource(_CaptureSource):
    """Frames of a video file (``cv2.VideoCapture``).

    Parameters
    ----------
    path
        The file.
    fps
        Frame rate for the timestamps ``t0 + k / fps``; ``None`` uses the file's own rate.
    t0
        Time of the first frame, seconds.
    """

    def __init__(self, path: str | Path, fps: float | None = None, t0: float = 0.0) -> None:
        path = Path(path)
        if not path.is_file():
            raise ParameterError("path", f"no such video file: {path}")
        super().__init__(cv2.VideoCapture(str(path)), f"video file {path}")
        rate = self.capture.get(cv2.CAP_PROP_FPS) if fps is None else fps
        self.fps = _check_fps(rate if rate and rate > 0 else PAPER_FPS)
        self.t0 = float(t0)

    def __iter__(self) -> Iterator[Frame]:
        k = 0
        while True:
            ok, frame = self.capture.read()
            if not ok:
                return
            yield self.t0 + k / self.fps, frame
            k += 1


class CameraSource(_CaptureSource):
    """Frames of a camera (``cv2.VideoCapture(index)``), stamped with ``time.monotonic()``.

    Parameters
    ----------
    index
        Camera index, >= 0.
    width, height, fps
        Requested capture mode (the driver may choose another; frames are checked by the
        tracker).
    max_frames
        Stop after this many frames (``None``: until the camera stops).
    """

    def __init__(self, index: int = 0, width: int = 640, height: int = 480,
                 fps: float = PAPER_FPS, max_frames: int | None = None) -> None:
        if not isinstance(index, int) or index < 0:
            raise ParameterError("index", f"got {index!r}, expected an integer >= 0")
        super().__init__(cv2.VideoCapture(index), f"camera {index}")
        self.capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self.capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.capture.set(cv2.CAP_PROP_FPS, _check_fps(fps))
        self.max_frames = max_frames

    def __iter__(self) -> Iterator[Frame]:
        k = 0
        while self.max_frames is None or k < self.max_frames:
            ok, frame = self.capture.read()
            if not ok:
                return
            yield time.monotonic(), frame
            k += 1


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = PAPER_FPS,
                codec: str = "FFV1") -> int:
    """Write BGR ``uint8`` frames to a video file with ``cv2.VideoWriter``.

    Parameters
    ----------
    path
        Output file (``.avi`` works with every codec below).
    frames
        Frames of one size.
    fps
        Frame rate stored in the file.
    codec
        FourCC: ``"FFV1"`` (lossless), ``"MJPG"`` (JPEG per frame, lossy), ...

    Returns
    -------
    int
        Number of frames written.
    """
    if not isinstance(codec, str) or len(codec) != 4:
        raise ParameterError("codec", f"expected a four-character code, got {codec!r}")
    writer = None
    n = 0
    try:
        for frame in frames:
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise ParameterError("frames", f"expected BGR uint8 frames, got {frame.dtype} "
                                     f"{frame.shape}")
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec),
                                         _check_fps(fps), size)
                if not writer.isOpened():
                    raise ParameterError("codec", f"cannot write {path} with codec {codec!r}")
            writer.write(frame)
            n += 1
    finally:
        if writer is not None:
            writer.release()
    return n
