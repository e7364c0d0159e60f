"""Multilinear interpolation on a rectilinear grid with a validity mask (numba kernels).

The lookup tables of :mod:`castopt.lut` store one row of values per grid point (flat C order over
the axes). A query locates its cell, takes the ``2**d`` corners with non-zero weight and blends the
rows of the *valid* corners (points whose solve succeeded); failed corners are excluded and the
remaining weights renormalised. The kernels run in the online loop: no allocation in the hot path
(the caller passes the work arrays), plain float arrays in and out.

Return codes of :func:`interp_point`:

``INSIDE_ALL_VALID`` (0)
    every corner with non-zero weight is valid;
``INSIDE_SOME_EXCLUDED`` (1)
    at least one weighted corner was invalid and excluded (weights renormalised);
``INSIDE_NO_VALID`` (2)
    no weighted corner is valid (``out`` is filled with NaN);
``OUTSIDE`` (3)
    the query lies outside the grid along some axis (``out`` is filled with NaN; the offending
    axis is written to ``work_index[0]``).
"""

from __future__ import annotations

import numpy as np

from castopt.core.jit import jit

INSIDE_ALL_VALID = 0
INSIDE_SOME_EXCLUDED = 1
INSIDE_NO_VALID = 2
OUTSIDE = 3


@jit
def locate(axis: np.ndarray, q: float) -> tuple[int, float]:
    """Cell index ``i`` and fraction ``f`` with ``q = (1 - f) axis[i] + f axis[i + 1]``.

    ``axis`` is strictly increasing. A one-point axis gives ``(0, 0.0)``. The caller checks that
    ``axis[0] <= q <= axis[-1]``.
    """
    n = axis.shape[0]
    if n == 1:
        return 0, 0.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if axis[mid] <= q:
            lo = mid
        else:
            hi = mid
    f = (q - axis[lo]) / (axis[lo + 1] - axis[lo])
    if f < 0.0:
        f = 0.0
    elif f > 1.0:
        f = 1.0
    return lo, f


@jit
def interp_point(
    axes: np.ndarray,
    offsets: np.ndarray,
    sizes: np.ndarray,
    values: np.ndarray,
    valid: np.ndarray,
    q: np.ndarray,
    out: np.ndarray,
    work_index: np.ndarray,
    work_frac: np.ndarray,
) -> int:
    """Interpolate one query.

    Parameters
    ----------
    axes
        Every axis' values concatenated, ``(sum(sizes),)``.
    offsets, sizes
        Start of each axis in ``axes`` and its length, ``(d,)`` int64.
    values
        Rows per grid point in flat C order, ``(prod(sizes), m)``.
    valid
        ``(prod(sizes),)`` bool: True where the point may be used.
    q
        The query, ``(d,)``.
    out
        Result row, ``(m,)`` (written).
    work_index, work_frac
        Work arrays ``(d,)`` int64 and float64.

    Returns
    -------
    int
        One of the codes in the module docstring.
    """
    d = sizes.shape[0]
    m = out.shape[0]
    for k in range(d):
        a = axes[offsets[k]:offsets[k] + sizes[k]]
        if not (q[k] >= a[0] and q[k] <= a[sizes[k] - 1]):
            work_index[0] = k
            for j in range(m):
                out[j] = np.nan
            return OUTSIDE
        i, f = locate(a, q[k])
        work_index[k] = i
        work_frac[k] = f
    for j in range(m):
        out[j] = 0.0
    total = 0.0
    excluded = 0
    for corner in range(1 << d):
        w = 1.0
        flat = 0
        for k in range(d):
            bit = (corner >> (d - 1 - k)) & 1
            wk = work_frac[k] if bit == 1 else 1.0 - work_frac[k]
            w *= wk
            flat = flat * sizes[k] + work_index[k] + bit
        if w == 0.0:
            continue
        if not valid[flat]:
            excluded += 1
            continue
        total += w
        for j in range(m):
            out[j] += w * values[flat, j]
    if total == 0.0:
        for j in range(m):
            out[j] = np.nan
        return INSIDE_NO_VALID
    for j in range(m):
        out[j] /= total
    return INSIDE_SOME_EXCLUDED if excluded > 0 else INSIDE_ALL_VALID


@jit
def interp_many(
    axes: np.ndarray,
    offsets: np.ndarray,
    sizes: np.ndarray,
    values: np.ndarray,
    valid: np.ndarray,
    queries: np.ndarray,
    out: np.ndarray,
    codes: np.ndarray,
) -> None:
    """:func:`interp_point` for every row of ``queries`` ``(n, d)``.

    ``out`` ``(n, m)`` and ``codes`` ``(n,)`` are written.
    """
    d = sizes.shape[0]
    work_index = np.zeros(d, dtype=np.int64)
    work_frac = np.zeros(d, dtype=np.float64)
    for r in range(queries.shape[0]):
        codes[r] = interp_point(axes, offsets, sizes, values, valid, queries[r], out[r],
                                work_index, work_frac)
