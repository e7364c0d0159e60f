"""Synthetic frames of the throwing plane: red calibration markers and a blue target.

The renderer evaluates the scene at the plane point seen by each pixel centre (through the full
camera model, distortion included), with a one-pixel linear edge ramp for anti-aliasing, then
applies the optional effects in the order a camera would: illumination (gain and a horizontal
gradient), optical blur (Gaussian), sensor noise (Gaussian, in grey levels) and 8-bit
quantisation.  Everything random comes from ``numpy.random.default_rng(seed)``: the same arguments
give the same frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from castopt.errors import ParameterError
from castopt.vision.camera import CameraModel

#: BGR colours of the scene.
BLUE = (190.0, 75.0, 30.0)
RED = (35.0, 35.0, 200.0)
WALL = (168.0, 170.0, 172.0)
GROUND = (95.0, 100.0, 104.0)
OCCLUDER = (70.0, 78.0, 84.0)

#: Marker layout (world metres): a ring outside the workspace x in [-0.5, 2.5], y in [0, 2.2]:
#: four corners and one marker on each side, the side markers placed off the middle so that no
#: mirror image or rotation of the layout maps it onto itself (the nearest coincidence is 0.3 m,
#: 48 px at 3 m): a mirrored or upside-down frame cannot pass for a valid one.
DEFAULT_MARKERS = np.array([
    [-0.65, -0.12], [0.40, -0.12], [2.65, -0.12],
    [-0.65, 0.60], [2.65, 1.30],
    [-0.65, 2.32], [1.30, 2.32], [2.65, 2.32],
])

#: Workspace the camera must see (metres): x range, y range.
WORKSPACE = ((-0.5, 2.5), (0.0, 2.2))


@dataclass(frozen=True)
class Disc:
    """A coloured disc on the plane: centre ``(x, y)`` and radius in metres, BGR colour."""

    x: float
    y: float
    radius: float
    colour: tuple[float, float, float] = BLUE


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle on the plane (an occluder in front of the target)."""

    x0: float
    y0: float
    x1: float
    y1: float
    colour: tuple[float, float, float] = OCCLUDER


@dataclass(frozen=True)
class SceneOptions:
    """Rendering options.

    Parameters
    ----------
    noise_sigma
        Sensor noise standard deviation in grey levels, in [0, 50].
    blur_sigma
        Gaussian blur standard deviation in pixels, in [0, 10] (0: none).
    gain
        Illumination gain, in (0, 4].
    gradient
        Relative illumination change from the left to the right edge, in (-1, 1).
    target_radius, marker_radius
        Radii in metres, in (0, 0.5).
    hidden_markers
        Indices of markers not drawn (a missing marker).
    occluders
        Boxes drawn over the target.
    distractors
        Extra discs (other blue or red blobs).
    """

    noise_sigma: float = 2.0
    blur_sigma: float = 0.0
    gain: float = 1.0
    gradient: float = 0.0
    target_radius: float = 0.04
    marker_radius: float = 0.03
    hidden_markers: tuple[int, ...] = ()
    occluders: tuple[Box, ...] = ()
    distractors: tuple[Disc, ...] = ()

    def __post_init__(self) -> None:
        checks = {
            "noise_sigma": (0.0, 50.0, False), "blur_sigma": (0.0, 10.0, False),
            "gain": (0.0, 4.0, True), "gradient": (-1.0, 1.0, True),
            "target_radius": (0.0, 0.5, True), "marker_radius": (0.0, 0.5, True),
        }
        for name, (lo, hi, open_lo) in checks.items():
            value = getattr(self, name)
            ok = isinstance(value, int | float) and math.isfinite(value) and (
                (value > lo if open_lo else value >= lo) and value <= hi)
            if name in ("gradient", "target_radius", "marker_radius"):
                ok = ok and value < hi
            if not ok:
                left = "(" if open_lo else "["
                right = ")" if name in ("gradient", "target_radius", "marker_radius") else "]"
                raise ParameterError(f"scene.{name}",
                                     f"got {value!r}, expected a number in {left}{lo}, {hi}{right}")


class Renderer:
    """Render frames of the plane seen by one camera.

    Parameters
    ----------
    camera
        The camera model (distortion included).
    markers
        ``(M, 2)`` marker centres in world metres.
    """

    def __init__(self, camera: CameraModel | None = None,
                 markers: Sequence[Sequence[float]] | np.ndarray | None = None) -> None:
        self.camera = camera or CameraModel()
        self.markers = np.array(DEFAULT_MARKERS if markers is None else markers, dtype=float)
        if self.markers.ndim != 2 or self.markers.shape[1] != 2 or len(self.markers) < 1:
            raise ParameterError("markers", f"expected an (M, 2) array of world points, "
                                 f"got shape {self.markers.shape}")
        self._X, self._Y, self._size = self.camera.pixel_world_maps()
        base = np.empty((self.camera.height, self.camera.width, 3), dtype=np.float32)
        base[:] = np.array(WALL, dtype=np.float32)
        ground = self._coverage_halfplane()
        base += ground[..., None] * (np.array(GROUND, np.float32) - np.array(WALL, np.float32))
        self._background = base
        u = np.arange(self.camera.width, dtype=np.float32)
        self._ramp = (u - self.camera.cx) / self.camera.width  # in [-0.5, 0.5]
        self._pixel_m = self.camera.metres_per_pixel()

    def _coverage_halfplane(self) -> np.ndarray:
        """Coverage of the ground (y < 0) at each pixel."""
        return np.clip(0.5 - self._Y / self._size, 0.0, 1.0).astype(np.float32)

    def _window(self, x: float, y: float, reach: float) -> tuple[slice, slice] | None:
        """Pixel window (rows, cols) that may see the plane square of half-side ``reach``."""
        corners = np.array([[x - reach, y - reach], [x + reach, y - reach],
                            [x - reach, y + reach], [x + reach, y + reach], [x, y]])
        px = self.camera.project(corners)
        if not np.all(np.isfinite(px)):
            return None
        u0, v0 = np.floor(px.min(axis=0)).astype(int) - 3
        u1, v1 = np.ceil(px.max(axis=0)).astype(int) + 4
        u0, v0 = max(u0, 0), max(v0, 0)
        u1, v1 = min(u1, self.camera.width), min(v1, self.camera.height)
        if u0 >= u1 or v0 >= v1:
            return None
        return slice(v0, v1), slice(u0, u1)

    def _paint_disc(self, img: np.ndarray, disc: Disc) -> None:
        win = self._window(disc.x, disc.y, disc.radius * 1.2 + 3 * self._pixel_m)
        if win is None:
            return
        X, Y, s = self._X[win], self._Y[win], self._size[win]
        cov = np.clip(0.5 - (np.hypot(X - disc.x, Y - disc.y) - disc.radius) / s, 0.0, 1.0)
        cov = cov.astype(np.float32)[..., None]
        img[win] += cov * (np.array(disc.colour, np.float32) - img[win])

    def _paint_box(self, img: np.ndarray, box: Box) -> None:
        xm, ym = 0.5 * (box.x0 + box.x1), 0.5 * (box.y0 + box.y1)
        reach = 0.5 * max(abs(box.x1 - box.x0), abs(box.y1 - box.y0)) + 0.02
        win = self._window(xm, ym, reach)
        if win is None:
            return
        X, Y, s = self._X[win], self._Y[win], self._size[win]
        cx = np.clip(0.5 + (np.minimum(X - min(box.x0, box.x1), max(box.x0, box.x1) - X)) / s,
                     0.0, 1.0)
        cy = np.clip(0.5 + (np.minimum(Y - min(box.y0, box.y1), max(box.y0, box.y1) - Y)) / s,
                     0.0, 1.0)
        cov = (cx * cy).astype(np.float32)[..., None]
        img[win] += cov * (np.array(box.colour, np.float32) - img[win])

    def render(self, target: Sequence[float] | None, options: SceneOptions | None = None,
               seed: int | None = 0) -> np.ndarray:
        """Render one BGR ``uint8`` frame.

        Parameters
        ----------
        target
            World position ``(x, y)`` of the blue target in metres, or ``None`` for no target.
        options
            Effects (noise, blur, illumination, occlusion, distractors, hidden markers).
        seed
            Seed of the sensor noise.

        Returns
        -------
        numpy.ndarray
            ``(height, width, 3)`` ``uint8`` frame.
        """
        opts = options or SceneOptions()
        img = self._background.copy()
        for i, (mx, my) in enumerate(self.markers):
            if i in opts.hidden_markers:
                continue
            self._paint_disc(img, Disc(float(mx), float(my), opts.marker_radius, RED))
        if target is not None:
            tx, ty = (float(v) for v in target)
            if not (math.isfinite(tx) and math.isfinite(ty)):
                raise ParameterError("target",
                                     f"expected a finite (x, y) in metres, got {target!r}")
            self._paint_disc(img, Disc(tx, ty, opts.target_radius, BLUE))
        for disc in opts.distractors:
            self._paint_disc(img, disc)
        for box in opts.occluders:
            self._paint_box(img, box)
        if opts.gain != 1.0 or opts.gradient != 0.0:
            field_ = opts.gain * (1.0 + opts.gradient * self._ramp)
            img *= field_[None, :, None]
        if opts.blur_sigma > 0.0:
            img = cv2.GaussianBlur(img, (0, 0), opts.blur_sigma)
        if opts.noise_sigma > 0.0:
            rng = np.random.default_rng(seed)
            noise = rng.standard_normal(img.shape, dtype=np.float32)
            img += np.float32(opts.noise_sigma) * noise
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)


#: Grey levels of a calibration chessboard's dark and light squares (its margin is light).
BOARD_DARK = 30.0
BOARD_LIGHT = 225.0


@dataclass(frozen=True)
class Chessboard:
    """A planar calibration chessboard.

    Parameters
    ----------
    cols, rows
        Inner corners along the board's x and y axes, integers in [3, 40] (OpenCV's pattern size
        ``(cols, rows)``); the board has ``(cols + 1) x (rows + 1)`` squares and a light margin
        one square wide.  Unequal counts (one odd, one even) make the corner order unambiguous
        up to a half turn.
    square
        Side of a square, metres, in (0, 1).
    """

    cols: int = 9
    rows: int = 6
    square: float = 0.15

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or not 3 <= int(value) <= 40:
                raise ParameterError(f"board.{name}", f"expected an integer in [3, 40], "
                                     f"got {value!r}")
        if not (isinstance(self.square, int | float) and math.isfinite(self.square)
                and 0.0 < self.square < 1.0):
            raise ParameterError("board.square", f"got {self.square!r}, expected a number in "
                                 "(0, 1) m")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)``: the pattern size OpenCV's chessboard functions take."""
        return int(self.cols), int(self.rows)

    def object_points(self) -> np.ndarray:
        """Inner corners in board coordinates, ``(cols * rows, 3)`` metres, ``z = 0``.

        Corner ``(i, j)`` is at ``(i * square, j * square, 0)``; the rows are stacked (``j``
        outer, ``i`` inner), the order of OpenCV's detected corners.
        """
        i, j = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.column_stack([i.ravel() * self.square, j.ravel() * self.square,
                                np.zeros(self.cols * self.rows)])

    def outline(self, origin: Sequence[float]) -> np.ndarray:
        """World corners ``(4, 2)`` of the squared area (margin excluded) for ``origin``."""
        x0, y0 = (float(v) for v in origin)
        lo, w, h = -self.square, self.cols * self.square, self.rows * self.square
        return np.array([[x0 + lo, y0 + lo], [x0 + w, y0 + lo], [x0 + w, y0 + h],
                         [x0 + lo, y0 + h]])


def _soft_parity(u: np.ndarray, pixel: np.ndarray) -> np.ndarray:
    """+-1 square parity along one axis (``u`` in squares) with a one-pixel linear edge ramp."""
    n = np.rint(u)
    sign = 1.0 - 2.0 * np.mod(n, 2.0)  # (-1)^n
    return sign * np.clip((u - n) / pixel, -0.5, 0.5) * 2.0


def _soft_box(u: np.ndarray, v: np.ndarray, pixel: np.ndarray, lo: float, hi_u: float,
              hi_v: float) -> np.ndarray:
    cu = np.clip(0.5 + np.minimum(u - lo, hi_u - u) / pixel, 0.0, 1.0)
    cv = np.clip(0.5 + np.minimum(v - lo, hi_v - v) / pixel, 0.0, 1.0)
    return cu * cv


def render_chessboard(camera: CameraModel, board: Chessboard, origin: Sequence[float],
                      noise_sigma: float = 2.0, seed: int | None = 0) -> np.ndarray:
    """Render a chessboard lying on the plane ``Z = 0`` as seen by ``camera``.

    The board's axes are the world ``x`` and ``y`` axes and its first inner corner is at
    ``origin`` (world metres); it is drawn like the scene of :class:`Renderer`: each pixel is
    evaluated at the plane point its centre sees (distortion included), with a one-pixel linear
    ramp at every edge, then Gaussian noise and 8-bit rounding.  Outside the board and its margin
    is the wall.

    Parameters
    ----------
    camera
        Camera model (intrinsics, distortion and pose).
    board
        The :class:`Chessboard`.
    origin
        World position ``(x, y)`` of the board's corner ``(0, 0)``, metres.
    noise_sigma
        Sensor noise, grey levels, in [0, 50].
    seed
        Seed of the noise.

    Returns
    -------
    numpy.ndarray
        BGR ``uint8`` frame ``(height, width, 3)`` (grey: the three channels are equal).
    """
    if not (isinstance(noise_sigma, int | float) and 0.0 <= noise_sigma <= 50.0):
        raise ParameterError("noise_sigma", f"got {noise_sigma!r}, expected a number in [0, 50]")
    x0, y0 = (float(v) for v in origin)
    if not (math.isfinite(x0) and math.isfinite(y0)):
        raise ParameterError("origin", f"expected a finite (x, y) in metres, got {origin!r}")
    X, Y, size = camera.pixel_world_maps()
    return shade_chessboard(X, Y, size, board, (x0, y0), noise_sigma, seed)


def shade_chessboard(X: np.ndarray, Y: np.ndarray, size: np.ndarray, board: Chessboard,
                     origin: Sequence[float], noise_sigma: float = 2.0,
                     seed: int | None = 0) -> np.ndarray:
    """The chessboard frame from the plane point seen at each pixel centre.

    ``X, Y`` are the board-plane coordinates (metres, the board's axes) seen at each pixel and
    ``size`` the side of the pixel's footprint there (``(height, width)`` arrays, as
    :meth:`~castopt.vision.camera.CameraModel.pixel_world_maps` returns them); a pixel whose ray
    misses the plane should see a point far outside the board.  Shading as in
    :func:`render_chessboard` (which calls this), BGR ``uint8`` out.
    """
    x0, y0 = (float(v) for v in origin)
    u, v, pixel = (X - x0) / board.square, (Y - y0) / board.square, size / board.square
    # parity of the nearest square (outside the board: of the outer square, so that the board's
    # outline is one edge, drawn by on_board, and not a grid line as well)
    inside_u = np.clip(u, -0.5, board.cols - 0.5)
    inside_v = np.clip(v, -0.5, board.rows - 0.5)
    checker = _soft_parity(inside_u, pixel) * _soft_parity(inside_v, pixel)  # +1 dark, -1 light
    squares = 0.5 * (BOARD_DARK + BOARD_LIGHT) + 0.5 * (BOARD_DARK - BOARD_LIGHT) * checker
    on_board = _soft_box(u, v, pixel, -1.0, board.cols, board.rows)
    on_margin = _soft_box(u, v, pixel, -2.0, board.cols + 1.0, board.rows + 1.0)
    wall = float(np.mean(WALL))
    img = wall + on_margin * (BOARD_LIGHT - wall) + on_board * (squares - BOARD_LIGHT)
    if noise_sigma > 0.0:
        img = img + noise_sigma * np.random.default_rng(seed).standard_normal(img.shape)
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def random_targets(n: int, seed: int = 0, margin: float = 0.0) -> np.ndarray:
    """``n`` uniformly random target positions in the workspace (``margin`` metres inside it)."""
    if n < 1:
        raise ParameterError("n", f"expected a positive number of targets, got {n!r}")
    rng = np.random.default_rng(seed)
    (x0, x1), (y0, y1) = WORKSPACE
    return np.column_stack([rng.uniform(x0 + margin, x1 - margin, n),
                            rng.uniform(y0 + margin, y1 - margin, n)])
