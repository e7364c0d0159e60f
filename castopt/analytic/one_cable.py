"""Time-optimal control of the one-cable mass (paper Sec. III-A, Problem 2, Eq. 11).

``m x'' = -sign(x) u``, ``u in [0, u_max]``: minimum time from ``(x0, v0)`` to ``(xt, 0)``,
``xt != 0``. The derivation is in ``docs/one-cable.md``; in short (with ``a = u_max / m``):

* Between two crossings of ``x = 0`` (a *half-swing*) the velocity component away from the origin
  can only decrease, at most at rate ``a``. Entering a side at speed ``c`` and leaving it at speed
  ``c'`` takes at least ``T(c, c') = [max + min/2 + max**2 / (2 min)] / a`` (``max``/``min`` of
  ``c, c'``): full tension then coasting when ``c' < c``, coasting then full tension when
  ``c' > c``, full tension throughout when ``c' = c``. The first (partial) half-swing from the
  initial state and the last one (coast, then brake on the curve ``x = xt - v**2 / (2 a)``) have
  similar closed forms.
* The optimum is therefore a chain of crossing speeds ``c_1, ..., c_n`` minimising a sum of
  jointly convex functions of consecutive speeds. For each number of crossings ``n`` the KKT
  conditions propagate backwards from the end in closed form (square roots); they leave one scalar,
  the terminal multiplier, fixed by a monotone scalar equation (polynomial: a cubic for one free
  speed, higher degree for more). It is solved by a bracketed root search to machine precision;
  everything else, and every arc duration, is explicit. ``n`` grows without bound near ``(0, 0)``
  (energy pumped up over many swings) and for large energies (energy shed over many swings).

The arcs are split both at level switches and at crossings of ``x = 0``; optimal switches often
fall exactly on a crossing (the kinks of ``T`` on ``c = c'`` and of the last half-swing at
``c = sqrt(2 a xt)``), and the chain reproduces those exactly rather than to a tolerance.

The chain, the root search and the arc durations are computed by the compiled kernel
:mod:`castopt.core.one_cable` (one implementation, shared with
:func:`solve_time_optimal_batch`); this module validates the input and turns the kernel's arcs
into a time-stamped trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from castopt.core import one_cable as kernel
from castopt.core.one_cable import ZERO_ARC
from castopt.errors import ParameterError, SolveError

__all__ = [
    "Arc",
    "BatchSolution",
    "OneCableSolution",
    "solve_time_optimal",
    "solve_time_optimal_batch",
    "switching_curves",
]


@dataclass(frozen=True)
class Arc:
    """One arc of constant tension on one side of the origin.

    Attributes
    ----------
    level
        Cable tension on the arc, ``0.0`` or ``u_max`` [N].
    side
        ``sign(x)`` on the arc, ``+1`` or ``-1`` (no crossing of ``x = 0`` in its interior).
    t_start, t_end
        Start and end time [s].
    """

    level: float
    side: int
    t_start: float
    t_end: float

    @property
    def duration(self) -> float:
        """``t_end - t_start`` [s]."""
        return self.t_end - self.t_start


@dataclass(frozen=True)
class OneCableSolution:
    """The time-optimal solution of Problem 2 for one initial state.

    Attributes
    ----------
    x0, v0, xt, m, u_max
        The instance (as given, in SI units).
    tf
        Minimum time [s].
    arcs
        Arcs split at control switches and at crossings of ``x = 0``; zero-length arcs dropped,
        consecutive arcs with equal ``(level, side)`` merged.
    switching_times
        Instants where ``u`` changes level (crossings without a level change excluded) [s].
    crossing_times
        Instants where ``x`` passes through ``0`` (the start excluded) [s].
    knots
        State ``(x, v)`` at the start of every arc, then the final state (internal, exact).
    """

    x0: float
    v0: float
    xt: float
    m: float
    u_max: float
    tf: float
    arcs: tuple[Arc, ...]
    switching_times: tuple[float, ...]
    crossing_times: tuple[float, ...]
    knots: tuple[tuple[float, float], ...] = field(default=(), repr=False, compare=False)

    def _arc_index(self, t: np.ndarray) -> np.ndarray:
        starts = np.array([a.t_start for a in self.arcs])
        return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.arcs) - 1)

    def state(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact position and velocity at time(s) ``t`` (clipped to ``[0, tf]``).

        Parameters
        ----------
        t
            Time or array of times [s].

        Returns
        -------
        x, v
            Arrays of the shape of ``t`` [m], [m/s].
        """
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.tf)
        if not self.arcs:
            return np.full(t.shape, self.x0), np.full(t.shape, self.v0)
        i = self._arc_index(t)
        kx = np.array([k[0] for k in self.knots[:-1]])
        kv = np.array([k[1] for k in self.knots[:-1]])
        acc = np.array([-a.side * a.level / self.m for a in self.arcs])
        ts = np.array([a.t_start for a in self.arcs])
        tau = t - ts[i]
        return kx[i] + kv[i] * tau + 0.5 * acc[i] * tau**2, kv[i] + acc[i] * tau

    def control(self, t: float | np.ndarray) -> np.ndarray:
        """Cable tension ``u(t)`` [N] (right-continuous; the last arc's level at ``tf``)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.tf)
        if not self.arcs:
            return np.zeros(t.shape)
        levels = np.array([a.level for a in self.arcs])
        return levels[self._arc_index(t)]

    def sample(self, n: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``n`` uniform instants plus every arc boundary: ``(t, x, v, u)``."""
        t = np.linspace(0.0, self.tf, max(int(n), 2))
        bounds = [a.t_start for a in self.arcs] + [self.tf]
        t = np.unique(np.concatenate([t, bounds]))
        x, v = self.state(t)
        return t, x, v, self.control(t)

    def arc_sequence(self) -> tuple[tuple[float, int], ...]:
        """``((level, side), ...)`` of the arcs."""
        return tuple((a.level, a.side) for a in self.arcs)


# --------------------------------------------------------------------------- chain
# The chain of crossing speeds is solved by the compiled kernel castopt.core.one_cable (one
# implementation); speeds in m/s, "costs" in a * seconds, prices p dimensionless a * dJ/dc.


def _kernel_failure(status: int, what: str) -> SolveError:
    text = kernel.STATUS_TEXT[int(status)]
    return SolveError(f"the closed form failed ({text}) {what}", text)


def _solve_chain(
    n: int, w0: float, cv: float, V: float
) -> tuple[list[float], float, float] | None:
    """Optimal crossing speeds for exactly ``n >= 1`` crossings, their cost and node-1 price.

    Returns ``None`` when ``n`` crossings cannot reach the target (n = 1 with an inward speed
    above sqrt(2 a xt)).

    Raises
    ------
    SolveError
        The scalar equation could not be bracketed or solved (status ``no_bracket`` /
        ``no_convergence``).
    """
    cs = np.empty(max(int(n), 1))
    cost, p1, code = kernel._solve_chain(int(n), float(w0), float(cv), float(V), cs)
    if code < 0:
        return None
    if code > 0:
        raise _kernel_failure(code, f"for the {n}-crossing chain")
    return [float(c) for c in cs[:n]], float(cost), float(p1)


def _optimal_chain(
    side: int, y0: float, w0: float, V: float
) -> tuple[list[float], float, float]:
    """Best crossing speeds over every admissible number of crossings (target on side +1).

    Scaled units (a = 1). Returns the crossing speeds (empty: no crossing), the least time and
    the price ``dJ/dc_1`` at the first crossing (for the direct approach: ``dJ/dw0`` of a start
    at the origin, used by :func:`switching_curves`).

    Raises
    ------
    SolveError
        The kernel's search failed (its status word).
    """
    cs, best_cs, _ = kernel.work_arrays()
    n, cost, p1, status = kernel.optimal_chain(int(side), float(y0), float(w0), float(V), cs,
                                               best_cs)
    if status != kernel.STATUS_OK:
        raise _kernel_failure(status, f"for side {side}, y0 = {y0!r}, w0 = {w0!r}")
    return [float(c) for c in best_cs[:n]], float(cost), float(p1)


# --------------------------------------------------------------------------- public API


def _check(name: str, value: float) -> float:
    if isinstance(value, str | bool):
        raise ParameterError(name, f"expected a finite number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"expected a finite number, got {value!r}") from None
    if not math.isfinite(number):
        raise ParameterError(name, f"must be finite (a real number in (-inf, inf)), got {value!r}")
    return number


def check_instance(x0: float, v0: float, xt: float) -> tuple[float, float, float]:
    """Validate an initial state and target of Problem 2; return them as floats.

    Raises
    ------
    ParameterError
        Naming the field: a value that is not a finite number, ``xt = 0`` or the start
        ``(0, 0)``.
    """
    x0, v0, xt = _check("x0", x0), _check("v0", v0), _check("xt", xt)
    if xt == 0.0:
        raise ParameterError("xt", "must be non-zero: the origin cannot be reached at rest "
                                   "(allowed: any finite xt != 0)")
    if x0 == 0.0 and v0 == 0.0:
        raise ParameterError("x0, v0", "the start (0, 0) is infeasible: at x = 0 the cable "
                                       "exerts no force (allowed: any other finite state)")
    return x0, v0, xt


def solve_time_optimal(
    x0: float, v0: float, xt: float, m: float = 1.0, u_max: float = 1.0
) -> OneCableSolution:
    """Minimum-time control of the one-cable mass from ``(x0, v0)`` to rest at ``xt``.

    Parameters
    ----------
    x0, v0
        Initial position [m] and velocity [m/s]; any finite state except ``(0, 0)``.
    xt
        Target position [m], finite and non-zero.
    m
        Mass [kg], ``> 0``.
    u_max
        Largest cable tension [N], ``> 0``.

    Returns
    -------
    OneCableSolution
        tf, the arcs, switching and crossing times and the exact trajectory; a start at rest on
        the target has ``tf = 0`` and no arcs.

    Raises
    ------
    ParameterError
        Non-finite values, ``xt = 0``, ``m <= 0``, ``u_max <= 0`` or the start ``(0, 0)``.
    """
    x0, v0, xt = check_instance(x0, v0, xt)
    m, u_max = _check("m", m), _check("u_max", u_max)
    if m <= 0.0:
        raise ParameterError("m", f"{m!r} is out of range, expected (0, inf) kg")
    if u_max <= 0.0:
        raise ParameterError("u_max", f"{u_max!r} is out of range, expected (0, inf) N")
    cs, best_cs, pieces = kernel.work_arrays()
    k, flip, _, status = kernel.solve_pieces(x0, v0, xt, m, u_max, cs, best_cs, pieces)
    if status != kernel.STATUS_OK:
        raise _kernel_failure(status, f"for x0 = {x0!r}, v0 = {v0!r}, xt = {xt!r}")
    arcs = [(int(on), int(side), float(d)) for on, side, d in pieces[:k]]
    return _assemble(arcs, x0, v0, xt, m, u_max, int(flip))


@dataclass(frozen=True)
class BatchSolution:
    """Least times of many instances from the compiled closed form.

    Attributes
    ----------
    tf
        Minimum time of each instance [s]; NaN where ``status != 0``.
    crossings
        Crossings of ``x = 0`` of each optimum.
    arcs
        Arcs of constant tension and side of each optimum (as :attr:`OneCableSolution.arcs`).
    status
        ``castopt.core.one_cable.STATUS_*``: ``0`` solved, ``1`` infeasible (``xt = 0`` or the
        start ``(0, 0)``), ``2`` a non-finite value, ``3``-``5`` the root search failed.
    """

    tf: np.ndarray
    crossings: np.ndarray
    arcs: np.ndarray
    status: np.ndarray

    @property
    def solved(self) -> int:
        """How many instances have status ``0``."""
        return int(np.count_nonzero(self.status == 0))

    def status_text(self, i: int) -> str:
        """The status word of instance ``i`` (flat index)."""
        from castopt.core.one_cable import STATUS_TEXT

        return STATUS_TEXT[int(self.status.reshape(-1)[i])]


def solve_time_optimal_batch(
    x0: object, v0: object, xt: object, m: float = 1.0, u_max: float = 1.0
) -> BatchSolution:
    """Minimum time of many instances of Problem 2 in one compiled loop.

    The same compiled closed form as :func:`solve_time_optimal`, without the trajectory: per
    instance the least time, the number of crossings and of arcs.

    Parameters
    ----------
    x0, v0, xt
        Arrays (or scalars) broadcast to one shape: initial positions [m], velocities [m/s]
        and targets [m].
    m, u_max
        Mass [kg] and largest tension [N], finite and ``> 0``.

    Returns
    -------
    BatchSolution
        Arrays of the broadcast shape. An infeasible instance (``xt = 0`` or the start
        ``(0, 0)``) or a non-finite one gets ``tf = NaN`` and its status code; nothing raises
        for a single bad instance.

    Raises
    ------
    ParameterError
        ``m`` or ``u_max`` not a finite number ``> 0``, or arrays that do not broadcast.
    """
    m, u_max = _check("m", m), _check("u_max", u_max)
    if m <= 0.0:
        raise ParameterError("m", f"{m!r} is out of range, expected (0, inf) kg")
    if u_max <= 0.0:
        raise ParameterError("u_max", f"{u_max!r} is out of range, expected (0, inf) N")
    try:
        X0, V0, XT = np.broadcast_arrays(np.asarray(x0, dtype=float),
                                         np.asarray(v0, dtype=float),
                                         np.asarray(xt, dtype=float))
    except ValueError as exc:
        raise ParameterError("x0, v0, xt", f"arrays must broadcast to one shape ({exc})") \
            from None
    shape = X0.shape
    flat = [np.ascontiguousarray(a.reshape(-1)) for a in (X0, V0, XT)]
    n = flat[0].size
    tf = np.empty(n)
    crossings = np.empty(n, dtype=np.int64)
    arcs = np.empty(n, dtype=np.int64)
    status = np.empty(n, dtype=np.int64)
    kernel.solve_batch(*flat, m, u_max, tf, crossings, arcs, status)
    return BatchSolution(tf.reshape(shape), crossings.reshape(shape), arcs.reshape(shape),
                         status.reshape(shape))


def _assemble(
    pieces: list[tuple[int, int, float]],
    x0: float, v0: float, xt: float, m: float, u_max: float, flip: int,
) -> OneCableSolution:
    """Drop empty pieces, merge equal neighbours, time-stamp and integrate the knots."""
    total = sum(d for _, _, d in pieces)
    merged: list[list] = []
    for on, s, d in pieces:
        if d <= ZERO_ARC * total:
            continue
        if merged and merged[-1][0] == on and merged[-1][1] == s:
            merged[-1][2] += d
        else:
            merged.append([on, s, d])
    arcs: list[Arc] = []
    knots: list[tuple[float, float]] = [(x0, v0)]
    switching: list[float] = []
    crossing: list[float] = []
    t = 0.0
    x, v = x0, v0
    for i, (on, s, d) in enumerate(merged):
        side = flip * s
        level = u_max if on else 0.0
        if i > 0:
            prev = arcs[-1]
            if prev.level != level:
                switching.append(t)
            if prev.side != side:
                crossing.append(t)
                x = 0.0
            knots.append((x, v))
        arcs.append(Arc(level, side, t, t + d))
        acc = -side * level / m
        x, v = x + v * d + 0.5 * acc * d * d, v + acc * d
        t += d
    if arcs:
        knots.append((xt, 0.0))
    return OneCableSolution(
        x0=x0, v0=v0, xt=xt, m=m, u_max=u_max, tf=t, arcs=tuple(arcs),
        switching_times=tuple(switching), crossing_times=tuple(crossing), knots=tuple(knots),
    )


def _entry_price(side: int, c: float, V: float) -> float:
    """a * dW/dc for W the least time after entering ``side`` at speed ``c`` (scaled units)."""
    cs, _, p1 = _optimal_chain(side, 0.0, c, V)
    if not cs:
        return p1
    c1 = cs[0]
    if c1 == c:
        return 2.0 + p1
    if c1 < c:
        return 1.0 + c / c1
    return 0.5 * (1.0 - (c1 / c) ** 2)


def switching_curves(
    m: float = 1.0,
    u_max: float = 1.0,
    xt: float = 1.0,
    speed_range: tuple[float, float] = (1e-2, 10.0),
    n: int = 200,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Curves of the phase plane ``(x, v)`` where the optimal tension changes level.

    Parameters
    ----------
    m, u_max, xt
        The instance (``xt != 0``).
    speed_range
        Range of crossing speeds ``|v|`` at ``x = 0`` parametrising the curves, as multiples of
        ``sqrt(2 u_max |xt| / m)`` (the speed that brakes to rest exactly at ``xt``).
    n
        Points per curve.

    Returns
    -------
    dict
        ``name -> (x, v)`` arrays [m], [m/s] (NaN where a curve does not exist):

        ``braking``
            ``x = xt - v**2 / (2 a)`` between the origin and the target: the last arc.
        ``thrust_to_coast_pos``, ``thrust_to_coast_neg``
            Moving towards the origin on side ±: full tension switches to coasting.
        ``coast_to_thrust_pos``, ``coast_to_thrust_neg``
            Moving away from the origin on side ±: coasting switches to full tension (the
            ``pos`` one only where going round the origin beats coasting to ``braking``).
        ``direct_boundary``
            Side of the target, moving away from the origin below ``braking``: above it the
            optimum coasts straight to ``braking``, below it goes round the origin.

    Every switch of an optimal control lies on one of these curves or on ``x = 0``.
    """
    m, u_max, xt = _check("m", m), _check("u_max", u_max), _check("xt", xt)
    if m <= 0.0 or u_max <= 0.0:
        raise ParameterError("m" if m <= 0.0 else "u_max", "must be > 0, allowed (0, inf)")
    if xt == 0.0:
        raise ParameterError("xt", "must be non-zero (allowed: any finite xt != 0)")
    a = u_max / m
    flip = 1.0 if xt > 0.0 else -1.0
    XT = abs(xt)
    V = math.sqrt(2.0 * XT / a)  # scaled units (a = 1)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    vb = np.linspace(0.0, V, n)
    out["braking"] = (flip * (XT - a * vb**2 / 2.0), flip * a * vb)
    speeds = V * np.geomspace(speed_range[0], speed_range[1], n)
    for side, tag in ((1, "pos"), (-1, "neg")):
        xin, vin = np.full(n, np.nan), np.full(n, np.nan)
        xout, vout = np.full(n, np.nan), np.full(n, np.nan)
        for i, c in enumerate(speeds):
            p = _entry_price(-side, float(c), V)
            # keep a point only where the global optimum from it does switch there (pieces of
            # other numbers of crossings, or of the direct approach, win elsewhere)
            if p > 0.0:
                y = c * c * p
                cs = _optimal_chain(side, y, -c, V)[0]
                if cs and abs(cs[0] - c) <= 1e-9 * c:
                    xin[i], vin[i] = side * y, -side * c
            elif p < -2.0:
                w = c / (-p - 1.0)
                y = 0.5 * (c * c - w * w)
                cs = _optimal_chain(side, y, w, V)[0]
                if cs and abs(cs[0] - c) <= 1e-9 * c:
                    xout[i], vout[i] = side * y, side * w
        if side < 0:
            # the kink of the last half-swing at exit speed V: from x < 0, full tension up to
            # v = V then coasting, for every depth whose optimum still crosses only once
            ys = np.geomspace(1.0, 1e-3, n) * 0.5 * (speed_range[1] * V) ** 2
            keep = [not _optimal_chain(-1, float(y), -V, V)[0][1:] for y in ys]
            line_x = np.where(keep, -ys, np.nan)
            xin = np.concatenate([xin, [np.nan], line_x])
            vin = np.concatenate([vin, [np.nan], np.where(keep, V, np.nan)])
        out[f"thrust_to_coast_{tag}"] = (flip * a * xin, flip * a * vin)
        out[f"coast_to_thrust_{tag}"] = (flip * a * xout, flip * a * vout)
    xd, vd = np.full(n, np.nan), np.full(n, np.nan)
    for i, w in enumerate(np.linspace(0.0, V, n + 2)[1:-1]):
        y_hi = 0.5 * (V * V - w * w)  # on the braking curve: direct is optimal

        def goes_round(y: float, w: float = float(w)) -> bool:
            return bool(_optimal_chain(1, y, w, V)[0])

        if not goes_round(0.0):
            continue
        lo, hi = 0.0, y_hi
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if goes_round(mid) else (lo, mid)
        xd[i], vd[i] = 0.5 * (lo + hi), w
    out["direct_boundary"] = (flip * a * xd, flip * a * vd)
    return out
