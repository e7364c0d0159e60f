"""The nominal table of the variational controller: optimal constant tensions along the flights.

Reduction (the paper indexes the table by state; this is how the dimension comes down to 3):

1. The flight dynamics are invariant under translation, so every state and target is stored
   relative to the departure point ``H`` of its throw.
2. In the closed loop the throw is a function of the target the robot was aimed at when it
   started swinging, ``x0`` (the swing energy is set for it): one axis ``x0``.
3. A constant tension that is optimal from the throw stays optimal from every later state of
   its own flight (the remaining flight is the same flight), so the states the flight actually
   visits are, to first order, the nominal flights ``xi_nom(tau; x0, dx)`` under the optimal
   constant tension ``u*(x0, dx)`` for the ground target ``x0 + dx``: axes ``tau`` (time since
   the throw) and ``dx`` (target offset from ``x0``).

Each grid point stores the row of :data:`castopt.core.online.ROW_SIZE` values read by
:func:`castopt.core.online.variational_step`: ``u*``, the nominal state at ``tau`` (relative to
``H``), the terminal point (relative to ``H``), ``A = d pf / d xi`` (2 x 4), ``b = d pf / d u``
(their parts across the terminal velocity, which do not depend on whether the closest approach or
the ground contact ends the flight) and the terminal velocity. A point whose nominal flight has
already landed at ``tau``, or whose flight cannot be evaluated, is invalid (never interpolated).
The deviation of the actual state from the nominal one (other targets before, model errors,
noise) is what the variational correction takes care of.

:func:`build_nominal_table` computes a table with the numba kernels directly (no CasADi: the
one-variable kernel's optimum agrees with the core NLP's to ~1e-7 N, see
``docs/planar-steering.md``); :meth:`NominalTable.from_lookup_table` reads one built by
``castopt lut build`` whose axes and fields follow the same layout — the ``planar_online``
adapter (:mod:`castopt.lut.problems.planar_online`) runs the same :func:`nominal_column`.
:func:`default_table` (the controller's default) loads ``lut/planar_online.h5`` with the digest
check, or builds the table of other parameters in-process through that adapter into the cache.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from castopt.core import online as ok
from castopt.core import planar_tether as pt
from castopt.errors import ParameterError, TableError

AXES = ("x0", "tau", "dx")
#: Model constants a table carries (root attributes ``adapter_<name>`` of a lookup table).
META_KEYS = ("m", "g", "y_ground", "u_max", "horizon", "h")
#: Fields of a table read by :meth:`NominalTable.from_lookup_table` (name -> row slice).
FIELDS = {"u": (ok.ROW_U, 1), "xi_rel": (ok.ROW_XI, 4), "pf_rel": (ok.ROW_PF, 2),
          "A": (ok.ROW_A, 8), "b": (ok.ROW_B, 2), "vf": (ok.ROW_VF, 2)}


@dataclass
class NominalTable:
    """The nominal table as plain arrays (layout of :func:`castopt.core.interp.interp_point`).

    Attributes
    ----------
    axes
        ``(x0, tau, dx)`` values.
    values
        ``(n_points, ROW_SIZE)`` rows (zeros at invalid points).
    valid
        ``(n_points,)``.
    throws
        ``(n_x0, 6)``: per ``x0`` the nominal throw state relative to ``H`` and ``H``.
    meta
        Model constants the table was built with (``m``, ``g``, ``y_ground``, ``u_max``, ...).
    source
        Where the table came from (set by :func:`default_table`: the lookup-table file and
        whether it was the committed one, a cached one or built in this process).
    """

    axes: tuple[np.ndarray, np.ndarray, np.ndarray]
    values: np.ndarray
    valid: np.ndarray
    throws: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = "computed in memory by build_nominal_table"

    def __post_init__(self) -> None:
        self.axes = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in self.axes)
        sizes = np.array([a.size for a in self.axes], dtype=np.int64)
        n = int(np.prod(sizes))
        if self.values.shape != (n, ok.ROW_SIZE) or self.valid.shape != (n,):
            raise TableError(f"nominal table: values {self.values.shape} / valid "
                             f"{self.valid.shape} do not fit the grid {tuple(sizes)}")
        self.values = np.ascontiguousarray(np.where(self.valid[:, None], self.values, 0.0))
        self.valid = np.ascontiguousarray(self.valid, dtype=np.bool_)
        self.sizes = sizes
        self.offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.axes_flat = np.ascontiguousarray(np.concatenate(self.axes))
        self.throws = np.ascontiguousarray(self.throws, dtype=np.float64)
        self._fine: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def n_points(self) -> int:
        """Grid points."""
        return int(self.valid.size)

    def domain(self) -> dict[str, tuple[float, float]]:
        """``{axis: (min, max)}``."""
        return {n: (float(a[0]), float(a[-1])) for n, a in zip(AXES, self.axes, strict=True)}

    def match_throw(self, xi_rel: np.ndarray) -> tuple[float, np.ndarray]:
        """The ``x0`` whose nominal throw is nearest ``xi_rel`` (positions m, velocities s * m/s
        weighted by 0.1 s), and that throw's ``H`` (interpolated)."""
        if self._fine is None:  # the throws interpolated on a fine x0 grid, once
            x0s = self.axes[0]
            fine = np.linspace(x0s[0], x0s[-1], max(2, 40 * (x0s.size - 1) + 1))
            cols = np.column_stack([np.interp(fine, x0s, self.throws[:, i]) for i in range(6)])
            self._fine = (fine, cols)
        fine, cols = self._fine
        w = np.array([1.0, 1.0, 0.1, 0.1])
        d = np.sum(((cols[:, :4] - np.asarray(xi_rel, dtype=float)[None, :4]) * w) ** 2, axis=1)
        i = int(np.argmin(d))
        return float(fine[i]), cols[i, 4:6].copy()

    @classmethod
    def from_lookup_table(cls, table: Any) -> NominalTable:
        """Adapt a :class:`castopt.lut.table.LookupTable` with axes ``x0, tau, dx`` and the
        fields of :data:`FIELDS` plus ``throw`` (6: throw state relative to ``H``, and ``H``),
        e.g. one of the ``planar_online`` adapter (``lut/planar_online.h5``).

        Valid points are the table's successful ones; the model constants (``m``, ``g``,
        ``y_ground``, ``u_max``, ``horizon``, ``h``) come from the root attributes
        ``adapter_<name>`` (or ``<name>``).

        Raises
        ------
        TableError
            Other axes, missing fields, or an ``x0`` without a throw.
        """
        names = tuple(a.name for a in table.axes)
        if names != AXES:
            raise TableError(f"nominal table needs the axes {list(AXES)}, got {list(names)}")
        missing = [f for f in (*FIELDS, "throw") if f not in table.data]
        if missing:
            raise TableError(f"nominal table: fields {missing} missing")
        n = table.n_points
        values = np.zeros((n, ok.ROW_SIZE))
        for name, (start, size) in FIELDS.items():
            values[:, start:start + size] = np.asarray(table.data[name], float).reshape(n, size)
        shape = table.grid_shape
        throw = np.asarray(table.data["throw"], float).reshape(*shape, 6)
        throws = np.array([_first_finite(throw[i]) for i in range(shape[0])])
        x0s = table.axes[0].array()
        bad = [float(x0s[i]) for i in range(shape[0]) if not np.all(np.isfinite(throws[i]))]
        if bad:
            raise TableError(f"{getattr(table, 'path', 'table')}: no throw stored for x0 = {bad}")
        meta: dict[str, Any] = {}
        for k in META_KEYS:
            for key in (f"adapter_{k}", k):
                if key in table.attrs:
                    meta[k] = float(table.attrs[key])
                    break
        attrs = getattr(table, "attrs", {})
        meta.update({"lut_path": str(getattr(table, "path", "")),
                     "lut_digest": str(attrs.get("digest", "")),
                     "problem_digest": str(attrs.get("problem_digest", ""))})
        return cls(tuple(a.array() for a in table.axes), values, np.asarray(table.valid),
                   throws, meta)


def _first_finite(block: np.ndarray) -> np.ndarray:
    rows = block.reshape(-1, 6)
    good = np.all(np.isfinite(rows), axis=1)
    return rows[np.argmax(good)] if good.any() else np.full(6, np.nan)


def optimal_tension(xi: np.ndarray, H: np.ndarray, target: tuple[float, float], m: float,
                    g: float, y_ground: float, u_max: float, horizon: float, h: float,
                    n_scan: int = 41, rdot_tol: float = 1e-6) -> tuple[float, np.ndarray]:
    """Global optimum of the one-variable problem with the lean kernels (scan + Gauss-Newton).

    Tensions whose flight leaves the paying-out regime (``min_rdot < -rdot_tol``) are excluded
    from the scan. Returns ``(u, flight output of castopt.core.online.flight_u)``.
    """
    out = np.empty(9)
    xi = np.ascontiguousarray(xi, dtype=float)
    best_u, best_j = math.nan, math.inf
    for u in np.linspace(0.0, u_max, n_scan):
        code = ok.flight_u(xi, u, H[0], H[1], target[0], target[1], m, g, y_ground, horizon, h,
                           out)
        if code < 0 or (u > 0.0 and out[5] < -rdot_tol):
            continue
        j = (out[0] - target[0]) ** 2 + (out[1] - target[1]) ** 2
        if j < best_j:
            best_u, best_j = float(u), j
    if not math.isfinite(best_u):
        return math.nan, np.full(9, np.nan)
    u, _, _, _ = ok.gauss_newton(xi, best_u, H[0], H[1], target[0], target[1], m, g, y_ground,
                                 horizon, h, u_max, 100000, 1e-12, out)
    return float(u), out.copy()


def planar_throws(values: dict[str, dict[str, Any]], x0s: np.ndarray) -> np.ndarray:
    """Nominal throws of the planar manipulator for each aimed-at ground target ``x0``.

    Runs the startup swing of :mod:`castopt.sim.planar_cast` (energy goal for ``x0``) to the
    throwing condition. Returns ``(n, 6)``: end-effector state relative to ``H``, and ``H``.
    """
    from castopt.sim.closed_loop import startup

    rows = []
    for x0 in x0s:
        st = startup(values, (float(x0), float(values["task"]["target_y"])))
        if st is None:
            raise ParameterError("table.x0", f"no throw for the target x0 = {x0} m")
        xi, H = st["xi"], st["H"]
        rows.append([xi[0] - H[0], xi[1] - H[1], xi[2], xi[3], H[0], H[1]])
    return np.array(rows)


def transverse(d: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(I - v v^T / |v|^2) d``: the part of the terminal-point derivative(s) ``d`` (2 or 2 x k)
    across the terminal velocity ``v`` (``d`` itself when ``v = 0``)."""
    d = np.asarray(d, dtype=float)
    v = np.asarray(v, dtype=float)
    vv = float(v @ v)
    if not vv > 0.0:
        return d.copy()
    return d - np.outer(v, v @ d).reshape(d.shape) / vv


@dataclass
class NominalColumn:
    """The nominal flight of one throw and one ground target, sampled on the ``tau`` axis.

    Attributes
    ----------
    u
        Optimal constant tension from the throw [N] (NaN: no admissible tension).
    t_land
        Flight time of the nominal flight from the throw [s] (NaN without a tension).
    reach
        Distance of the nominal terminal point from the target [m].
    rows
        ``(n_tau, ROW_SIZE)`` table rows (NaN where not computed).
    computed
        ``(n_tau,)`` True where the row was computed (the flight has not landed by ``tau``).
    valid
        ``(n_tau,)`` computed, finite, and the flight reaches its target within ``reach_tol``.
    """

    u: float
    t_land: float
    reach: float
    rows: np.ndarray
    computed: np.ndarray
    valid: np.ndarray


def nominal_column(throw: np.ndarray, x0: float, dx: float, taus: np.ndarray, m: float,
                   g: float, y_ground: float, u_max: float, horizon: float = 3.0,
                   h: float = 2e-3, rdot_tol: float = 1e-6,
                   reach_tol: float = 1e-3) -> NominalColumn:
    """Rows of the nominal table for one throw and the ground target ``x0 + dx``, every ``tau``.

    The nominal flight is advanced from one ``tau`` to the next with RK4 steps of at most
    ``h`` (the rows depend on the whole ``tau`` axis, not only on their own ``tau``). This is
    the one computation behind :func:`build_nominal_table` and the ``planar_online`` lookup-table
    adapter (:mod:`castopt.lut.problems.planar_online`).

    Parameters
    ----------
    throw
        ``(6,)``: the throw state relative to ``H``, and ``H`` (a row of :func:`planar_throws`).
    x0, dx
        The aimed-at target and the target offset [m].
    taus
        Strictly increasing times since the throw [s].
    m, g, y_ground, u_max, horizon, h, rdot_tol, reach_tol
        As for :func:`build_nominal_table`.
    """
    taus = np.asarray(taus, dtype=float)
    nt = taus.size
    rows = np.full((nt, ok.ROW_SIZE), np.nan)
    computed = np.zeros(nt, dtype=bool)
    valid = np.zeros(nt, dtype=bool)
    rel = np.asarray(throw, dtype=float)
    H = rel[4:6]
    xi0 = np.array([rel[0] + H[0], rel[1] + H[1], rel[2], rel[3]])
    target = (float(x0 + dx), y_ground)
    u, fl = optimal_tension(xi0, H, target, m, g, y_ground, u_max, horizon, h,
                            rdot_tol=rdot_tol)
    if not math.isfinite(u):
        return NominalColumn(math.nan, math.nan, math.nan, rows, computed, valid)
    t_land = float(fl[4])
    reach = math.hypot(fl[0] - target[0], fl[1] - target[1])
    end = np.empty(4)
    sens = np.empty((3, 5))
    nxt = np.empty(4)
    xi = xi0.copy()
    t = 0.0
    for j, tau in enumerate(taus):
        # advance the nominal flight to tau
        span = tau - t
        if span > 0:
            steps = max(1, int(math.ceil(span / h - 1e-9)))
            hh = span / steps
            for _ in range(steps):
                pt.rk4_step(xi, u, hh, H[0], H[1], m, g, nxt)
                xi[:] = nxt
            t = tau
        if tau > t_land - 0.02 or xi[1] <= y_ground:
            break
        pt.flight_endpoint(xi, u, H[0], H[1], target[0], target[1], m, g, y_ground,
                           horizon - tau, h, end, sens)
        row = rows[j]
        row[ok.ROW_U] = u
        row[ok.ROW_XI:ok.ROW_XI + 4] = [xi[0] - H[0], xi[1] - H[1], xi[2], xi[3]]
        row[ok.ROW_PF:ok.ROW_PF + 2] = end[0:2] - H
        # sensitivities transverse to the terminal velocity: a nominal flight reaches its
        # ground target, so its closest approach and its ground contact coincide and which of
        # the two ends the flight is decided by rounding; their d pf differ only along the
        # terminal velocity (both are s + v d tf), so the transverse part is one smooth value
        row[ok.ROW_A:ok.ROW_A + 8] = transverse(sens[0:2, 0:4], end[2:4]).reshape(-1)
        row[ok.ROW_B:ok.ROW_B + 2] = transverse(sens[0:2, 4], end[2:4])
        row[ok.ROW_VF:ok.ROW_VF + 2] = end[2:4]
        computed[j] = True
        # only flights that reach their target are nominal solutions
        valid[j] = bool(reach <= reach_tol and np.all(np.isfinite(row)))
    return NominalColumn(float(u), t_land, float(reach), rows, computed, valid)


def build_nominal_table(throws: np.ndarray, x0s: np.ndarray, taus: np.ndarray, dxs: np.ndarray,
                        m: float, g: float, y_ground: float, u_max: float,
                        horizon: float = 3.0, h: float = 2e-3,
                        rdot_tol: float = 1e-6, reach_tol: float = 1e-3) -> NominalTable:
    """Compute the nominal table on the grid ``x0s x taus x dxs`` for the given throws.

    Parameters
    ----------
    throws
        ``(len(x0s), 6)`` as returned by :func:`planar_throws`.
    x0s, taus, dxs
        Strictly increasing axes [m, s, m].
    m, g, y_ground, u_max
        Flight model and tension bound.
    horizon, h
        Largest flight time and the RK4 step of the kernels.
    reach_tol
        A point is valid only when its nominal flight reaches its target within this [m].
    """
    for name, a in (("x0", x0s), ("tau", taus), ("dx", dxs)):
        a = np.asarray(a, float)
        if a.ndim != 1 or a.size < 2 or not np.all(np.diff(a) > 0):
            raise ParameterError(f"table.{name}", "must be a strictly increasing list of >= 2 "
                                 "values")
    if np.any(np.asarray(taus) < 0):
        raise ParameterError("table.tau", "must be >= 0 s")
    n0, nt, nd = len(x0s), len(taus), len(dxs)
    values = np.zeros((n0, nt, nd, ok.ROW_SIZE))
    valid = np.zeros((n0, nt, nd), dtype=bool)
    for i, x0 in enumerate(x0s):
        for k, dx in enumerate(dxs):
            col = nominal_column(throws[i], float(x0), float(dx), taus, m, g, y_ground, u_max,
                                 horizon, h, rdot_tol, reach_tol)
            values[i, :, k] = np.where(col.computed[:, None], col.rows, 0.0)
            valid[i, :, k] = col.valid
    meta = {"m": float(m), "g": float(g), "y_ground": float(y_ground), "u_max": float(u_max),
            "horizon": float(horizon), "h": float(h)}
    return NominalTable((np.asarray(x0s, float), np.asarray(taus, float),
                         np.asarray(dxs, float)), values.reshape(-1, ok.ROW_SIZE),
                        valid.reshape(-1), throws, meta)




# ---------------------------------------------------------------------- the controller's table
#: Build spec of the controller's table (``lut/planar_online.toml``).
SPEC_NAME = "planar_online"

_LOG = logging.getLogger(__name__)


def cache_dir() -> Path:
    """Where tables built in-process are kept (``$CASTOPT_CACHE`` or ``~/.cache/castopt``)."""
    return Path(os.environ.get("CASTOPT_CACHE", Path.home() / ".cache" / "castopt"))


def online_spec(values: dict[str, dict[str, Any]],
                grid: dict[str, tuple[float, float, int]] | None = None) -> Any:
    """The build spec of the nominal table for a ``planar_manipulator`` problem.

    ``lut/planar_online.toml`` with the problem parameters of ``values`` that the table
    depends on (:func:`castopt.lut.problems.planar_online.table_overrides`) and, optionally,
    other axes ``{name: (start, stop, num)}``.

    Raises
    ------
    ParameterError
        A bad grid or parameter.
    """
    from castopt.lut.problems.planar_online import SCENARIO_KEYS, table_overrides
    from castopt.lut.spec import load_spec

    overrides: dict[str, Any] = dict(table_overrides(values))
    for axis, g in (grid or {}).items():
        if axis not in AXES or len(g) != 3:
            raise ParameterError(f"grid.{axis}", f"expected one of {list(AXES)} = "
                                 "(start, stop, num)")
        overrides.update({f"grid.{axis}.start": float(g[0]), f"grid.{axis}.stop": float(g[1]),
                          f"grid.{axis}.num": int(g[2])})
    spec = load_spec(SPEC_NAME, overrides)
    got = spec.problem_file.values
    differ = [f"{s}.{k}" for s, sec in values.items() for k, v in sec.items()
              if f"{s}.{k}" not in SCENARIO_KEYS and got.get(s, {}).get(k) != v]
    if differ:  # pragma: no cover - the overrides reproduce the values by construction
        raise TableError(f"the table's problem does not reproduce the parameters {differ}")
    return spec


def load_nominal_table(path: str | Path, spec: Any, origin: str = "given") -> NominalTable:
    """``LookupTable.load(path, expect=spec)`` -> :meth:`NominalTable.from_lookup_table`.

    Raises
    ------
    TableError
        Missing, damaged or incomplete file, or a digest differing from ``spec``'s (the
        message names the differing problem parameters).
    """
    from castopt.lut.table import LookupTable

    lt = LookupTable.load(path, expect=spec)
    t = NominalTable.from_lookup_table(lt)
    t.source = f"{origin}: {Path(path)} (digest {lt.attrs['digest'][:16]})"
    t.meta["origin"] = origin
    return t


def resolve_table(values: dict[str, dict[str, Any]],
                  grid: dict[str, tuple[float, float, int]] | None = None,
                  cache: str | Path | None = None, build: bool = True) -> tuple[Path, Any, str]:
    """Find (or build) the lookup table of the controller for ``values``.

    In order: the committed ``lut/planar_online.h5`` if its digest equals the spec's; the
    cache file ``<cache>/planar_online-<digest>.h5``; else (``build``) the table is built in
    this process through the same adapter (:func:`castopt.lut.build_table`) into that cache
    file. Returns ``(path, spec, origin)`` with origin ``lut``, ``cache`` or
    ``built_in_process``; the reason the committed table was not used is logged.

    Raises
    ------
    TableError
        No matching table and ``build`` is False.
    """
    from castopt.lut.build import build_table
    from castopt.lut.spec import SPEC_DIR
    from castopt.lut.table import LookupTable

    spec = online_spec(values, grid)
    digest = spec.digest()
    committed = SPEC_DIR / f"{SPEC_NAME}.h5"
    try:
        LookupTable.load(committed, expect=spec)
        return committed, spec, "lut"
    except TableError as exc:
        reason = str(exc)
    root = Path(cache) if cache is not None else cache_dir()
    cached = root / f"{SPEC_NAME}-{digest[:16]}.h5"
    if cached.exists():
        try:
            LookupTable.load(cached, expect=spec)
            return cached, spec, "cache"
        except TableError as exc:
            reason += f"; cache {cached} unusable ({exc})"
    if not build:
        raise TableError(f"no lookup table matches the problem: {reason}")
    _LOG.warning("nominal table: %s -- building %s in-process through the %s adapter",
                 reason, cached, SPEC_NAME)
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".{cached.stem}.{os.getpid()}.building.h5"
    build_table(spec, tmp, workers=0, progress=False, force=True,
                command=f"castopt.online.table.resolve_table (in-process build, spec "
                        f"{SPEC_NAME}, digest {digest[:16]})")
    os.replace(tmp, cached)  # atomic: a concurrent reader sees a complete file or none
    return cached, spec, "built_in_process"


def default_table(values: dict[str, dict[str, Any]],
                  grid: dict[str, tuple[float, float, int]] | None = None,
                  cache: str | Path | None = None, path: str | Path | None = None) -> NominalTable:
    """The nominal table of a ``planar_manipulator`` problem, from its lookup table.

    Parameters
    ----------
    values
        Validated problem values.
    grid
        Other axes ``{name: (start, stop, num)}`` than ``lut/planar_online.toml``'s.
    cache
        Directory of tables built in-process (default :func:`cache_dir`).
    path
        A table file to use: loaded with the digest check and never rebuilt (a table of other
        parameters raises the digest-mismatch :class:`TableError`).
    """
    if path is not None:
        return load_nominal_table(path, online_spec(values, grid), "given")
    p, spec, origin = resolve_table(values, grid, cache)
    return load_nominal_table(p, spec, origin)
