"""Stereo vision of a ball in 3D: two calibrated cameras, contour detection, triangulation.

A :class:`StereoRig` holds two cameras twice: ``truth`` (the synthetic cameras that render the
frames) and ``calibrated`` (what the estimator knows, obtained from rendered images only by
:meth:`StereoRig.calibrate`).  The estimation path (:meth:`StereoRig.measure`) reads only the
frames and the calibrated cameras::

    rig = StereoRig.calibrate(default_cameras())   # or default_rig(): cached, ~5 s once
    frames = rig.render((1.5, 0.1, 0.2), seed=k)   # two BGR frames of a 4 cm blue ball
    m = rig.measure(frames, stamp=t)               # StereoMeasurement
    if m.ok:
        x, y, z = m.position                       # metres, world frame

Calibration, per camera: intrinsics and radial distortion by ``cv2.calibrateCamera`` on rendered
chessboard views (:func:`~castopt.vision.intrinsics.synthetic_intrinsics`); then the pose from
chessboards at known world poses (:func:`default_boards`), corners by
``cv2.findChessboardCorners`` + ``cv2.cornerSubPix``, the board's half-turn ambiguity resolved by
the colour of its first square, ``cv2.solvePnP`` (SQPnP) refined by ``cv2.solvePnPRefineLM``.
The projection matrices are ``P = K [R | t]`` of these estimates.

Measurement: the blue blob in each frame by :func:`~castopt.vision.detect.detect_blobs`
(sub-pixel centroid), undistorted with the calibrated model, ``cv2.triangulatePoints``; the
centroid of a sphere's image is the centre of an ellipse, not the projection of the sphere's
centre, so the estimate is corrected for that (:func:`~castopt.vision.render3d.
sphere_image_centre`) and triangulated again.  Statuses (:class:`StereoStatus`):

``ok``
    a position.
``target_lost``
    no blob in at least one camera (:attr:`StereoMeasurement.lost` says which).
``ambiguous``
    more than one blob in a camera, or one much larger than the ball can be there.
``occluded``
    one blob in each camera but one of them much smaller than the ball there (part hidden).
``inconsistent``
    the two rays do not meet (reprojection error above ``max_reprojection_px``) or meet behind a
    camera.
``bad_frame``
    a frame that is not a ``(height, width, 3)`` ``uint8`` image of the camera's size.

Only ``ok`` carries a position; the others carry ``position = None`` and a message.

Axes: the world frame is the caller's (for DAVIDE: ``z`` up, origin at the platform centroid).
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from castopt.errors import ParameterError
from castopt.vision.calibrate import CalibrationError
from castopt.vision.camera import CameraModel
from castopt.vision.detect import BLUE_TARGET, Blob, ColourRange, detect_blobs
from castopt.vision.intrinsics import IntrinsicsEstimate, find_chessboard, synthetic_intrinsics
from castopt.vision.pose import PosedCamera, finite_points
from castopt.vision.render import BOARD_DARK, BOARD_LIGHT, Chessboard
from castopt.vision.render3d import (
    BoardPose,
    Sphere,
    render_board,
    render_spheres,
    silhouette,
    silhouettes,
    sphere_image_centre,
)

#: The default rig (:func:`default_cameras`): cameras 2.5 m from the centre of the DAVIDE
#: workspace at bearing 0, 30 degrees above it, 25 degrees either side of the outward radial.
DEFAULT_CENTRE_RADIUS = 1.5
DEFAULT_DISTANCE = 2.5
DEFAULT_ELEVATION = math.radians(30.0)
DEFAULT_HALF_ANGLE = math.radians(25.0)
#: A webcam-like lens (the calibration estimates it).
DEFAULT_LENS = CameraModel(k1=-0.08, k2=0.01)
#: Frame period and the delay until a frame's measurement is available (issue 16).
FRAME_PERIOD = 0.0625
FRAME_DELAY = 0.020

_PNP_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-12)


class StereoStatus(enum.Enum):
    """Outcome of one stereo measurement (only :attr:`OK` carries a position)."""

    OK = "ok"
    TARGET_LOST = "target_lost"
    AMBIGUOUS = "ambiguous"
    OCCLUDED = "occluded"
    INCONSISTENT = "inconsistent"
    BAD_FRAME = "bad_frame"

    @property
    def ok(self) -> bool:
        """True for the status that carries a position."""
        return self is StereoStatus.OK


@dataclass(frozen=True)
class StereoMeasurement:
    """One stereo measurement of the ball.

    Attributes
    ----------
    stamp
        Time of the frames, seconds.
    position
        World position ``(x, y, z)`` in metres, or ``None`` unless ``status.ok``.
    status
        :class:`StereoStatus`.
    message
        Why the status is not OK (empty when OK).
    pixels
        Per camera, the detected centroid (distorted pixels) when that camera found one blob.
    camera_status
        Per camera: ``"ok"`` (one blob), ``"target_lost"``, ``"ambiguous"``, ``"occluded"`` or
        ``"bad_frame"``.
    reprojection_px
        Largest reprojection error of the estimate in the two cameras (ideal pixels), when
        triangulated.
    """

    stamp: float
    position: tuple[float, float, float] | None
    status: StereoStatus
    message: str = ""
    pixels: tuple[tuple[float, float] | None, ...] = (None, None)
    camera_status: tuple[str, ...] = ("ok", "ok")
    reprojection_px: float | None = None

    @property
    def ok(self) -> bool:
        """True when ``position`` is set."""
        return self.status.ok

    @property
    def lost(self) -> tuple[int, ...]:
        """Indices of the cameras that saw no blob."""
        return tuple(i for i, s in enumerate(self.camera_status) if s == "target_lost")

    def as_array(self) -> np.ndarray:
        """``position`` as a ``(3,)`` array, NaN when there is none."""
        if self.position is None:
            return np.full(3, np.nan)
        return np.array(self.position, dtype=float)


@dataclass(frozen=True)
class StereoConfig:
    """Estimator settings.

    Parameters
    ----------
    ball_radius
        Radius of the target ball, metres, in (0, 0.5).
    max_reprojection_px
        Largest accepted reprojection error of the triangulated point in either camera (ideal
        pixels, > 0); above it the rays do not meet (``inconsistent``).
    area_range
        Accepted blob area (mask pixels) over the area of the ball's image at the estimate
        (:meth:`StereoRig.expected_blob`), ``(lo, hi)`` with ``0 < lo < 1 < hi``; unoccluded
        balls at 2-3 m measure 1.00-1.05.
    shape_range
        Accepted principal variances of the blob relative to those of the ball's image at the
        estimate (the eigenvalues of ``E^-1/2 C E^-1/2``, ``C`` the blob's second moments, ``E``
        the expected ones), ``(lo, hi)`` with ``0 < lo < 1 < hi``: a smaller one is a ball cut
        by an occluder (``occluded``), a larger one two blobs merged (``ambiguous``).
        Unoccluded balls measure 0.97-1.03 (sensor noise 2-6 grey levels); a ball with 10 % of
        its diameter hidden about 0.85.
    correct_sphere
        Correct the estimate for the offset of the ellipse centre (see the module docstring).
    colour
        Colour class of the ball.
    min_area
        Blobs with fewer mask pixels are noise (see :func:`~castopt.vision.detect.detect_blobs`).
    """

    ball_radius: float = 0.04
    max_reprojection_px: float = 1.0
    area_range: tuple[float, float] = (0.8, 1.25)
    shape_range: tuple[float, float] = (0.9, 1.15)
    correct_sphere: bool = True
    colour: ColourRange = BLUE_TARGET
    min_area: float = 6.0

    def __post_init__(self) -> None:
        r = self.ball_radius
        if not (isinstance(r, int | float) and math.isfinite(r) and 0.0 < r < 0.5):
            raise ParameterError("stereo.ball_radius", f"got {r!r}, expected a number in "
                                 "(0, 0.5) m")
        e = self.max_reprojection_px
        if not (isinstance(e, int | float) and math.isfinite(e) and e > 0.0):
            raise ParameterError("stereo.max_reprojection_px", f"got {e!r}, expected a number "
                                 "> 0 px")
        for name in ("area_range", "shape_range"):
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
                ok = math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < 1.0 < hi
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ParameterError(f"stereo.{name}", f"got {value!r}, expected (lo, hi) with "
                                     "0 < lo < 1 < hi")
        if not (math.isfinite(self.min_area) and self.min_area >= 1.0):
            raise ParameterError("stereo.min_area", f"got {self.min_area!r}, expected a number "
                                 ">= 1 px")


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """How one camera of a rig was calibrated.

    Attributes
    ----------
    camera
        The estimated camera (intrinsics, distortion and pose).
    intrinsics
        The ``cv2.calibrateCamera`` estimate.
    pnp_rms_px
        RMS reprojection error of the pose fit over the world boards' corners, pixels.
    n_corners
        Corners used in the pose fit.
    half_turns
        Boards whose detected corner order was a half turn of the board's (and was reversed).
    """

    camera: PosedCamera
    intrinsics: IntrinsicsEstimate
    pnp_rms_px: float
    n_corners: int
    half_turns: int = 0


# ---------------------------------------------------------------------- geometry of the rig
def default_cameras(bearing: float = 0.0, model: CameraModel = DEFAULT_LENS,
                    centre_radius: float = DEFAULT_CENTRE_RADIUS,
                    distance: float = DEFAULT_DISTANCE, elevation: float = DEFAULT_ELEVATION,
                    half_angle: float = DEFAULT_HALF_ANGLE, height: float = 0.0
                    ) -> tuple[PosedCamera, PosedCamera]:
    """Two cameras looking at the workspace centre ``centre_radius (cos b, sin b, 0) + height e_z``.

    Each camera is ``distance`` from the centre, ``elevation`` above its horizontal plane and
    ``half_angle`` either side (left camera first, seen from the cameras) of the outward
    radial direction at bearing ``b``: the baseline is ``2 distance cos(elevation)
    sin(half_angle)`` (1.83 m by default).  No roll.
    """
    for name, value, lo, hi in (("bearing", bearing, -1e3, 1e3),
                                ("centre_radius", centre_radius, 0.0, 1e3),
                                ("distance", distance, 1e-3, 1e3),
                                ("elevation", elevation, -math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
                                ("half_angle", half_angle, 1e-3, math.pi / 2 - 1e-3),
                                ("height", height, -1e3, 1e3)):
        if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
            raise ParameterError(name, f"got {value!r}, expected a finite number in "
                                 f"[{lo:g}, {hi:g}]")
    radial = np.array([math.cos(bearing), math.sin(bearing), 0.0])
    side = np.array([-math.sin(bearing), math.cos(bearing), 0.0])
    centre = centre_radius * radial + np.array([0.0, 0.0, height])
    out = []
    for sign, name in ((-1.0, "left camera"), (1.0, "right camera")):
        direction = (math.cos(elevation) * (math.cos(half_angle) * radial
                                            + sign * math.sin(half_angle) * side)
                     + math.sin(elevation) * np.array([0.0, 0.0, 1.0]))
        out.append(PosedCamera.look_at(model, centre + distance * direction, centre, name=name))
    return out[0], out[1]


def default_boards(cameras: Sequence[PosedCamera], board: Chessboard | None = None,
                   centre: Sequence[float] | None = None) -> tuple[BoardPose, ...]:
    """Three chessboards at known world poses around the point both cameras look at.

    One faces the midpoint of the cameras at that point; one is 0.3 m nearer the cameras,
    0.3 m to the side and 0.25 m higher, one 0.3 m farther, 0.3 m to the other side and 0.25 m
    lower, these two turned by +-20 degrees about the vertical: their corners are not coplanar,
    which conditions the pose fit better than one board.  ``centre``: the point (default: the
    point nearest to both optical axes).
    """
    board = board or Chessboard()
    a, b = cameras
    mid = 0.5 * (a.position + b.position)
    c = _closest_point(a, b) if centre is None else finite_points("centre", centre).reshape(-1)
    towards = mid - c
    horizontal = np.array([towards[0], towards[1], 0.0])
    if np.linalg.norm(horizontal) < 1e-9:
        horizontal = np.array([1.0, 0.0, 0.0])
    horizontal /= np.linalg.norm(horizontal)
    side = np.cross([0.0, 0.0, 1.0], horizontal)
    poses = [BoardPose.facing(c, mid, board)]
    for shift, lateral, lift, turn in ((0.3, 0.3, 0.25, 0.35), (-0.3, -0.3, -0.25, -0.35)):
        at = c + shift * horizontal + lateral * side + np.array([0.0, 0.0, lift])
        cz, sz = math.cos(turn), math.sin(turn)
        rel = mid - at
        aim = at + np.array([cz * rel[0] - sz * rel[1], sz * rel[0] + cz * rel[1], rel[2]])
        poses.append(BoardPose.facing(at, aim, board))
    return tuple(poses)


def _closest_point(a: PosedCamera, b: PosedCamera) -> np.ndarray:
    """Midpoint of the shortest segment between the two optical axes."""
    pa, da, pb, db = a.position, a.axis, b.position, b.axis
    w = pa - pb
    A = np.array([[da @ da, -(da @ db)], [da @ db, -(db @ db)]])
    rhs = -np.array([w @ da, w @ db])
    try:
        s, t = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        raise ParameterError("cameras", "the optical axes are parallel") from None
    return 0.5 * (pa + s * da + pb + t * db)


# ---------------------------------------------------------------------- calibration
def _first_square_is_dark(frame: np.ndarray, corners: np.ndarray, board: Chessboard) -> bool:
    """Whether the square between corners 0, 1, cols and cols + 1 is dark in ``frame``.

    That square is dark on the board (:func:`~castopt.vision.render.render_chessboard`); after a
    half turn of the corner order the square in its place is light (one of ``cols``, ``rows`` is
    odd, the other even).
    """
    grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    grid = corners.reshape(board.rows, board.cols, 2)
    quad = np.array([grid[0, 0], grid[0, 1], grid[1, 1], grid[1, 0]])
    centre = quad.mean(axis=0)
    # the mean over a small patch, half way from the square's centre to its corners
    mask = np.zeros(grey.shape, np.uint8)
    patch = centre + 0.5 * (quad - centre)
    cv2.fillConvexPoly(mask, np.rint(patch).astype(np.int32), 255)
    if cv2.countNonZero(mask) == 0:
        u, v = np.rint(centre).astype(int)
        level = float(grey[v, u])
    else:
        level = float(cv2.mean(grey, mask=mask)[0])
    return level < 0.5 * (BOARD_DARK + BOARD_LIGHT)


def board_corners(frame: np.ndarray, board: Chessboard) -> tuple[np.ndarray, bool] | None:
    """Inner corners of ``board`` in ``frame`` in ``board.object_points()`` order (pixels), and
    whether the detected order was a half turn (then reversed); ``None`` if no board."""
    corners = find_chessboard(frame, board)
    if corners is None:
        return None
    if _first_square_is_dark(frame, corners, board):
        return corners, False
    turned = corners.reshape(board.rows, board.cols, 2)[::-1, ::-1].reshape(-1, 2)
    return turned, True


def calibrate_camera(truth: PosedCamera, boards: Sequence[BoardPose],
                     board: Chessboard | None = None, n_views: int = 12,
                     noise_sigma: float = 2.0, seed: int = 0) -> CameraCalibration:
    """Calibrate one camera from images it renders (its true parameters are not read).

    Intrinsics from ``n_views`` chessboard views (:func:`~castopt.vision.intrinsics.
    synthetic_intrinsics`), then the pose by PnP on the corners of ``boards`` (world poses
    known) in one frame each.

    Raises
    ------
    CalibrationError
        A board not found in its frame, or a failed pose fit.
    """
    board = board or Chessboard()
    if len(boards) < 1:
        raise ParameterError("boards", "expected at least one board pose")
    intr = synthetic_intrinsics(truth.model, board, n_views=n_views, noise_sigma=noise_sigma,
                                seed=seed)
    model = intr.camera
    obj, img, turns = [], [], 0
    for k, pose in enumerate(boards):
        frame = render_board(truth, board, pose, noise_sigma=noise_sigma, seed=seed + 500 + k)
        found = board_corners(frame, board)
        if found is None:
            raise CalibrationError(f"{truth.name}: board {k} not found in its calibration frame")
        corners, turned = found
        turns += int(turned)
        obj.append(pose.world_points(board))
        img.append(corners)
    obj_pts = np.concatenate(obj).astype(np.float64)
    img_pts = np.concatenate(img).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj_pts, img_pts, model.K, model.dist,
                                  flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError(f"{truth.name}: cv2.solvePnP failed")
    rvec, tvec = cv2.solvePnPRefineLM(obj_pts, img_pts, model.K, model.dist, rvec, tvec,
                                      _PNP_CRITERIA)
    R, _ = cv2.Rodrigues(rvec)
    camera = PosedCamera(model=model, R=R, t=tvec.reshape(3), name=truth.name)
    residual = camera.project(obj_pts) - img_pts
    rms = float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))
    return CameraCalibration(camera=camera, intrinsics=intr, pnp_rms_px=rms,
                             n_corners=len(obj_pts), half_turns=turns)


# ---------------------------------------------------------------------- the rig
def _check_frame(frame: object, camera: PosedCamera) -> str:
    if not isinstance(frame, np.ndarray):
        return f"frame is a {type(frame).__name__}, expected a numpy array"
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        return f"frame is {frame.dtype} {frame.shape}, expected (height, width, 3) uint8 BGR"
    if frame.shape[:2] != (camera.model.height, camera.model.width):
        return (f"frame is {frame.shape[1]}x{frame.shape[0]}, the camera is "
                f"{camera.model.width}x{camera.model.height}")
    return ""


def _stamp(stamp: float) -> float:
    if not (isinstance(stamp, int | float) and math.isfinite(stamp)):
        raise ParameterError("stamp", f"got {stamp!r}, expected a finite time in s")
    return float(stamp)


def _triangulate(Pa: np.ndarray, Pb: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``cv2.triangulatePoints`` of ideal pixels ``(N, 2)``, as world points ``(N, 3)``."""
    h = cv2.triangulatePoints(Pa, Pb, a.T.copy(), b.T.copy())
    with np.errstate(divide="ignore", invalid="ignore"):
        return (h[:3] / h[3]).T


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Two cameras: the true ones (rendering) and their calibrated estimates (measurement).

    Parameters
    ----------
    truth
        The two synthetic cameras that render frames.
    calibrated
        Their estimates, used by :meth:`measure` and :meth:`triangulate`; ``truth`` itself for
        an ideal rig (tests), or what :meth:`calibrate` estimates.
    config
        :class:`StereoConfig`.
    calibration
        How ``calibrated`` was obtained (``None`` if given).
    """

    truth: tuple[PosedCamera, PosedCamera]
    calibrated: tuple[PosedCamera, PosedCamera]
    config: StereoConfig = field(default_factory=StereoConfig)
    calibration: tuple[CameraCalibration, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("truth", "calibrated"):
            cams = tuple(getattr(self, name))
            if len(cams) != 2 or not all(isinstance(c, PosedCamera) for c in cams):
                raise ParameterError(f"rig.{name}", "expected two PosedCamera")
            object.__setattr__(self, name, cams)
        for a, b in zip(self.truth, self.calibrated, strict=True):
            if (a.model.width, a.model.height) != (b.model.width, b.model.height):
                raise ParameterError("rig.calibrated", f"{b.name}: image size differs from the "
                                     "true camera's")
        if np.linalg.norm(self.calibrated[0].position - self.calibrated[1].position) < 1e-6:
            raise ParameterError("rig.calibrated", "the two cameras are at one point: no "
                                 "baseline")

    # ------------------------------------------------------------------ construction
    @classmethod
    def calibrate(cls, truth: Sequence[PosedCamera], boards: Sequence[BoardPose] | None = None,
                  board: Chessboard | None = None, n_views: int = 12, noise_sigma: float = 2.0,
                  seed: int = 0, config: StereoConfig | None = None) -> StereoRig:
        """Calibrate both cameras from rendered images (:func:`calibrate_camera`).

        ``boards``: the world poses of the calibration boards (default :func:`default_boards`).
        Camera ``i`` uses seed ``seed + 1000 i``.
        """
        truth = tuple(truth)
        if len(truth) != 2:
            raise ParameterError("truth", f"expected two cameras, got {len(truth)}")
        board = board or Chessboard()
        boards = tuple(boards) if boards is not None else default_boards(truth, board)
        cal = tuple(calibrate_camera(cam, boards, board, n_views=n_views,
                                     noise_sigma=noise_sigma, seed=seed + 1000 * i)
                    for i, cam in enumerate(truth))
        return cls(truth=truth, calibrated=(cal[0].camera, cal[1].camera),
                   config=config or StereoConfig(), calibration=cal)

    def rotated(self, angle: float) -> StereoRig:
        """The rig after the world is turned by ``angle`` (rad) about ``z``.

        Exactly what calibrating the turned rig with the turned boards gives (the images are
        the same), without repeating the calibration.
        """
        cal = None if self.calibration is None else tuple(
            replace(c, camera=c.camera.rotated_about_z(angle)) for c in self.calibration)
        return replace(self, truth=tuple(c.rotated_about_z(angle) for c in self.truth),
                       calibrated=tuple(c.rotated_about_z(angle) for c in self.calibrated),
                       calibration=cal)

    def with_config(self, config: StereoConfig) -> StereoRig:
        """The same cameras with other estimator settings."""
        return replace(self, config=config)

    # ------------------------------------------------------------------ geometry
    @property
    def projection_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """The calibrated 3x4 ``K [R | t]`` of the two cameras."""
        return self.calibrated[0].P, self.calibrated[1].P

    def in_view(self, points: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Boolean ``(N,)``: in front of both true cameras, ``margin_px`` inside both images."""
        pts = finite_points("points", points)
        return self.truth[0].in_view(pts, margin_px) & self.truth[1].in_view(pts, margin_px)

    def triangulate(self, ideal_a: np.ndarray, ideal_b: np.ndarray) -> np.ndarray:
        """World points ``(N, 3)`` from ideal pixels ``(N, 2)`` of each calibrated camera
        (``cv2.triangulatePoints``; linear, from the projection matrices).

        Raises
        ------
        ParameterError
            Non-finite pixels or different counts.
        """
        a = finite_points("ideal_a", ideal_a, 2)
        b = finite_points("ideal_b", ideal_b, 2)
        if len(a) != len(b):
            raise ParameterError("ideal_b", f"expected {len(a)} points, got {len(b)}")
        Pa, Pb = self.projection_matrices
        return _triangulate(Pa, Pb, a, b)

    def estimate(self, ideal_a: np.ndarray, ideal_b: np.ndarray) -> tuple[np.ndarray, float]:
        """Ball centre from the ideal-pixel centroids of its two images, and the largest
        reprojection error (px) of the estimate.

        Triangulates, moves each centroid by the offset between the ellipse centre and the
        projected centre at that estimate (``correct_sphere``) and triangulates again, twice
        (the offset changes slowly with the point: the second pass leaves ~1e-9 m).
        """
        a = finite_points("ideal_a", ideal_a, 2)
        b = finite_points("ideal_b", ideal_b, 2)
        X = self.triangulate(a, b)
        cams = self.calibrated
        a0, b0 = a, b
        for _ in range(2 if self.config.correct_sphere else 0):
            if not np.all(np.isfinite(X)):
                break
            ea, eb = (sphere_image_centre(c, X, self.config.ball_radius) for c in cams)
            pa, pb = (c.ideal_project(X) for c in cams)
            if not (np.all(np.isfinite(ea)) and np.all(np.isfinite(eb))):
                break
            a, b = a0 - (ea - pa), b0 - (eb - pb)
            X = self.triangulate(a, b)
        if not np.all(np.isfinite(X)):
            return X, math.inf
        err = max(float(np.max(np.linalg.norm(c.ideal_project(X) - p, axis=1)))
                  for c, p in ((cams[0], a), (cams[1], b)))
        return X, err if math.isfinite(err) else math.inf

    def estimate_many(self, ideal_a: np.ndarray, ideal_b: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`estimate` of each of ``N`` balls at once: centres ``(N, 3)`` from the
        ideal-pixel centroids ``(N, 2)`` of their images in the two cameras, and each one's
        largest reprojection error ``(N,)`` (px, ``inf`` where the estimate is not finite).

        The same passes as :meth:`estimate`, point by point (a point whose estimate or ellipse
        centre is not finite keeps the estimate of its previous pass), each pass one
        ``cv2.triangulatePoints`` call for all the points still corrected.

        Raises
        ------
        ParameterError
            Non-finite pixels or different counts.
        """
        a = finite_points("ideal_a", ideal_a, 2)
        b = finite_points("ideal_b", ideal_b, 2)
        if len(a) != len(b):
            raise ParameterError("ideal_b", f"expected {len(a)} points, got {len(b)}")
        return self._estimate_many(a, b)

    def _estimate_many(self, a0: np.ndarray, b0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`estimate_many` on checked finite ``(N, 2)`` arrays."""
        cams, radius = self.calibrated, self.config.ball_radius
        Pa, Pb = self.projection_matrices
        X = _triangulate(Pa, Pb, a0, b0)
        a, b = a0.copy(), b0.copy()
        active = np.all(np.isfinite(X), axis=1)
        for _ in range(2 if self.config.correct_sphere else 0):
            idx = np.flatnonzero(active)
            if not idx.size:
                break
            Xi = X[idx]
            ea, eb = (sphere_image_centre(c, Xi, radius) for c in cams)
            pa, pb = (c.ideal_project(Xi) for c in cams)
            good = np.all(np.isfinite(ea), axis=1) & np.all(np.isfinite(eb), axis=1)
            active[idx[~good]] = False
            idx = idx[good]
            if not idx.size:
                break
            a[idx] = a0[idx] - (ea[good] - pa[good])
            b[idx] = b0[idx] - (eb[good] - pb[good])
            X[idx] = _triangulate(Pa, Pb, a[idx], b[idx])
            active[idx] = np.all(np.isfinite(X[idx]), axis=1)
        err = np.full(len(X), math.inf)
        fin = np.all(np.isfinite(X), axis=1)
        if fin.any():
            Xf = X[fin]
            e = np.maximum(np.linalg.norm(cams[0].ideal_project(Xf) - a[fin], axis=1),
                           np.linalg.norm(cams[1].ideal_project(Xf) - b[fin], axis=1))
            err[fin] = np.where(np.isfinite(e), e, math.inf)
        return X, err

    def expected_blob(self, camera: PosedCamera, point: np.ndarray
                      ) -> tuple[float, np.ndarray] | None:
        """Area (pixels) and second moments (2x2, pixels^2) of the ball's image at ``point``.

        From the outline (:func:`~castopt.vision.render3d.silhouette`, distortion included)
        taken as an ellipse ``c + A (cos phi, sin phi)``: its points have covariance
        ``A A^T / 2``, the filled ellipse ``A A^T / 4`` and area ``pi sqrt(det(A A^T))``.
        ``None`` when the ball is not wholly in front of the camera.
        """
        ring = silhouette(camera, point, self.config.ball_radius)
        if ring is None:
            return None
        d = ring - ring.mean(axis=0)
        cov = d.T @ d / len(d)
        return 2.0 * math.pi * math.sqrt(max(float(np.linalg.det(cov)), 0.0)), 0.5 * cov

    # ------------------------------------------------------------------ rendering
    def render(self, point: Sequence[float] | None, seed: int = 0, noise_sigma: float = 2.0,
               blur_sigma: float = 0.0, extra: Sequence[Sphere] = ()
               ) -> tuple[np.ndarray, np.ndarray]:
        """Frames of both true cameras with the ball at ``point`` (``None``: no ball) and the
        ``extra`` spheres (occluders, distractors); camera ``i`` uses noise seed
        ``2 seed + i``."""
        spheres = list(extra)
        if point is not None:
            p = finite_points("point", point).reshape(-1)
            if p.size != 3:
                raise ParameterError("point", f"expected (x, y, z) metres, got {point!r}")
            spheres.append(Sphere(tuple(p), self.config.ball_radius))
        if not (isinstance(seed, int | np.integer) and 0 <= int(seed) < 2 ** 62):
            raise ParameterError("seed", f"got {seed!r}, expected an integer in [0, 2^62)")
        frames = tuple(render_spheres(cam, spheres, noise_sigma=noise_sigma,
                                      blur_sigma=blur_sigma, seed=2 * int(seed) + i)
                       for i, cam in enumerate(self.truth))
        return frames[0], frames[1]

    # ------------------------------------------------------------------ measurement
    def _detect(self, frame: object, camera: PosedCamera) -> tuple[str, Blob | None, str]:
        reason = _check_frame(frame, camera)
        if reason:
            return "bad_frame", None, reason
        blobs = detect_blobs(np.ascontiguousarray(frame), self.config.colour,
                             min_area=self.config.min_area)
        if not blobs:
            return "target_lost", None, f"{camera.name}: no {self.config.colour.name} blob"
        if len(blobs) > 1:
            return "ambiguous", None, f"{camera.name}: {len(blobs)} {self.config.colour.name} blobs"
        return "ok", blobs[0], ""

    def measure(self, frames: Sequence[np.ndarray], stamp: float = 0.0,
                pixel_noise: Sequence[Sequence[float]] | None = None) -> StereoMeasurement:
        """Detect the ball in both frames and triangulate it.

        Parameters
        ----------
        frames
            The two cameras' frames (BGR ``uint8``), in the rig's order.
        stamp
            Time of the frames, seconds (finite).
        pixel_noise
            Optional ``(2, 2)`` offsets (pixels) added to the two detected centroids: centroid
            noise beyond the images' own (see :meth:`observe`).

        Returns
        -------
        StereoMeasurement
        """
        stamp = _stamp(stamp)
        if len(frames) != 2:
            raise ParameterError("frames", f"expected two frames, got {len(frames)}")
        found = [self._detect(f, c) for f, c in zip(frames, self.calibrated, strict=True)]
        statuses = tuple(s for s, _, _ in found)
        pixels = tuple(None if b is None else (float(b.centroid[0]), float(b.centroid[1]))
                       for _, b, _ in found)
        for kind, status in (("bad_frame", StereoStatus.BAD_FRAME),
                             ("target_lost", StereoStatus.TARGET_LOST),
                             ("ambiguous", StereoStatus.AMBIGUOUS)):
            if kind in statuses:
                message = "; ".join(m for s, _, m in found if s == kind)
                return StereoMeasurement(stamp, None, status, message, pixels, statuses)
        seen = np.array(pixels, dtype=float)
        if pixel_noise is not None:
            seen = seen + finite_points("pixel_noise", pixel_noise, 2)
        return self._from_pixels(stamp, seen, statuses, [b for _, b, _ in found])

    def _from_pixels(self, stamp: float, seen: np.ndarray, statuses: tuple[str, ...],
                     blobs: Sequence[Blob] | None) -> StereoMeasurement:
        """The estimate from the two (distorted) centroids, with the consistency checks."""
        cams = self.calibrated
        pixels = tuple((float(u), float(v)) for u, v in seen)
        ideal = [c.model.undistort_pixels(p.reshape(1, 2)) for c, p in zip(cams, seen,
                                                                            strict=True)]
        X, err = self.estimate(ideal[0], ideal[1])
        point = X[0]
        depths = [float(c.depth(point)[0]) if np.all(np.isfinite(point)) else math.nan
                  for c in cams]
        return self._verdict(stamp, point, depths, err, pixels, statuses, blobs)

    def _verdict(self, stamp: float, point: np.ndarray, depths: Sequence[float], err: float,
                 pixels: tuple[tuple[float, float], ...], statuses: tuple[str, ...],
                 blobs: Sequence[Blob] | None) -> StereoMeasurement:
        """The measurement of an estimate ``point`` (its depths in the calibrated cameras and
        its reprojection error): the ray checks, then the blobs' size and shape if given."""
        cams = self.calibrated
        if not (all(math.isfinite(v) for v in point) and min(depths) > self.config.ball_radius):
            return StereoMeasurement(stamp, None, StereoStatus.INCONSISTENT,
                                     "the rays meet behind a camera (or not at all)", pixels,
                                     statuses)
        if err > self.config.max_reprojection_px:
            return StereoMeasurement(stamp, None, StereoStatus.INCONSISTENT,
                                     f"the rays do not meet: reprojection error {err:.3g} px > "
                                     f"{self.config.max_reprojection_px:g} px", pixels, statuses,
                                     reprojection_px=err)
        if blobs is not None:
            for i, (blob, cam) in enumerate(zip(blobs, cams, strict=True)):
                judged = self._judge(blob, cam, point)
                if judged is not None:
                    status, why = judged
                    marks = tuple(status.value if j == i else st
                                  for j, st in enumerate(statuses))
                    return StereoMeasurement(stamp, None, status, f"{cam.name}: {why}", pixels,
                                             marks, reprojection_px=err)
        return StereoMeasurement(stamp, (float(point[0]), float(point[1]), float(point[2])),
                                 StereoStatus.OK, "", pixels, statuses, reprojection_px=err)

    def _judge(self, blob: Blob, camera: PosedCamera, point: np.ndarray
               ) -> tuple[StereoStatus, str] | None:
        """``None`` if the blob is the size and shape of the ball's image at ``point``, else the
        status (``ambiguous``: larger; ``occluded``: smaller or cut) and why."""
        expected = self.expected_blob(camera, point)
        if expected is None:
            return StereoStatus.INCONSISTENT, "the estimate is not in front of the camera"
        area, E = expected
        ratio = blob.area / area
        try:
            Li = np.linalg.inv(np.linalg.cholesky(E))
            shape = np.linalg.eigvalsh(Li @ np.asarray(blob.covariance) @ Li.T)
        except np.linalg.LinAlgError:
            return StereoStatus.INCONSISTENT, "degenerate image of the ball at the estimate"
        (alo, ahi), (slo, shi) = self.config.area_range, self.config.shape_range
        facts = (f"area {ratio:.2f}, principal variances {shape[0]:.2f} and {shape[1]:.2f} "
                 "times the ball's image")
        # the area first: a cut ball can look longer than the ball across the cut
        smaller = (f"blob smaller or less round than the ball ({facts}): partly hidden")
        larger = f"blob larger than the ball ({facts}): merged blobs"
        if ratio < alo:
            return StereoStatus.OCCLUDED, smaller
        if ratio > ahi:
            return StereoStatus.AMBIGUOUS, larger
        if shape[0] < slo:
            return StereoStatus.OCCLUDED, smaller
        if shape[1] > shi:
            return StereoStatus.AMBIGUOUS, larger
        return None

    def observe(self, point: Sequence[float], stamp: float = 0.0, seed: int = 0,
                noise_sigma: float = 2.0, pixel_sigma: float = 0.0, render: bool = True,
                extra: Sequence[Sphere] = ()) -> StereoMeasurement:
        """Measure the ball at ``point``: render, detect, triangulate (or a geometric shortcut).

        Parameters
        ----------
        point
            True ball centre, world metres (finite).
        stamp
            Time of the frames.
        seed
            Seed of the image noise and of the centroid noise.
        noise_sigma
            Sensor noise of the rendered frames, grey levels.
        pixel_sigma
            Gaussian noise (pixels, per coordinate, >= 0) added to each detected centroid: the
            camera noise of a Monte Carlo (:meth:`pixel_sigma_for` converts metres).
        render
            ``False``: no frames; the centroids are the true cameras' images of the ball's
            centre (:func:`~castopt.vision.render3d.sphere_image_centre`, distorted) plus the
            centroid noise, and a camera whose image does not contain the whole ball has lost
            it.  The estimation after detection is the same (calibrated cameras, sphere
            correction, ray check).
        extra
            Occluders and distractors (rendered only).
        """
        stamp = _stamp(stamp)
        p = finite_points("point", point).reshape(-1)
        if p.size != 3:
            raise ParameterError("point", f"expected (x, y, z) metres, got {point!r}")
        if not (isinstance(pixel_sigma, int | float) and math.isfinite(pixel_sigma)
                and 0.0 <= pixel_sigma <= 100.0):
            raise ParameterError("pixel_sigma", f"got {pixel_sigma!r}, expected a number in "
                                 "[0, 100] px")
        rng = np.random.default_rng((int(seed), 7))
        jitter = rng.standard_normal((2, 2)) * pixel_sigma
        if render:
            frames = self.render(p, seed=seed, noise_sigma=noise_sigma, extra=extra)
            return self.measure(frames, stamp, pixel_noise=jitter if pixel_sigma > 0 else None)
        if extra:
            raise ParameterError("extra", "occluders and distractors need render=True")
        statuses, seen = [], []
        for cam in self.truth:
            ideal = sphere_image_centre(cam, p, self.config.ball_radius)
            ring = silhouette(cam, p, self.config.ball_radius)
            visible = ring is not None and bool(np.all(np.isfinite(ideal))) and bool(
                np.all(cam.model.width - 1.5 >= ring[:, 0]) and np.all(ring[:, 0] >= 0.5)
                and np.all(cam.model.height - 1.5 >= ring[:, 1]) and np.all(ring[:, 1] >= 0.5))
            statuses.append("ok" if visible else "target_lost")
            seen.append(cam.model.distort_pixels(ideal).reshape(2) if visible else None)
        if "target_lost" in statuses:
            names = ", ".join(c.name for c, s in zip(self.truth, statuses, strict=True)
                              if s != "ok")
            return StereoMeasurement(stamp, None, StereoStatus.TARGET_LOST,
                                     f"{names}: the ball is not in the image",
                                     tuple(None if s is None else (float(s[0]), float(s[1]))
                                           for s in seen), tuple(statuses))
        return self._from_pixels(stamp, np.array(seen) + jitter, tuple(statuses), None)

    def observe_many(self, points: np.ndarray, stamps: Sequence[float],
                     seeds: Sequence[int], pixel_sigma: float = 0.0
                     ) -> list[StereoMeasurement]:
        """:meth:`observe` with ``render=False`` of many frames at once.

        Frame ``i`` measures the ball at ``points[i]`` at ``stamps[i]`` with the centroid noise
        of ``seeds[i]``: the same measurement as ``observe(points[i], stamps[i], seeds[i],
        pixel_sigma=pixel_sigma, render=False)`` (positions within ~1e-12 m, the same statuses
        and messages), with the geometry of all frames in a few array operations (the ellipse
        centres, the outlines, the distortion and its inverse, the triangulations and their
        sphere corrections, the ray checks).

        Parameters
        ----------
        points
            True ball centres ``(K, 3)``, world metres (finite).
        stamps
            ``K`` finite times of the frames, seconds.
        seeds
            ``K`` seeds of the centroid noise, integers in ``[0, 2^62)``.
        pixel_sigma
            Centroid noise, pixels per coordinate, in [0, 100].

        Returns
        -------
        list of StereoMeasurement
            One per frame, in order.
        """
        pts = finite_points("points", points)
        t = np.asarray(stamps, dtype=float).reshape(-1)
        if t.shape != (len(pts),) or not np.all(np.isfinite(t)):
            raise ParameterError("stamps", f"expected {len(pts)} finite times in s, got "
                                 f"{stamps!r}")
        seeds = list(seeds)
        if len(seeds) != len(pts) or not all(isinstance(s, int | np.integer)
                                             and 0 <= int(s) < 2 ** 62 for s in seeds):
            raise ParameterError("seeds", f"expected {len(pts)} integers in [0, 2^62), got "
                                 f"{seeds!r}")
        if not (isinstance(pixel_sigma, int | float) and math.isfinite(pixel_sigma)
                and 0.0 <= pixel_sigma <= 100.0):
            raise ParameterError("pixel_sigma", f"got {pixel_sigma!r}, expected a number in "
                                 "[0, 100] px")
        K, radius = len(pts), self.config.ball_radius
        if K == 0:
            return []
        # the centroids the true cameras see (observe(render=False)): the distorted ellipse
        # centre where the whole outline is inside the image
        seen = np.full((K, 2, 2), np.nan)
        visible = np.empty((K, 2), dtype=bool)
        for i, cam in enumerate(self.truth):
            ideal = sphere_image_centre(cam, pts, radius)
            ring = silhouettes(cam, pts, radius)
            w, h = cam.model.width, cam.model.height
            with np.errstate(invalid="ignore"):
                inside = ((ring[..., 0] <= w - 1.5) & (ring[..., 0] >= 0.5)
                          & (ring[..., 1] <= h - 1.5) & (ring[..., 1] >= 0.5))
            vis = np.all(inside, axis=1) & np.all(np.isfinite(ideal), axis=1)
            visible[:, i] = vis
            if vis.any():
                seen[vis, i] = cam.model.distort_pixels(ideal[vis]).reshape(-1, 2)
        both = visible.all(axis=1)
        out: list[StereoMeasurement | None] = [None] * K
        for j in np.flatnonzero(~both):
            statuses = tuple("ok" if v else "target_lost" for v in visible[j])
            names = ", ".join(c.name for c, v in zip(self.truth, visible[j], strict=True)
                              if not v)
            out[j] = StereoMeasurement(float(t[j]), None, StereoStatus.TARGET_LOST,
                                       f"{names}: the ball is not in the image",
                                       tuple((float(p[0]), float(p[1])) if v else None
                                             for p, v in zip(seen[j], visible[j],
                                                             strict=True)),
                                       statuses)
        idx = np.flatnonzero(both)
        if idx.size:
            seen_ok = seen[idx]
            if pixel_sigma > 0.0:  # the draws of observe(); with pixel_sigma = 0 they add 0
                seen_ok = seen_ok + np.array([
                    np.random.default_rng((int(seeds[j]), 7)).standard_normal((2, 2))
                    * pixel_sigma for j in idx])
            for j, m in zip(idx, self._from_pixels_many(t[idx], seen_ok), strict=True):
                out[j] = m
        return out  # type: ignore[return-value]

    def _from_pixels_many(self, stamps: np.ndarray, seen: np.ndarray) -> list[StereoMeasurement]:
        """:meth:`_from_pixels` (no blobs) of ``K`` frames: ``seen`` ``(K, 2, 2)``, the
        distorted centroids of frame ``k`` in the two cameras."""
        cams = self.calibrated
        ideal = [c.model.undistort_pixels(seen[:, i]).reshape(-1, 2)
                 for i, c in enumerate(cams)]
        X, err = self._estimate_many(ideal[0], ideal[1])
        fin = np.all(np.isfinite(X), axis=1)
        depths = np.full((len(X), 2), np.nan)
        for i, c in enumerate(cams):
            depths[fin, i] = c.depth(X[fin])
        statuses = ("ok", "ok")
        return [self._verdict(t, point, d, e, (tuple(pa), tuple(pb)), statuses, None)
                for t, point, d, e, (pa, pb) in zip(stamps.tolist(), X, depths.tolist(),
                                                    err.tolist(), seen.tolist(), strict=True)]

    def pixel_sigma_for(self, point: Sequence[float], sigma_m: float) -> float:
        """Centroid noise (px per coordinate) that gives a triangulation error of ``sigma_m``
        metres RMS per axis at ``point``.

        From the Jacobian ``J`` (3 x 4) of the triangulated point with respect to the four
        centroid coordinates: ``sigma_px = sigma_m / sqrt(trace(J J^T) / 3)``.  The error is not
        isotropic: mostly along the viewing direction.
        """
        p = finite_points("point", point).reshape(1, 3)
        if not (isinstance(sigma_m, int | float) and math.isfinite(sigma_m) and sigma_m >= 0.0):
            raise ParameterError("sigma_m", f"got {sigma_m!r}, expected a number >= 0 m")
        J = self.jacobian(p[0])
        return float(sigma_m / math.sqrt(np.trace(J @ J.T) / 3.0))

    def jacobian(self, point: Sequence[float], step_px: float = 1e-3) -> np.ndarray:
        """Jacobian (3 x 4, m/px) of the triangulated point with respect to the ideal pixels
        ``(u_a, v_a, u_b, v_b)`` at the images of ``point`` (central differences)."""
        p = finite_points("point", point).reshape(1, 3)
        a0, b0 = (c.ideal_project(p) for c in self.calibrated)
        if not (np.all(np.isfinite(a0)) and np.all(np.isfinite(b0))):
            raise ParameterError("point", "is behind a camera")
        J = np.empty((3, 4))
        for k in range(4):
            d = np.zeros(4)
            d[k] = step_px
            plus = self.triangulate(a0 + d[:2], b0 + d[2:])[0]
            minus = self.triangulate(a0 - d[:2], b0 - d[2:])[0]
            J[:, k] = (plus - minus) / (2 * step_px)
        return J


@functools.lru_cache(maxsize=4)
def _default_rig(seed: int) -> StereoRig:
    return StereoRig.calibrate(default_cameras(), seed=seed)


def default_rig(bearing: float = 0.0, seed: int = 0) -> StereoRig:
    """The default rig (:func:`default_cameras`), calibrated once per process and ``seed`` at
    bearing 0 and turned to ``bearing`` (:meth:`StereoRig.rotated`)."""
    if not (isinstance(bearing, int | float) and math.isfinite(bearing)):
        raise ParameterError("bearing", f"got {bearing!r}, expected a finite angle in rad")
    rig = _default_rig(int(seed))
    return rig if bearing == 0.0 else rig.rotated(float(bearing))
