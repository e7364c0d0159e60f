"""A camera at an arbitrary pose in 3D: projection, pixel rays, projection matrix.

:class:`~castopt.vision.camera.CameraModel` is posed in front of the throwing plane; a stereo rig
looks at a 3D workspace from anywhere.  :class:`PosedCamera` takes the intrinsics and radial
distortion of a ``CameraModel`` (its plane pose is ignored) and a rigid pose ``x_c = R X + t``
from world to camera coordinates (OpenCV camera frame: ``x`` right, ``y`` down, ``z`` along the
optical axis).  Pixels follow the OpenCV convention (integer coordinates are pixel centres);
*ideal* pixels are those an undistorted pinhole camera with the same ``K`` would see.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from castopt.errors import ParameterError
from castopt.vision.camera import CameraModel


def finite_points(name: str, points: object, width: int = 3) -> np.ndarray:
    """``points`` as a finite ``(N, width)`` float array (a single point becomes ``(1, width)``).

    Raises
    ------
    ParameterError
        Not numeric, the wrong shape, or a NaN / infinite coordinate (named by its index).
    """
    try:
        arr = np.array(points, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, f"expected numbers, got {points!r}") from None
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ParameterError(name, f"expected ({width},) or (N, {width}) coordinates, got shape "
                             f"{np.shape(points)}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise ParameterError(name, f"coordinate [{i}, {j}] is {arr[i, j]!r}, expected a finite "
                             "number")
    return arr


def rotation_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about the world ``z`` axis (3x3)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class PosedCamera:
    """Intrinsics and distortion of ``model``, posed by ``x_c = R X + t``.

    Parameters
    ----------
    model
        The camera's intrinsics (``fx, fy, cx, cy``), radial distortion and image size; its
        plane pose (``position``, ``yaw`` ...) is not used.
    R
        Rotation world -> camera (3x3, orthonormal, determinant +1 within 1e-9).
    t
        Translation world -> camera (3,), metres.
    name
        A label for messages.
    """

    model: CameraModel
    R: np.ndarray
    t: np.ndarray
    name: str = "camera"

    def __post_init__(self) -> None:
        if not isinstance(self.model, CameraModel):
            raise ParameterError(f"{self.name}.model", f"expected a CameraModel, got "
                                 f"{type(self.model).__name__}")
        R = finite_points(f"{self.name}.R", self.R)
        if R.shape != (3, 3):
            raise ParameterError(f"{self.name}.R", f"expected a 3x3 rotation, got shape {R.shape}")
        if (np.abs(R @ R.T - np.eye(3)).max() > 1e-9 or abs(np.linalg.det(R) - 1.0) > 1e-9):
            raise ParameterError(f"{self.name}.R", "expected a rotation (orthonormal, det +1)")
        t = finite_points(f"{self.name}.t", self.t).reshape(-1)
        if t.size != 3:
            raise ParameterError(f"{self.name}.t", f"expected 3 coordinates, got {t.size}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        R.setflags(write=False)
        t.setflags(write=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def look_at(cls, model: CameraModel, position: Sequence[float], target: Sequence[float],
                up: Sequence[float] = (0.0, 0.0, 1.0), name: str = "camera") -> PosedCamera:
        """A camera at ``position`` whose optical axis passes through ``target``.

        Image rows are parallel to the plane orthogonal to ``up`` (no roll): ``up`` points up in
        the image.

        Raises
        ------
        ParameterError
            Non-finite input, ``target`` at ``position``, or ``up`` along the optical axis.
        """
        c = finite_points(f"{name}.position", position).reshape(-1)
        p = finite_points(f"{name}.target", target).reshape(-1)
        u = finite_points(f"{name}.up", up).reshape(-1)
        if c.size != 3 or p.size != 3 or u.size != 3:
            raise ParameterError(name, "position, target and up need 3 coordinates each")
        forward = p - c
        if np.linalg.norm(forward) < 1e-9:
            raise ParameterError(f"{name}.target", "coincides with the camera position")
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, u)
        if np.linalg.norm(x) < 1e-6 * max(np.linalg.norm(u), 1e-300):
            raise ParameterError(f"{name}.up", "is parallel to the optical axis")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)  # image down
        R = np.vstack([x, y, z])
        return cls(model=model, R=R, t=-R @ c, name=name)

    def rotated_about_z(self, angle: float) -> PosedCamera:
        """The same camera after the world is turned by ``angle`` (rad) about ``z``."""
        angle = float(angle)
        if not math.isfinite(angle):
            raise ParameterError("angle", f"expected a finite angle in rad, got {angle!r}")
        return replace(self, R=self.R @ rotation_z(angle).T, t=self.t.copy())

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name of the intrinsic matrix
        """3x3 intrinsic matrix."""
        return self.model.K

    @property
    def position(self) -> np.ndarray:
        """Optical centre in world coordinates (3,)."""
        return -self.R.T @ self.t

    @property
    def axis(self) -> np.ndarray:
        """Unit optical axis in world coordinates (3,)."""
        return self.R[2].copy()

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the usual name of the projection matrix
        """3x4 projection matrix ``K [R | t]`` (world -> ideal pixels, homogeneous)."""
        return self.K @ np.column_stack([self.R, self.t])

    # ------------------------------------------------------------------ mappings
    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points ``(N, 3)`` in camera coordinates ``(N, 3)``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        return pts @ self.R.T + self.t

    def ideal_project(self, points: np.ndarray) -> np.ndarray:
        """Ideal (undistorted) pixels ``(N, 2)`` of world points; NaN for a point at or behind
        the camera (depth <= 0)."""
        cam = self.to_camera(points)
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.model.fx * cam[:, 0] / z + self.model.cx
            v = self.model.fy * cam[:, 1] / z + self.model.cy
        out = np.column_stack([u, v])
        out[z <= 0.0] = np.nan
        return out

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels ``(N, 2)`` (distorted, as seen) of world points; NaN behind the camera."""
        ideal = self.ideal_project(points)
        front = np.all(np.isfinite(ideal), axis=1)
        out = np.full_like(ideal, np.nan)
        if front.any():
            out[front] = self.model.distort_pixels(ideal[front]).reshape(-1, 2)
        return out

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Depth along the optical axis of world points ``(N,)``."""
        return self.to_camera(points)[:, 2]

    def in_view(self, points: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Boolean ``(N,)``: in front of the camera and projected at least ``margin_px`` inside
        the image."""
        px = self.project(points)
        w, h = self.model.width, self.model.height
        with np.errstate(invalid="ignore"):
            return ((px[:, 0] >= margin_px - 0.5) & (px[:, 0] <= w - 0.5 - margin_px)
                    & (px[:, 1] >= margin_px - 0.5) & (px[:, 1] <= h - 0.5 - margin_px))

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit ray directions in camera coordinates of (distorted) pixels, shape ``(..., 3)``."""
        pts = np.asarray(pixels, dtype=float)
        flat = pts.reshape(-1, 2)
        m = self.model
        if m.distorted:
            normal = cv2.undistortPointsIter(flat.reshape(-1, 1, 2), m.K, m.dist, None, None,
                                             (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                              40, 1e-12)).reshape(-1, 2)
        else:
            normal = np.column_stack([(flat[:, 0] - m.cx) / m.fx, (flat[:, 1] - m.cy) / m.fy])
        d = np.column_stack([normal, np.ones(len(normal))])
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return d.reshape(*pts.shape[:-1], 3)
