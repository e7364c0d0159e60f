"""Per-frame target tracking: frame checks, detection, calibration reuse, mapping to the plane.

``Tracker.process(frame, timestamp)`` returns a :class:`TrackResult` whose ``position`` is the
target's world position in metres **only** when ``status is TrackStatus.OK``; every other status
carries ``position = None`` and a message saying why.  The checks, in order:

``bad_frame``
    not a ``(height, width, 3)`` ``uint8`` array of the expected size, or a dark/uniform frame.
``calibration_failed``
    no valid calibration (too few markers, inconsistent match, reprojection error too large).
``target_lost``
    no blue blob.
``ambiguous``
    more than one blue blob, or one blob larger than the target can be (a merge).
``occluded``
    one blob, but smaller than the target or not round: part of it is hidden, so its centroid is
    not the target's centre.

Size and roundness are judged on the plane: the blob's weighted second moments are mapped through
the local Jacobian of the pixel -> world map (distortion included); a disc of radius ``r`` has
both principal standard deviations ``r / 2``.  ``roundness`` is the ratio of the smaller to the
larger principal variance: undisturbed discs measure 0.95-1.0, a disc with 5 % of its diameter
cut off ~0.92, 10 % ~0.83 (``bench/bench_vision.py`` measures the error this leaves).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from castopt.errors import ParameterError
from castopt.vision.calibrate import Calibration, CalibrationError, calibrate
from castopt.vision.camera import CameraModel
from castopt.vision.detect import BLUE_TARGET, RED_MARKER, Blob, ColourRange, detect_blobs
from castopt.vision.render import DEFAULT_MARKERS


class TrackStatus(enum.Enum):
    """Outcome of processing one frame."""

    OK = "ok"
    TARGET_LOST = "target_lost"
    AMBIGUOUS = "ambiguous"
    OCCLUDED = "occluded"
    CALIBRATION_FAILED = "calibration_failed"
    BAD_FRAME = "bad_frame"


@dataclass(frozen=True)
class TrackResult:
    """The tracker's answer for one frame.

    Attributes
    ----------
    timestamp
        Time of the frame, seconds (as given to :meth:`Tracker.process`).
    position
        Target position ``(x, y)`` in world metres, or ``None`` unless ``status`` is OK.
    status
        :class:`TrackStatus`.
    confidence
        In [0, 1]; 0 unless OK. Product of the blob's size and roundness agreement with a disc of
        the target's radius and of the calibration quality (see :meth:`Tracker.process`).
    message
        Why the status is not OK (empty when OK).
    pixel
        Detected target centroid in (distorted) pixels, when exactly one blob was found.
    candidates
        World positions of every blue blob (diagnostics; also for AMBIGUOUS and OCCLUDED).
    """

    timestamp: float
    position: tuple[float, float] | None
    status: TrackStatus
    confidence: float = 0.0
    message: str = ""
    pixel: tuple[float, float] | None = None
    candidates: tuple[tuple[float, float], ...] = ()

    @property
    def ok(self) -> bool:
        """True when ``status`` is OK (and ``position`` is set)."""
        return self.status is TrackStatus.OK


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Parameters
    ----------
    target_radius
        Radius of the target disc, metres, in (0, 0.5); used for the size check.
    area_range
        Accepted blob area (mask pixels mapped to the plane) over the target's area ``pi r^2``.
    size_range
        Accepted larger principal standard deviation of the blob over ``r / 2``.
    min_roundness
        Smallest accepted ratio of the smaller to the larger principal variance, in [0, 1].
    min_markers, ransac_px, max_rms_px
        Calibration acceptance (see :func:`castopt.vision.calibrate.calibrate`).
    recalibrate
        ``"never"``: calibrate on the first frame (or by :meth:`Tracker.calibrate`) and reuse;
        ``"every_frame"``: re-fit from each frame's markers (prior: the last calibration).
    dark_level
        A frame whose brightest sampled pixel is below this (grey levels) is ``bad_frame``.
    min_contrast
        A frame whose sampled standard deviation is below this (grey levels) is ``bad_frame``.
    """

    target_radius: float = 0.04
    area_range: tuple[float, float] = (0.8, 1.25)
    size_range: tuple[float, float] = (0.9, 1.15)
    min_roundness: float = 0.93
    min_markers: int = 5
    ransac_px: float = 2.0
    max_rms_px: float = 1.0
    recalibrate: str = "never"
    dark_level: float = 25.0
    min_contrast: float = 2.0
    target_colour: ColourRange = BLUE_TARGET
    marker_colour: ColourRange = RED_MARKER

    def __post_init__(self) -> None:
        if not (math.isfinite(self.target_radius) and 0.0 < self.target_radius < 0.5):
            raise ParameterError("tracker.target_radius",
                                 f"got {self.target_radius!r}, expected a number in (0, 0.5) m")
        for name in ("area_range", "size_range"):
            lo, hi = getattr(self, name)
            if not (0.0 < lo < 1.0 < hi):
                raise ParameterError(f"tracker.{name}", f"got {getattr(self, name)!r}, "
                                     "expected (lo, hi) with 0 < lo < 1 < hi")
        if not 0.0 <= self.min_roundness < 1.0:
            raise ParameterError("tracker.min_roundness",
                                 f"got {self.min_roundness!r}, expected [0, 1)")
        if self.recalibrate not in ("never", "every_frame"):
            raise ParameterError("tracker.recalibrate",
                                 f"got {self.recalibrate!r}, expected 'never' or 'every_frame'")
        if not (self.ransac_px > 0 and self.max_rms_px > 0):
            raise ParameterError("tracker.ransac_px", "ransac_px and max_rms_px must be > 0 px")


@dataclass
class CalibrationOutcome:
    """Result of :meth:`Tracker.calibrate`: the calibration or why there is none."""

    ok: bool
    calibration: Calibration | None
    message: str = ""
    n_blobs: int = 0


class Tracker:
    """Detect the blue target in frames and map it to the throwing plane.

    Parameters
    ----------
    markers
        ``(M, 2)`` world positions of the red markers, metres (default: the renderer's layout).
    camera
        Camera model whose intrinsics and distortion are used to undistort centroids; its pose is
        *not* used (the homography replaces it).  ``None``: no distortion correction, and any
        frame size is accepted.
    config
        :class:`TrackerConfig`.
    """

    def __init__(self, markers: np.ndarray | None = None, camera: CameraModel | None = None,
                 config: TrackerConfig | None = None) -> None:
        self.markers = np.array(DEFAULT_MARKERS if markers is None else markers, dtype=float)
        if self.markers.ndim != 2 or self.markers.shape[1] != 2 or len(self.markers) < 4:
            raise ParameterError("markers", f"expected an (M, 2) array with M >= 4, got shape "
                                 f"{self.markers.shape}")
        self.camera = camera
        self.config = config or TrackerConfig()
        if not 4 <= self.config.min_markers <= len(self.markers):
            raise ParameterError("tracker.min_markers", f"expected an integer in "
                                 f"[4, {len(self.markers)}], got {self.config.min_markers!r}")
        self.calibration: Calibration | None = None

    # ---------------------------------------------------------------- helpers
    def _check_frame(self, frame: object) -> str:
        """Empty string if the frame is usable, else the reason."""
        if not isinstance(frame, np.ndarray):
            return f"frame is a {type(frame).__name__}, expected a numpy array"
        if frame.dtype != np.uint8:
            return f"frame dtype is {frame.dtype}, expected uint8"
        if frame.ndim != 3 or frame.shape[2] != 3:
            return f"frame shape is {frame.shape}, expected (height, width, 3) BGR"
        if self.camera is not None and frame.shape[:2] != (self.camera.height, self.camera.width):
            return (f"frame size is {frame.shape[1]}x{frame.shape[0]}, the camera is "
                    f"{self.camera.width}x{self.camera.height}")
        sample = frame[::16, ::16]
        if int(sample.max()) < self.config.dark_level:
            return f"frame is dark (brightest sampled pixel {int(sample.max())})"
        if float(sample.std()) < self.config.min_contrast:
            return f"frame is uniform (sampled std {float(sample.std()):.2g})"
        return ""

    def _undistort(self, pixels: np.ndarray) -> np.ndarray:
        if self.camera is None:
            return np.asarray(pixels, dtype=float)
        return self.camera.undistort_pixels(pixels)

    def _world_jacobian(self, pixel: tuple[float, float]) -> np.ndarray:
        """2x2 Jacobian (m/px) of the frame-pixel -> plane map at ``pixel`` (with distortion)."""
        u, v = pixel
        pts = np.array([[u - 0.5, v], [u + 0.5, v], [u, v - 0.5], [u, v + 0.5]])
        w = self.calibration.to_world(self._undistort(pts))
        return np.column_stack([w[1] - w[0], w[3] - w[2]])

    # ---------------------------------------------------------------- calibration
    def calibrate(self, frame: np.ndarray) -> CalibrationOutcome:
        """Fit the homography from the markers visible in ``frame``.

        On success the tracker uses the new calibration from then on; on failure it keeps the
        previous one (if any) and the outcome says why.
        """
        reason = self._check_frame(frame)
        if reason:
            return CalibrationOutcome(False, None, reason)
        frame = np.ascontiguousarray(frame)
        blobs = detect_blobs(frame, self.config.marker_colour)
        # the largest 3 M red blobs are enough to find M markers and bound the matching work
        blobs = sorted(blobs, key=lambda b: -b.area)[:3 * len(self.markers)]
        pts = self._undistort(np.array([b.centroid for b in blobs]).reshape(-1, 2))
        try:
            cal = calibrate(self.markers, pts, prior=self.calibration,
                            ransac_px=self.config.ransac_px, min_markers=self.config.min_markers,
                            max_rms_px=self.config.max_rms_px)
        except CalibrationError as exc:
            return CalibrationOutcome(False, None, str(exc), n_blobs=len(blobs))
        self.calibration = cal
        return CalibrationOutcome(True, cal, "", n_blobs=len(blobs))

    # ---------------------------------------------------------------- per frame
    def process(self, frame: np.ndarray, timestamp: float) -> TrackResult:
        """Locate the target in one frame.

        Parameters
        ----------
        frame
            BGR ``uint8`` array ``(height, width, 3)``.
        timestamp
            Time of the frame, seconds (finite).

        Returns
        -------
        TrackResult
            ``position`` set only when ``status`` is OK. ``confidence`` is the product of
            ``1 - |a - 1| / tol`` for the area ratio and for the size ratio (``tol``: the accepted
            distance from 1 on that side), the roundness mapped from [min_roundness, 1] to
            [0, 1], and ``1 / (1 + (rms_px / max_rms_px)^2)`` for the calibration.
        """
        try:
            t = float(timestamp)
        except (TypeError, ValueError):
            raise ParameterError("timestamp", f"expected a finite time in s, got {timestamp!r}"
                                 ) from None
        if not math.isfinite(t):
            raise ParameterError("timestamp", f"expected a finite time in s, got {timestamp!r}")
        reason = self._check_frame(frame)
        if reason:
            return TrackResult(t, None, TrackStatus.BAD_FRAME, message=reason)
        frame = np.ascontiguousarray(frame)
        if self.calibration is None or self.config.recalibrate == "every_frame":
            outcome = self.calibrate(frame)
            if not outcome.ok:
                return TrackResult(t, None, TrackStatus.CALIBRATION_FAILED,
                                   message=outcome.message)
        blobs = detect_blobs(frame, self.config.target_colour)
        if not blobs:
            return TrackResult(t, None, TrackStatus.TARGET_LOST, message="no target blob")
        worlds = tuple(self._blob_world(b) for b in blobs)
        if len(blobs) > 1:
            return TrackResult(t, None, TrackStatus.AMBIGUOUS,
                               message=f"{len(blobs)} target-coloured blobs", candidates=worlds)
        return self._judge(t, blobs[0], worlds)

    def _blob_world(self, blob: Blob) -> tuple[float, float]:
        w = self.calibration.to_world(self._undistort(np.array(blob.centroid)))
        return float(w[0]), float(w[1])

    def _judge(self, t: float, blob: Blob, worlds: tuple) -> TrackResult:
        cfg = self.config
        J = self._world_jacobian(blob.centroid)
        area = blob.area * abs(float(np.linalg.det(J)))
        ratio = area / (math.pi * cfg.target_radius ** 2)
        var = np.linalg.eigvalsh(J @ blob.covariance @ J.T)
        size = math.sqrt(max(var[1], 0.0)) / (0.5 * cfg.target_radius)
        roundness = float(var[0] / var[1]) if var[1] > 0 else 0.0
        common = dict(pixel=blob.centroid, candidates=worlds)
        facts = f"area {ratio:.2f}, size {size:.2f}, roundness {roundness:.2f}"
        if ratio > cfg.area_range[1] or size > cfg.size_range[1]:
            return TrackResult(t, None, TrackStatus.AMBIGUOUS, message=(
                f"blob larger than the target ({facts}): merged blobs"), **common)
        if ratio < cfg.area_range[0] or size < cfg.size_range[0] or roundness < cfg.min_roundness:
            return TrackResult(t, None, TrackStatus.OCCLUDED, message=(
                f"blob smaller or less round than the target ({facts}): partly hidden"), **common)

        def closeness(value: float, lo: float, hi: float) -> float:
            return 1.0 - abs(value - 1.0) / ((hi - 1.0) if value > 1.0 else (1.0 - lo))

        s_shape = closeness(ratio, *cfg.area_range) * closeness(size, *cfg.size_range)
        s_round = (roundness - cfg.min_roundness) / (1.0 - cfg.min_roundness)
        s_cal = 1.0 / (1.0 + (self.calibration.rms_px / cfg.max_rms_px) ** 2)
        conf = float(min(1.0, max(0.0, s_shape * s_round * s_cal)))
        return TrackResult(t, worlds[0], TrackStatus.OK, confidence=conf, **common)
