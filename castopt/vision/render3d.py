"""Synthetic frames of a 3D scene seen by a :class:`~castopt.vision.pose.PosedCamera`.

Two kinds of object: coloured **spheres** (the target ball, occluders, distractors) in front of
a uniform wall, and a calibration **chessboard** on a plane at a known pose.  As in
:mod:`castopt.vision.render`, every pixel is evaluated at its centre through the full camera
model (distortion included) with a one-pixel linear edge ramp: a sphere covers a pixel by
``clip(0.5 - (theta - alpha) / s, 0, 1)``, where ``theta`` is the angle between the pixel's ray
and the direction of the sphere's centre, ``alpha`` the sphere's angular radius and ``s`` the
pixel's angular size; spheres are painted farthest first.  Then optional Gaussian blur, sensor
noise (grey levels) and 8-bit rounding; the noise comes from ``numpy.random.default_rng(seed)``.

The image of a sphere is an ellipse whose centre is not the projection of the sphere's centre
(off the optical axis it is pushed outwards by ~0.1 px for a 4 cm ball at 2.5 m and 30 degrees);
:func:`sphere_image_centre` gives that centre, so that a triangulation can correct for it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from castopt.errors import ParameterError
from castopt.vision.camera import CameraModel
from castopt.vision.pose import PosedCamera, finite_points
from castopt.vision.render import BLUE, WALL, Chessboard, shade_chessboard


@dataclass(frozen=True, eq=False)
class Sphere:
    """A uniformly coloured sphere: centre ``(x, y, z)`` and radius (metres), BGR colour."""

    centre: tuple[float, float, float]
    radius: float
    colour: tuple[float, float, float] = BLUE

    def __post_init__(self) -> None:
        c = finite_points("sphere.centre", self.centre).reshape(-1)
        if c.size != 3:
            raise ParameterError("sphere.centre", f"expected (x, y, z) metres, got "
                                 f"{self.centre!r}")
        object.__setattr__(self, "centre", tuple(float(v) for v in c))
        r = self.radius
        if not (isinstance(r, int | float) and math.isfinite(r) and 0.0 < r < 1.0):
            raise ParameterError("sphere.radius", f"got {r!r}, expected a number in (0, 1) m")


@dataclass(frozen=True, eq=False)
class BoardPose:
    """Where a :class:`~castopt.vision.render.Chessboard` is in the world.

    Parameters
    ----------
    origin
        World position of the board's inner corner ``(0, 0)``, metres.
    x_axis, y_axis
        World directions of the board's ``x`` (along its ``cols``) and ``y`` axes; normalised
        here, and must be orthogonal (within 1e-9 after normalisation).  The board's printed side
        faces ``x_axis x y_axis``: a camera sees it only from that side.
    """

    origin: tuple[float, float, float]
    x_axis: tuple[float, float, float]
    y_axis: tuple[float, float, float]

    def __post_init__(self) -> None:
        vals = {}
        for name in ("origin", "x_axis", "y_axis"):
            v = finite_points(f"board_pose.{name}", getattr(self, name)).reshape(-1)
            if v.size != 3:
                raise ParameterError(f"board_pose.{name}", f"expected 3 coordinates, got "
                                     f"{getattr(self, name)!r}")
            if name != "origin":
                n = float(np.linalg.norm(v))
                if n < 1e-12:
                    raise ParameterError(f"board_pose.{name}", "must be a non-zero vector")
                v = v / n
            vals[name] = v
        if abs(float(vals["x_axis"] @ vals["y_axis"])) > 1e-9:
            raise ParameterError("board_pose.y_axis", "must be orthogonal to x_axis")
        for name, v in vals.items():
            object.__setattr__(self, name, tuple(float(c) for c in v))

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the printed side (3,)."""
        return np.cross(self.x_axis, self.y_axis)

    @classmethod
    def facing(cls, centre: Sequence[float], towards: Sequence[float], board: Chessboard,
               up: Sequence[float] = (0.0, 0.0, 1.0)) -> BoardPose:
        """A board whose centre of corners is at ``centre``, printed side facing ``towards``,
        rows horizontal (``y_axis`` as close to ``up`` as the facing allows)."""
        c = finite_points("board_pose.centre", centre).reshape(-1)
        n = finite_points("board_pose.towards", towards).reshape(-1) - c
        u = finite_points("board_pose.up", up).reshape(-1)
        if np.linalg.norm(n) < 1e-9:
            raise ParameterError("board_pose.towards", "coincides with the board centre")
        n /= np.linalg.norm(n)
        x = np.cross(u, n)
        if np.linalg.norm(x) < 1e-6:
            raise ParameterError("board_pose.up", "is parallel to the board normal")
        x /= np.linalg.norm(x)
        y = np.cross(n, x)
        half = 0.5 * board.square * np.array([board.cols - 1, board.rows - 1])
        origin = c - half[0] * x - half[1] * y
        return cls(tuple(origin), tuple(x), tuple(y))

    def world_points(self, board: Chessboard) -> np.ndarray:
        """World coordinates ``(cols * rows, 3)`` of the inner corners, in
        ``board.object_points()`` order."""
        obj = board.object_points()
        R = np.column_stack([self.x_axis, self.y_axis, self.normal])
        return np.asarray(self.origin) + obj @ R.T

    def rotated_about_z(self, angle: float) -> BoardPose:
        """The same board after the world is turned by ``angle`` (rad) about ``z``."""
        c, s = math.cos(angle), math.sin(angle)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return BoardPose(tuple(Rz @ np.asarray(self.origin)), tuple(Rz @ np.asarray(self.x_axis)),
                         tuple(Rz @ np.asarray(self.y_axis)))


def _check_sigma(name: str, value: float, hi: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and 0.0 <= value <= hi):
        raise ParameterError(name, f"got {value!r}, expected a number in [0, {hi:g}]")
    return float(value)


def silhouettes(camera: PosedCamera, centres: np.ndarray, radius: float, n: int = 24
                ) -> np.ndarray:
    """Outlines of the images of spheres of one radius at ``centres`` ``(K, 3)``: pixels
    ``(K, n, 2)`` (distorted), as :func:`silhouette` for each centre, all NaN where that gives
    ``None``."""
    c_cam = camera.to_camera(np.asarray(centres, dtype=float))
    dist = np.sqrt(np.einsum("ij,ij->i", c_cam, c_cam))
    out = np.full((len(c_cam), n, 2), np.nan)
    front = (dist > radius) & (c_cam[:, 2] > radius)
    if not front.any():
        return out
    c_cam, dist = c_cam[front], dist[front]
    axis = c_cam / dist[:, None]
    shrink = 1.0 - (radius / dist) ** 2
    centre_c = c_cam * shrink[:, None]
    rho = radius * np.sqrt(shrink)
    helper = np.where((np.abs(axis[:, 0]) < 0.9)[:, None], np.array([1.0, 0.0, 0.0]),
                      np.array([0.0, 1.0, 0.0]))
    e1 = _cross(axis, helper)
    e1 /= np.sqrt(np.einsum("ij,ij->i", e1, e1))[:, None]
    e2 = _cross(axis, e1)
    phi = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = centre_c[:, None, :] + rho[:, None, None] * (np.cos(phi)[None, :, None] * e1[:, None]
                                                        + np.sin(phi)[None, :, None] * e2[:, None])
    ahead = np.all(ring[..., 2] > 1e-6 * dist[:, None], axis=1)
    # back to world, to reuse project()
    px = camera.project((ring.reshape(-1, 3) - camera.t) @ camera.R).reshape(-1, n, 2)
    ok = ahead & np.all(np.isfinite(px), axis=(1, 2))
    rows = np.flatnonzero(front)[ok]
    out[rows] = px[ok]
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two ``(K, 3)`` arrays (``numpy.cross`` without its overhead)."""
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])


def silhouette(camera: PosedCamera, centre: np.ndarray, radius: float, n: int = 24
               ) -> np.ndarray | None:
    """Pixels ``(n, 2)`` (distorted) of the outline of a sphere's image, evenly spaced around
    the circle where the sphere's tangent cone touches it; ``None`` unless the sphere is wholly
    in front of the camera (its outline then reaches the camera plane).  Many spheres at once:
    :func:`silhouettes`."""
    px = silhouettes(camera, np.asarray(centre, dtype=float).reshape(1, 3), radius, n)[0]
    return px if np.all(np.isfinite(px)) else None


def _silhouette_window(camera: PosedCamera, centre: np.ndarray, radius: float
                       ) -> tuple[slice, slice] | None:
    """Pixel window (rows, cols) that contains the image of a sphere."""
    px = silhouette(camera, centre, radius)
    if px is None:
        return None
    m = camera.model
    u0, v0 = np.floor(px.min(axis=0)).astype(int) - 3
    u1, v1 = np.ceil(px.max(axis=0)).astype(int) + 4
    u0, v0 = max(int(u0), 0), max(int(v0), 0)
    u1, v1 = min(int(u1), m.width), min(int(v1), m.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return slice(v0, v1), slice(u0, u1)


def _paint_sphere(img: np.ndarray, camera: PosedCamera, sphere: Sphere) -> None:
    c_cam = camera.to_camera(np.asarray(sphere.centre))[0]
    dist = float(np.linalg.norm(c_cam))
    if dist <= sphere.radius * (1.0 + 1e-9):
        raise ParameterError("sphere.centre", f"the {camera.name} is inside the sphere at "
                             f"{sphere.centre!r}")
    win = _silhouette_window(camera, np.asarray(sphere.centre), sphere.radius)
    if win is None:
        return
    rows, cols = win
    # one extra pixel on each side for the angular pixel size by differences
    v = np.arange(rows.start - 1, rows.stop + 1, dtype=float)
    u = np.arange(cols.start - 1, cols.stop + 1, dtype=float)
    uu, vv = np.meshgrid(u, v)
    d = camera.rays(np.stack([uu, vv], axis=-1))
    du = 0.5 * (d[1:-1, 2:] - d[1:-1, :-2])
    dv = 0.5 * (d[2:, 1:-1] - d[:-2, 1:-1])
    size = np.sqrt(np.linalg.norm(np.cross(du, dv), axis=-1))  # angular pixel side, rad
    d = d[1:-1, 1:-1]
    axis = c_cam / dist
    cosang = d @ axis
    sinang = np.linalg.norm(np.cross(d, axis), axis=-1)
    theta = np.arctan2(sinang, cosang)
    alpha = math.asin(sphere.radius / dist)
    cov = np.clip(0.5 - (theta - alpha) / size, 0.0, 1.0).astype(np.float32)[..., None]
    img[win] += cov * (np.array(sphere.colour, np.float32) - img[win])


def render_spheres(camera: PosedCamera, spheres: Sequence[Sphere], noise_sigma: float = 2.0,
                   blur_sigma: float = 0.0, seed: int | None = 0,
                   background: tuple[float, float, float] = WALL) -> np.ndarray:
    """Render spheres in front of a uniform background.

    Parameters
    ----------
    camera
        The (true) camera.
    spheres
        The spheres, any order (painted farthest from the camera first).
    noise_sigma
        Sensor noise, grey levels, in [0, 50].
    blur_sigma
        Gaussian blur, pixels, in [0, 10] (0: none).
    seed
        Seed of the noise.
    background
        BGR colour of the wall.

    Returns
    -------
    numpy.ndarray
        BGR ``uint8`` frame ``(height, width, 3)``.

    Raises
    ------
    ParameterError
        Out-of-range options, or the camera inside a sphere.
    """
    noise_sigma = _check_sigma("noise_sigma", noise_sigma, 50.0)
    blur_sigma = _check_sigma("blur_sigma", blur_sigma, 10.0)
    m = camera.model
    img = np.empty((m.height, m.width, 3), dtype=np.float32)
    img[:] = np.array(background, dtype=np.float32)
    order = sorted(spheres, key=lambda s: -float(np.linalg.norm(
        np.asarray(s.centre) - camera.position)))
    for sphere in order:
        _paint_sphere(img, camera, sphere)
    if blur_sigma > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0.0:
        rng = np.random.default_rng(seed)
        img += np.float32(noise_sigma) * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=8)
def _pixel_rays(model: CameraModel) -> np.ndarray:
    """Unit ray (camera frame) of every pixel centre, ``(height, width, 3)``, read-only."""
    u, v = np.meshgrid(np.arange(model.width, dtype=float), np.arange(model.height, dtype=float))
    cam = PosedCamera(model=model, R=np.eye(3), t=np.zeros(3))
    d = cam.rays(np.stack([u, v], axis=-1))
    d.setflags(write=False)
    return d


def render_board(camera: PosedCamera, board: Chessboard, pose: BoardPose,
                 noise_sigma: float = 2.0, seed: int | None = 0) -> np.ndarray:
    """Render a chessboard at ``pose`` as seen by ``camera`` (grey BGR ``uint8``).

    Each pixel's ray is intersected with the board's plane; the shading is that of
    :func:`~castopt.vision.render.render_chessboard`.  Pixels whose ray misses the plane, or meets
    its back, see the wall.
    """
    noise_sigma = _check_sigma("noise_sigma", noise_sigma, 50.0)
    d = _pixel_rays(camera.model) @ camera.R  # world directions
    c = camera.position
    o, n = np.asarray(pose.origin), pose.normal
    denom = d @ n
    s = ((o - c) @ n) / np.where(np.abs(denom) > 1e-12, denom, np.nan)
    front = (denom < 0.0) & (s > 0.0)  # the printed side, in front of the camera
    p = c + np.where(front, s, np.nan)[..., None] * d
    X = (p - o) @ np.asarray(pose.x_axis)
    Y = (p - o) @ np.asarray(pose.y_axis)
    size = np.sqrt(np.abs(np.gradient(X, axis=1) * np.gradient(Y, axis=0)
                          - np.gradient(X, axis=0) * np.gradient(Y, axis=1)))
    far = 1e6 * board.square
    bad = ~(np.isfinite(X) & np.isfinite(Y) & np.isfinite(size) & (size > 0))
    X, Y = np.where(bad, far, X), np.where(bad, far, Y)
    size = np.where(bad, 1.0, size)
    return shade_chessboard(X, Y, size, board, (0.0, 0.0), noise_sigma, seed)


def sphere_image_centre(camera: PosedCamera, centre: np.ndarray, radius: float) -> np.ndarray:
    """Ideal pixel ``(N, 2)`` of the centre of the ellipse a sphere projects to.

    The tangent cone of a sphere of centre ``C`` (camera coordinates) and radius ``r`` is
    ``(X . C)^2 = (|C|^2 - r^2) |X|^2``; on the normalised image plane ``X = (x, y, 1)`` that is
    the conic ``M = C C^T - (|C|^2 - r^2) I``, whose centre solves
    ``M[:2, :2] (x, y) = -M[:2, 2]``.  With ``k = |C|^2 - r^2`` that 2x2 system is
    ``(C' C'^T - k I) (x, y) = -C_z C'`` (``C' = (C_x, C_y)``), whose solution is
    ``(x, y) = C_z C' / (C_z^2 - r^2)`` (``C'`` is an eigenvector of the matrix, eigenvalue
    ``|C'|^2 - k = r^2 - C_z^2``), computed for all centres at once.  NaN where the sphere is
    not wholly in front of the camera.
    """
    cam = camera.to_camera(np.asarray(centre, dtype=float).reshape(-1, 3))
    cz = cam[:, 2]
    k = np.einsum("ij,ij->i", cam, cam) - radius * radius
    front = (cz > radius) & (k > 0.0)
    out = np.full((len(cam), 2), np.nan)
    if front.any():
        c = cam[front]
        scale = c[:, 2] / (c[:, 2] * c[:, 2] - radius * radius)
        m = camera.model
        out[front, 0] = m.fx * (scale * c[:, 0]) + m.cx
        out[front, 1] = m.fy * (scale * c[:, 1]) + m.cy
    return out
