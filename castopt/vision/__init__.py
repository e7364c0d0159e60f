"""Vision: camera model, synthetic frames, detection, homography calibration, target tracking.

The closed loop uses three objects::

    from castopt.vision import CameraModel, Renderer, Tracker, ConstantVelocityFilter
    from castopt.vision import synthetic_intrinsics

    camera = CameraModel()                        # 640x480, f = 480 px, 3 m in front of the plane
    renderer = Renderer(camera)                   # red markers at DEFAULT_MARKERS
    model = synthetic_intrinsics(camera).camera   # intrinsics estimated from chessboard images
    tracker = Tracker(camera=model)               # markers default to the same layout
    cv_filter = ConstantVelocityFilter()

    frame = renderer.render((1.2, 0.8), seed=k)   # BGR uint8 (480, 640, 3)
    result = tracker.process(frame, timestamp=t)  # TrackResult
    if result.ok:                                 # status is TrackStatus.OK
        cv_filter.update(result.timestamp, result.position)   # or cv_filter.observe(result)
    estimate = cv_filter.predict(t_now)           # Prediction: position, velocity, sigma

* ``result.position`` is ``(x, y)`` in world metres (x from the robot base, y up, ground 0) and is
  ``None`` unless ``result.ok`` (status ``ok``, or ``recalibrated``); the other statuses
  (``target_lost``, ``ambiguous``, ``occluded``, ``calibration_failed``, ``calibration_stale``,
  ``bad_frame``) come with ``result.message`` saying why.
* The tracker calibrates on the first frame and reuses that homography, checking it against
  every frame's markers (``calibration_stale`` when they moved by more than ``stale_px``, or the
  frame is flipped); ``tracker.calibrate(frame)`` re-calibrates from any frame whose markers are
  visible, ``TrackerConfig(on_stale="recalibrate")`` does so when the check fails and
  ``TrackerConfig(recalibrate="every_frame")`` on every frame.
* Sources (``SyntheticSource``, ``VideoFileSource``, ``CameraSource``) are iterables of
  ``(timestamp, frame)``.

Modules: :mod:`~castopt.vision.camera` (pinhole + radial distortion, pose),
:mod:`~castopt.vision.render` (synthetic frames), :mod:`~castopt.vision.detect` (segmentation,
contours, sub-pixel centroids), :mod:`~castopt.vision.calibrate` (marker matching, homography),
:mod:`~castopt.vision.track` (per-frame tracker, statuses),
:mod:`~castopt.vision.intrinsics` (``cv2.calibrateCamera`` on chessboard images),
:mod:`~castopt.vision.constant_velocity` (filter), :mod:`~castopt.vision.sources`.

In 3D (the DAVIDE loop, docs/stereo.md): :mod:`~castopt.vision.stereo` (``StereoRig``: two
calibrated cameras, detection, ``cv2.triangulatePoints``), :mod:`~castopt.vision.pose`
(``PosedCamera``: a camera at any pose), :mod:`~castopt.vision.render3d` (spheres and
chessboards in 3D).
"""

from castopt.vision.calibrate import Calibration, CalibrationError, calibrate, fit_homography
from castopt.vision.camera import CameraModel
from castopt.vision.constant_velocity import ConstantVelocityFilter, Prediction
from castopt.vision.detect import BLUE_TARGET, RED_MARKER, Blob, ColourRange, detect_blobs
from castopt.vision.intrinsics import (
    IntrinsicsEstimate,
    estimate_intrinsics,
    find_chessboard,
    synthetic_intrinsics,
)
from castopt.vision.render import (
    DEFAULT_MARKERS,
    WORKSPACE,
    Box,
    Chessboard,
    Disc,
    Renderer,
    SceneOptions,
    random_targets,
    render_chessboard,
)
from castopt.vision.sources import (
    CameraSource,
    FrameSource,
    SyntheticSource,
    VideoFileSource,
    write_video,
)
from castopt.vision.stereo import (
    StereoConfig,
    StereoMeasurement,
    StereoRig,
    StereoStatus,
    default_cameras,
    default_rig,
)
from castopt.vision.track import (
    CalibrationCheck,
    Tracker,
    TrackerConfig,
    TrackResult,
    TrackStatus,
)

__all__ = [
    "BLUE_TARGET", "DEFAULT_MARKERS", "RED_MARKER", "WORKSPACE", "Blob", "Box", "Calibration",
    "CalibrationCheck", "CalibrationError", "CameraModel", "CameraSource", "Chessboard",
    "ColourRange", "ConstantVelocityFilter", "Disc", "FrameSource", "IntrinsicsEstimate",
    "Prediction", "Renderer", "SceneOptions", "StereoConfig", "StereoMeasurement", "StereoRig",
    "StereoStatus", "SyntheticSource", "TrackResult", "TrackStatus", "Tracker", "TrackerConfig",
    "VideoFileSource", "calibrate", "default_cameras", "default_rig", "detect_blobs",
    "estimate_intrinsics", "find_chessboard", "fit_homography", "random_targets",
    "render_chessboard", "synthetic_intrinsics", "write_video",
]
