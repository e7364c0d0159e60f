"""Compiled closed form of the one-cable minimum-time problem (paper Sec. III-A, Problem 2).

The one implementation of the chain of crossing speeds (KKT conditions propagated backwards from
the terminal multiplier, one monotone scalar equation per number of crossings, solved by Brent's
method; derivation in ``docs/one-cable.md``), in numba. :func:`solve_batch` solves many starts
in one compiled loop; :func:`solve_pieces` gives one start's arcs, which
:func:`castopt.analytic.one_cable.solve_time_optimal` time-stamps into a trajectory, and
:func:`optimal_chain` the crossing speeds and price used by
:func:`castopt.analytic.one_cable.switching_curves`. Brent's method is a transcription of SciPy's
``brentq`` (``scipy/optimize/Zeros/brentq.c``: same iterates, same tolerances).

Status codes (``STATUS_*``): ``0`` solved; ``1`` infeasible instance (``xt = 0`` or the start
``(0, 0)``); ``2`` a non-finite input; ``3`` no bracket for the scalar equation; ``4`` Brent's
method did not converge; ``5`` no admissible number of crossings. ``tf`` is NaN unless the status
is ``0``.
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.jit import jit

STATUS_OK = 0
STATUS_INFEASIBLE = 1
STATUS_NOT_FINITE = 2
STATUS_NO_BRACKET = 3
STATUS_NO_CONVERGENCE = 4
STATUS_NO_CHAIN = 5
STATUS_TEXT = {STATUS_OK: "solved", STATUS_INFEASIBLE: "infeasible",
               STATUS_NOT_FINITE: "not_finite", STATUS_NO_BRACKET: "no_bracket",
               STATUS_NO_CONVERGENCE: "no_convergence", STATUS_NO_CHAIN: "no_chain"}

#: Arcs shorter than this fraction of ``tf`` are dropped (they only arise on branch boundaries).
ZERO_ARC = 1e-12
#: Relative distance below which a state counts as on the braking curve: the least time jumps
#: there (just beyond it the target is overshot), and rounding must not decide the branch.
ROUNDING = 1e-12
#: Largest number of crossings of x = 0 examined (about log3 of the ratio of crossing speeds to
#: the braking speed: a few hundred at the ends of the float range).
MAX_CROSSINGS = 2000
_BRENT_XTOL = 1e-300
_BRENT_RTOL = 8.9e-16
_BRENT_MAXITER = 400


@jit(error_model="numpy")
def _step_cost(c: float, c2: float) -> float:
    if c >= c2:
        hi, lo = c, c2
    else:
        hi, lo = c2, c
    return hi + 0.5 * lo + hi * hi / (2.0 * lo)


@jit(error_model="numpy")
def _first_cost(c: float, w0: float, cv: float) -> float:
    if c <= cv:
        return w0 + 0.5 * c + cv * cv / (2.0 * c)
    return (c * c - cv * cv) / (2.0 * w0) + w0 + c


@jit(error_model="numpy")
def _first_exit(q: float, w0: float, cv: float) -> float:
    if q < 0.0:
        c = cv / math.sqrt(1.0 - 2.0 * q)
        return max(c, -w0)
    if w0 <= 0.0 or q <= 1.0 + cv / w0:
        return cv
    return w0 * (q - 1.0)


@jit(error_model="numpy")
def _shoot(pn: float, n: int, V: float, cs: np.ndarray) -> tuple[float, bool]:
    """Crossing speeds into ``cs[:n]``; ``(price at node 1, ok)`` (not ok: a division by a zero
    speed, where the Python version raises ZeroDivisionError)."""
    c = V if pn >= 0.0 else V / math.sqrt(1.0 - 2.0 * pn)
    p = pn
    cs[n - 1] = c
    for k in range(n - 1, 0, -1):
        if p > 0.0:
            if c == 0.0:
                return p, False
            c0 = c * math.sqrt(1.0 + 2.0 * p)
            p = 1.0 + c0 / c
            c = c0
        elif p >= -2.0:
            p = 2.0 + p
        else:
            r = -p - 1.0
            c = c / r
            p = 0.5 * (1.0 - r * r)
        cs[k - 1] = c
    return p, True


@jit(error_model="numpy")
def _residual(pn: float, n: int, w0: float, cv: float, V: float, cs: np.ndarray) -> float:
    p1, ok = _shoot(pn, n, V, cs)
    if not ok:
        return -math.inf if pn < 0.0 else math.inf
    c1 = cs[0]
    if not c1 > 0.0:
        return -math.inf
    if not math.isfinite(c1):
        return math.inf
    if math.isfinite(p1):
        g = _first_exit(-p1, w0, cv)
    elif p1 < 0.0:
        g = math.inf if w0 > 0.0 else cv
    else:
        g = max(-w0, 0.0)
    if not g > 0.0:
        return math.inf
    return math.log(c1) - math.log(g)


@jit(error_model="numpy")
def _brentq(n: int, w0: float, cv: float, V: float, cs: np.ndarray, xa: float,
            xb: float) -> tuple[float, bool]:
    """SciPy's ``brentq`` (``scipy/optimize/Zeros/brentq.c``) on :func:`_residual`."""
    xtol, rtol = _BRENT_XTOL, _BRENT_RTOL
    xpre, xcur = xa, xb
    xblk, fblk, spre, scur = 0.0, 0.0, 0.0, 0.0
    fpre = _residual(xpre, n, w0, cv, V, cs)
    fcur = _residual(xcur, n, w0, cv, V, cs)
    if fpre == 0.0:
        return xpre, True
    if fcur == 0.0:
        return xcur, True
    if (fpre < 0.0) == (fcur < 0.0):
        return 0.0, False
    for _ in range(_BRENT_MAXITER):
        if fpre != 0.0 and fcur != 0.0 and ((fpre < 0.0) != (fcur < 0.0)):
            xblk = xpre
            fblk = fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur, True
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre = scur
                scur = stry
            else:
                spre = sbis
                scur = sbis
        else:
            spre = sbis
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0.0 else -delta
        fcur = _residual(xcur, n, w0, cv, V, cs)
    return xcur, False


@jit(error_model="numpy")
def _solve_chain(n: int, w0: float, cv: float, V: float,
                 cs: np.ndarray) -> tuple[float, float, int]:
    """Least time (scaled) with exactly ``n >= 1`` crossings, speeds in ``cs[:n]``.

    Returns ``(cost, price at node 1, code)``: code ``0`` solved, ``-1`` not admissible (one
    crossing with an inward speed above the braking speed), else a ``STATUS_*`` failure.
    """
    if n == 1 and -w0 > V:
        return math.inf, math.nan, -1
    lo, hi = -1.0, 1.0
    r_lo = _residual(lo, n, w0, cv, V, cs)
    r_hi = _residual(hi, n, w0, cv, V, cs)
    for _ in range(1100):
        if r_lo <= 0.0:
            break
        hi, r_hi = lo, r_lo
        lo *= 2.0
        r_lo = _residual(lo, n, w0, cv, V, cs)
    for _ in range(1100):
        if r_hi >= 0.0:
            break
        lo, r_lo = hi, r_hi
        hi *= 2.0
        r_hi = _residual(hi, n, w0, cv, V, cs)
    if r_lo > 0.0 or r_hi < 0.0:
        return math.nan, math.nan, STATUS_NO_BRACKET
    for _ in range(2200):
        if math.isfinite(r_lo) and math.isfinite(r_hi):
            break
        mid = 0.5 * (lo + hi)
        r_mid = _residual(mid, n, w0, cv, V, cs)
        if r_mid == 0.0:
            lo = hi = mid
            r_lo = r_hi = 0.0
        elif r_mid < 0.0:
            lo, r_lo = mid, r_mid
        else:
            hi, r_hi = mid, r_mid
    if r_lo == 0.0:
        pn = lo
    elif r_hi == 0.0:
        pn = hi
    else:
        pn, converged = _brentq(n, w0, cv, V, cs, lo, hi)
        if not converged:
            return math.nan, math.nan, STATUS_NO_CONVERGENCE
    p1, _ = _shoot(pn, n, V, cs)
    c1 = _first_exit(-p1, w0, cv)
    cs[0] = c1
    cost = _first_cost(c1, w0, cv)
    for k in range(1, n):
        cost += _step_cost(cs[k - 1], cs[k])
    cost += _final_cost(cs[n - 1], V)
    return cost, p1, 0


@jit(error_model="numpy")
def _final_cost(c: float, V: float) -> float:
    return V * V / (2.0 * c) + 0.5 * c


@jit(error_model="numpy")
def optimal_chain(side: int, y0: float, w0: float, V: float, cs: np.ndarray,
                  best_cs: np.ndarray) -> tuple[int, float, float, int]:
    """Best crossing speeds over every admissible number of crossings (target on side +1).

    Scaled units (``a = 1``): ``y0 >= 0`` the distance from ``x = 0``, ``w0`` the velocity away
    from it, ``V = sqrt(2 xt / a)`` the braking speed. The speeds go into ``best_cs[:n]``
    (``cs`` is a work array; both of ``MAX_CROSSINGS + 1`` floats).

    Returns
    -------
    n, cost, price, status
        The number of crossings (``0``: the direct approach, no crossing), the least time, the
        price ``dJ/dc_1`` at the first crossing (for the direct approach: ``dJ/dw0`` of a start
        at the origin) and a ``STATUS_*`` code (``n = -1`` and NaN unless ``STATUS_OK``).
    """
    cv = math.sqrt(w0 * w0 + 2.0 * y0)
    if V < cv <= V * (1.0 + ROUNDING):
        cv = V  # on the braking curve (or the inward line v = V) up to rounding
    if V < -w0 <= V * (1.0 + ROUNDING):
        w0 = -V
        cv = max(cv, V)
    best_n, best_cost, best_p1 = -1, math.inf, math.nan
    if side > 0:
        # (a start at rest on the target is decided by the caller, in its own units: here
        # y0 == V**2 / 2 may hold by rounding for a start an ulp away, which must go round)
        if w0 > 0.0 and cv <= V:
            best_n, best_cost = 0, (V * V - cv * cv) / (2.0 * w0) + w0
            best_p1 = 0.5 * (1.0 - V * V / (cv * cv))
        n_min = 2
    else:
        n_min = 1
    # far from the target each swing changes the crossing speed about threefold: start the
    # search there; the least time over n (same parity) has a single minimum, so two worse
    # values in a row end the search each way (checked against 40 further n in the tests)
    n_est = int(abs(math.log(cv / V)) / math.log(3.0))
    n0 = max(n_min, n_min + 2 * ((n_est - n_min) // 2))
    for direction in (2, -2):
        n = n0 if direction > 0 else n0 - 2
        worse = 0
        while n_min <= n <= MAX_CROSSINGS:
            cost, p1, code = _solve_chain(n, w0, cv, V, cs)
            if code > 0:
                return -1, math.nan, math.nan, code
            if code == 0:
                if best_n < 0 or cost < best_cost * (1.0 - 1e-12):
                    best_n, best_cost, best_p1, worse = n, cost, p1, 0
                    best_cs[:n] = cs[:n]
                else:
                    worse += 1
                    if worse >= 2:
                        break
            n += direction
    if best_n < 0:
        return -1, math.nan, math.nan, STATUS_NO_CHAIN
    return best_n, best_cost, best_p1, STATUS_OK


@jit(error_model="numpy")
def _piece(on: int, s: int, d: float, pieces: np.ndarray, k: int) -> int:
    pieces[k, 0] = on
    pieces[k, 1] = s
    pieces[k, 2] = d
    return k + 1


@jit(error_model="numpy")
def chain_pieces(side: int, y0: float, w0: float, V: float, cs: np.ndarray, n: int,
                 pieces: np.ndarray) -> int:
    """Arcs ``(on, side, duration)`` of a chain of ``n`` crossing speeds ``cs[:n]`` into
    ``pieces[:k]``; returns ``k``.

    Scaled units as :func:`optimal_chain` (durations are seconds: the scaling leaves times
    unchanged); ``on`` is ``1`` for full tension, ``side`` the side of the mirrored instance
    (target on side ``+1``). Pieces may be empty and consecutive ones equal (see
    :func:`arcs_time`).
    """
    cv = math.sqrt(w0 * w0 + 2.0 * y0)
    k = 0
    if n == 0:
        if cv < V or w0 > 0.0:
            k = _piece(0, 1, (V * V - cv * cv) / (2.0 * w0) if w0 > 0.0 else 0.0, pieces, k)
            k = _piece(1, 1, w0, pieces, k)
        return k
    c1 = cs[0]
    if c1 <= cv:
        k = _piece(1, side, w0 + c1, pieces, k)
        k = _piece(0, side, (cv * cv - c1 * c1) / (2.0 * c1), pieces, k)
    else:
        k = _piece(0, side, (c1 * c1 - cv * cv) / (2.0 * w0), pieces, k)
        k = _piece(1, side, w0 + c1, pieces, k)
    s = -side
    for i in range(n - 1):
        c, c2 = cs[i], cs[i + 1]
        if c2 <= c:
            k = _piece(1, s, c + c2, pieces, k)
            k = _piece(0, s, (c * c - c2 * c2) / (2.0 * c2), pieces, k)
        else:
            k = _piece(0, s, (c2 * c2 - c * c) / (2.0 * c), pieces, k)
            k = _piece(1, s, c + c2, pieces, k)
        s = -s
    cn = cs[n - 1]
    k = _piece(0, 1, (V * V - cn * cn) / (2.0 * cn), pieces, k)
    k = _piece(1, 1, cn, pieces, k)
    return k


@jit(error_model="numpy")
def arcs_time(pieces: np.ndarray, k: int) -> tuple[float, int]:
    """``(tf, number of arcs)`` of ``pieces[:k]``: pieces not longer than ``ZERO_ARC`` of the
    total dropped, consecutive equal ``(on, side)`` merged."""
    total = 0.0
    for i in range(k):
        total += pieces[i, 2]
    t, cur, arcs = 0.0, 0.0, 0
    last_on, last_s = -1.0, 0.0
    for i in range(k):
        d = pieces[i, 2]
        if d <= ZERO_ARC * total:
            continue
        if arcs > 0 and pieces[i, 0] == last_on and pieces[i, 1] == last_s:
            cur += d
        else:
            if arcs > 0:
                t += cur
            cur = d
            last_on, last_s = pieces[i, 0], pieces[i, 1]
            arcs += 1
    if arcs > 0:
        t += cur
    return t, arcs


@jit(error_model="numpy")
def solve_pieces(x0: float, v0: float, xt: float, m: float, u_max: float, cs: np.ndarray,
                 best_cs: np.ndarray, pieces: np.ndarray) -> tuple[int, int, int, int]:
    """One instance's optimal arcs: ``(k, flip, crossings, status)``, the arcs in
    ``pieces[:k]`` as :func:`chain_pieces` writes them, sides of the instance mirrored by
    ``flip = sign(xt)``.

    ``x0, v0, xt`` finite with ``xt != 0`` and ``(x0, v0) != (0, 0)``, ``m, u_max > 0``;
    ``k = 0`` for a start at rest on the target. Work arrays as :func:`solve_one`.
    """
    if x0 == xt and v0 == 0.0:
        # already at rest on the target: tf = 0, no arcs (decided here, in the given units: in
        # the scaled ones below, 0.5 * V**2 need not round back to xt / a)
        return 0, 1, 0, STATUS_OK
    a = u_max / m
    flip = 1 if xt > 0.0 else -1
    X0, W, XT = flip * x0, flip * v0, flip * xt  # mirrored so that the target is at x > 0
    if X0 == 0.0:
        side = 1 if W > 0.0 else -1
        y0, w0 = 0.0, abs(W)
    else:
        side = 1 if X0 > 0.0 else -1
        y0, w0 = abs(X0), side * W
    # scaled units: speeds / a and lengths / a leave times unchanged with a = 1
    V = math.sqrt(2.0 * XT / a)
    n, _, _, status = optimal_chain(side, y0 / a, w0 / a, V, cs, best_cs)
    if status != STATUS_OK:
        return 0, flip, 0, status
    k = chain_pieces(side, y0 / a, w0 / a, V, best_cs, n, pieces)
    return k, flip, n, STATUS_OK


@jit(error_model="numpy")
def solve_one(x0: float, v0: float, xt: float, m: float, u_max: float, cs: np.ndarray,
              best_cs: np.ndarray, pieces: np.ndarray) -> tuple[float, int, int, int]:
    """One instance: ``(tf, crossings of x = 0, arcs, status)``.

    Work arrays: ``cs`` and ``best_cs`` of ``MAX_CROSSINGS + 1`` floats, ``pieces`` of
    ``(2 * MAX_CROSSINGS + 4, 3)``.
    """
    if not (math.isfinite(x0) and math.isfinite(v0) and math.isfinite(xt)):
        return math.nan, 0, 0, STATUS_NOT_FINITE
    if xt == 0.0 or (x0 == 0.0 and v0 == 0.0):
        return math.nan, 0, 0, STATUS_INFEASIBLE
    k, _, n, status = solve_pieces(x0, v0, xt, m, u_max, cs, best_cs, pieces)
    if status != STATUS_OK:
        return math.nan, 0, 0, status
    tf, arcs = arcs_time(pieces, k)
    return tf, n, arcs, STATUS_OK


def work_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(cs, best_cs, pieces)`` work arrays for :func:`solve_one` / :func:`solve_pieces`."""
    return (np.empty(MAX_CROSSINGS + 1), np.empty(MAX_CROSSINGS + 1),
            np.empty((2 * MAX_CROSSINGS + 4, 3)))


@jit(error_model="numpy")
def solve_batch(x0: np.ndarray, v0: np.ndarray, xt: np.ndarray, m: float, u_max: float,
                tf: np.ndarray, crossings: np.ndarray, arcs: np.ndarray,
                status: np.ndarray) -> int:
    """Every instance ``i`` of the 1-D arrays into ``tf[i], crossings[i], arcs[i], status[i]``;
    returns how many were solved."""
    cs = np.empty(MAX_CROSSINGS + 1)
    best_cs = np.empty(MAX_CROSSINGS + 1)
    pieces = np.empty((2 * MAX_CROSSINGS + 4, 3))
    solved = 0
    for i in range(x0.shape[0]):
        t, n, k, st = solve_one(x0[i], v0[i], xt[i], m, u_max, cs, best_cs, pieces)
        tf[i] = t
        crossings[i] = n
        arcs[i] = k
        status[i] = st
        if st == STATUS_OK:
            solved += 1
    return solved
