"""The DAVIDE end-effector after the throw as a plant: Eq. 12 with model error, wind, saturation.

The end-effector (state ``x = (p, v)``, world frame of :mod:`castopt.models.davide`: ``z`` up) is
pulled by three cables towards the attachment points ``a_i`` with tensions ``u_i``, under gravity
and a constant disturbance force ``F`` (a horizontal wind the controller does not know)::

    m p'' = -sum_i u_i (p - a_i) / |p - a_i| - m g e_z + F.

The plant clips every commanded tension to ``[0, u_max]`` (actuator saturation; a NaN command
leaves the cable slack, ``+inf`` pulls at ``u_max``) and holds it over the control period, which
it integrates with ``substeps`` fixed RK4 steps (one control period of 1 ms is one step by
default).  Without wind the arithmetic is that of :func:`castopt.core.davide.rk4_piecewise`,
operation for operation.

The *true* parameters the plant runs on are packed in one float array (``params``, built and
validated by :func:`plant_params` from the nominal ones and the errors drawn by the caller):

====================  ===========================================================
``params[0:9]``       attachment points, row-major ``(3, 3)`` (one point per row)
``params[9]``         mass ``m`` [kg]
``params[10]``        gravity ``g`` [m/s^2]
``params[11]``        ``u_max`` [N]
``params[12:15]``     disturbance force ``F`` [N] (wind: ``F_z = 0``)
====================  ===========================================================

For constant (clipped) tensions the cable forces are conservative, so
``E = m |v|^2 / 2 + m g z + sum_i u_i |p - a_i| - F . p`` is constant along the exact flight
(:func:`first_integral`): a check of the integration with wind and tensions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from castopt.core.jit import jit
from castopt.errors import ParameterError

PARAM_SIZE = 15
ATTACH, MASS, GRAVITY, U_MAX, FORCE = slice(0, 9), 9, 10, 11, slice(12, 15)
#: Largest relative model error accepted (four times the +-5 % of the Monte Carlo).
MAX_MODEL_ERROR = 0.2
#: Largest control period / integration step [s].
MAX_DT = 0.1


# ---------------------------------------------------------------------- kernels
@jit
def clip_tensions(u: np.ndarray, u_max: float, out: np.ndarray) -> None:
    """``out = clip(u, 0, u_max)`` with NaN -> 0 (a slack cable)."""
    for i in range(3):
        v = u[i]
        if not v > 0.0:  # also NaN
            v = 0.0
        elif v > u_max:
            v = u_max
        out[i] = v


@jit
def plant_rhs(x: np.ndarray, u: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """``out = xdot`` for state ``x``, (already clipped) tensions ``u`` and packed ``params``."""
    m = params[9]
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    ax = 0.0
    ay = 0.0
    az = 0.0
    for i in range(3):
        dx = x[0] - params[3 * i]
        dy = x[1] - params[3 * i + 1]
        dz = x[2] - params[3 * i + 2]
        inv = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
        ax -= u[i] * dx * inv
        ay -= u[i] * dy * inv
        az -= u[i] * dz * inv
    out[3] = (ax + params[12]) / m
    out[4] = (ay + params[13]) / m
    out[5] = (az + params[14]) / m - params[10]


@jit
def plant_advance(x: np.ndarray, u: np.ndarray, dt: float, params: np.ndarray,
                  substeps: int, out: np.ndarray) -> None:
    """``out`` = the state ``dt`` after ``x`` with the command ``u`` held (clipped) over it,
    by ``substeps`` RK4 steps (``out`` may be ``x``)."""
    uc = np.empty(3)
    clip_tensions(u, params[11], uc)
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    tmp = np.empty(6)
    y = x.copy()
    h = dt / substeps
    for _ in range(substeps):
        plant_rhs(y, uc, params, k1)
        for j in range(6):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        plant_rhs(tmp, uc, params, k2)
        for j in range(6):
            tmp[j] = y[j] + 0.5 * h * k2[j]
        plant_rhs(tmp, uc, params, k3)
        for j in range(6):
            tmp[j] = y[j] + h * k3[j]
        plant_rhs(tmp, uc, params, k4)
        for j in range(6):
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for j in range(6):
        out[j] = y[j]


@jit
def plant_run(x0: np.ndarray, controls: np.ndarray, dt: float, params: np.ndarray,
              substeps: int) -> np.ndarray:
    """States ``(n + 1, 6)`` under the commands ``controls[k]`` (``(n, 3)``), each held (clipped)
    over one period ``dt``."""
    n = controls.shape[0]
    out = np.empty((n + 1, 6))
    out[0] = x0
    for k in range(n):
        plant_advance(out[k], controls[k], dt, params, substeps, out[k + 1])
    return out


@jit
def plant_run_batch(x0: np.ndarray, controls: np.ndarray, dt: float, params: np.ndarray,
                    substeps: int) -> np.ndarray:
    """Independent trials: ``x0`` ``(b, 6)``, ``controls`` ``(b, n, 3)``, ``params``
    ``(b, PARAM_SIZE)`` -> states ``(b, n + 1, 6)``."""
    b = x0.shape[0]
    n = controls.shape[1]
    out = np.empty((b, n + 1, 6))
    for i in range(b):
        out[i] = plant_run(x0[i], controls[i], dt, params[i], substeps)
    return out


# ---------------------------------------------------------------------- parameters
def _finite(name: str, value: object, expected: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"got {value!r}, expected {expected}") from None
    if not math.isfinite(v):
        raise ParameterError(name, f"got {value!r}, expected {expected}")
    return v


def _array(name: str, value: object, shape: tuple[int, ...], expected: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, f"got {value!r}, expected {expected}") from None
    if arr.shape != shape:
        raise ParameterError(name, f"got shape {arr.shape}, expected {expected}")
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        at = tuple(int(i) for i in bad[0])
        raise ParameterError(name, f"entry {list(at)} is {arr[at]!r}, expected {expected}")
    return arr


def attachment_scale(attach: np.ndarray) -> float:
    """The length the attachment-point errors are relative to: the RMS distance of the points
    from their centroid (``2 b / sqrt 3``, the circumradius, for DAVIDE's triangle)."""
    a = np.asarray(attach, dtype=float).reshape(3, 3)
    return float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1))))


def plant_params(attach: np.ndarray, m: float, g: float, u_max: float, *,
                 mass_error: float = 0.0, attach_error: np.ndarray | None = None,
                 wind: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """Pack the true plant parameters from the nominal ones and the model errors.

    Parameters
    ----------
    attach
        Nominal attachment points ``(3, 3)``, one per row (e.g.
        ``castopt.models.davide.attachment_points(alpha0, b)`` stacked), distinct.
    m, g, u_max
        Nominal mass [kg] (> 0), gravity [m/s^2] (>= 0), largest tension [N] (> 0).
    mass_error
        Relative mass error: the plant's mass is ``m (1 + mass_error)``; in
        ``[-MAX_MODEL_ERROR, MAX_MODEL_ERROR]``.
    attach_error
        ``(3, 3)`` relative displacements: point ``i`` of the plant is
        ``attach[i] + attach_error[i] * s`` with ``s`` = :func:`attachment_scale`; each entry in
        ``[-MAX_MODEL_ERROR, MAX_MODEL_ERROR]``.  ``None``: none.
    wind
        Constant horizontal disturbance force ``(F_x, F_y)`` [N], ``|F| <= u_max``.

    Returns
    -------
    numpy.ndarray
        ``(PARAM_SIZE,)`` float array (layout in the module docstring).

    Raises
    ------
    ParameterError
        Naming the field and its range.
    """
    a = _array("attach", attach, (3, 3), "a finite (3, 3) array of attachment points [m]")
    m = _finite("m", m, "a finite mass > 0 kg")
    if m <= 0.0:
        raise ParameterError("m", f"got {m!r}, expected a finite mass > 0 kg")
    g = _finite("g", g, "a finite gravity >= 0 m/s^2")
    if g < 0.0:
        raise ParameterError("g", f"got {g!r}, expected a finite gravity >= 0 m/s^2")
    u_max = _finite("u_max", u_max, "a finite tension > 0 N")
    if u_max <= 0.0:
        raise ParameterError("u_max", f"got {u_max!r}, expected a finite tension > 0 N")
    scale = attachment_scale(a)
    gaps = [np.linalg.norm(a[i] - a[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    if min(gaps) <= 1e-9 * max(scale, 1.0):
        raise ParameterError("attach", "two attachment points coincide")
    lim = MAX_MODEL_ERROR
    mass_error = _finite("mass_error", mass_error, f"a relative error in [-{lim}, {lim}]")
    if abs(mass_error) > lim:
        raise ParameterError("mass_error", f"got {mass_error!r}, expected a relative error in "
                             f"[-{lim}, {lim}]")
    if attach_error is None:
        err = np.zeros((3, 3))
    else:
        err = _array("attach_error", attach_error, (3, 3),
                     f"a (3, 3) array of relative errors in [-{lim}, {lim}]")
        worst = np.unravel_index(int(np.argmax(np.abs(err))), err.shape)
        if abs(err[worst]) > lim:
            raise ParameterError("attach_error", f"entry {[int(i) for i in worst]} is "
                                 f"{err[worst]!r}, expected relative errors in [-{lim}, {lim}]")
    w = _array("wind", wind, (2,), "a finite horizontal force (F_x, F_y) [N]")
    if float(np.hypot(*w)) > u_max:
        raise ParameterError("wind", f"|F| = {float(np.hypot(*w)):.3g} N, expected at most "
                             f"u_max = {u_max:g} N")
    out = np.empty(PARAM_SIZE)
    out[ATTACH] = (a + err * scale).reshape(-1)
    out[MASS] = m * (1.0 + mass_error)
    out[GRAVITY] = g
    out[U_MAX] = u_max
    out[FORCE] = (w[0], w[1], 0.0)
    return out


def check_params(params: np.ndarray) -> np.ndarray:
    """A packed parameter array, validated (shape, finite, ``m > 0``, ``g >= 0``,
    ``u_max > 0``)."""
    p = _array("params", params, (PARAM_SIZE,), f"a finite ({PARAM_SIZE},) array from "
               "plant_params")
    for i, name, ok, expected in ((MASS, "mass", p[MASS] > 0, "> 0 kg"),
                                  (GRAVITY, "gravity", p[GRAVITY] >= 0, ">= 0 m/s^2"),
                                  (U_MAX, "u_max", p[U_MAX] > 0, "> 0 N")):
        if not ok:
            raise ParameterError(f"params[{i}]", f"{name} is {p[i]!r}, expected {expected}")
    return p


def _check_dt(dt: float, substeps: int) -> tuple[float, int]:
    dt = _finite("dt", dt, f"a period in (0, {MAX_DT}] s")
    if not 0.0 < dt <= MAX_DT:
        raise ParameterError("dt", f"got {dt!r}, expected a period in (0, {MAX_DT}] s")
    if not (isinstance(substeps, int | np.integer) and 1 <= int(substeps) <= 1000):
        raise ParameterError("substeps", f"got {substeps!r}, expected an integer in [1, 1000]")
    return dt, int(substeps)


# ---------------------------------------------------------------------- checked entry points
def step(state: np.ndarray, u: np.ndarray, dt: float, params: np.ndarray,
         substeps: int = 1) -> np.ndarray:
    """The state ``dt`` later under the command ``u`` (clipped to ``[0, u_max]``).

    The checked form of :func:`plant_advance`: a non-finite state or command, or bad ``params``,
    is a :class:`~castopt.errors.ParameterError` (the kernel itself would clip a NaN command to
    a slack cable).

    Parameters
    ----------
    state
        ``(6,)`` position and velocity.
    u
        ``(3,)`` commanded tensions [N].
    dt
        Control period [s], in ``(0, MAX_DT]``.
    params
        From :func:`plant_params`.
    substeps
        RK4 steps per period, in [1, 1000].
    """
    x = _array("state", state, (6,), "a finite state (x, y, z, vx, vy, vz)")
    uu = _array("u", u, (3,), "three finite tensions [N]")
    p = check_params(params)
    dt, substeps = _check_dt(dt, substeps)
    out = np.empty(6)
    plant_advance(x, uu, dt, p, substeps, out)
    return out


def simulate(x0: np.ndarray, controls: np.ndarray, dt: float, params: np.ndarray,
             substeps: int = 1) -> np.ndarray:
    """States ``(n + 1, 6)`` under ``controls`` ``(n, 3)``, one per period ``dt`` (checked
    :func:`plant_run`)."""
    x = _array("x0", x0, (6,), "a finite state (x, y, z, vx, vy, vz)")
    c = np.asarray(controls, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ParameterError("controls", f"got shape {c.shape}, expected (n, 3) tensions [N]")
    c = _array("controls", c, c.shape, "finite tensions [N]")
    p = check_params(params)
    dt, substeps = _check_dt(dt, substeps)
    return plant_run(x, np.ascontiguousarray(c), dt, p, substeps)


def first_integral(states: np.ndarray, u: np.ndarray, params: np.ndarray) -> np.ndarray:
    """``E = m |v|^2 / 2 + m g z + sum_i u_i |p - a_i| - F . p`` of states ``(n, 6)`` under the
    constant command ``u`` (clipped as the plant clips it): constant along the exact flight."""
    p = check_params(params)
    x = np.atleast_2d(np.asarray(states, dtype=float))
    uc = np.empty(3)
    clip_tensions(np.asarray(u, dtype=float).reshape(3), p[U_MAX], uc)
    a = p[ATTACH].reshape(3, 3)
    pos, vel = x[:, :3], x[:, 3:]
    dist = np.linalg.norm(pos[:, None, :] - a[None, :, :], axis=2)
    return (0.5 * p[MASS] * np.sum(vel ** 2, axis=1) + p[MASS] * p[GRAVITY] * pos[:, 2]
            + dist @ uc - pos @ p[FORCE])
