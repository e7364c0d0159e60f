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
and the terminal velocity. A point whose nominal flight has already landed at ``tau``, or whose
flight cannot be evaluated, is invalid (never interpolated). The deviation of the actual state
from the nominal one (other targets before, model errors, noise) is what the variational
correction takes care of.

:func:`build_nominal_table` computes a table with the numba kernels directly (no CasADi: the
one-variable kernel's optimum agrees with the core NLP's to ~1e-7 N, see
``docs/planar-steering.md``); :meth:`NominalTable.from_lookup_table` reads one built by
``castopt lut build`` whose axes and fields follow the same layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from castopt.core import online as ok
from castopt.core import planar_tether as pt
from castopt.errors import ParameterError, TableError

AXES = ("x0", "tau", "dx")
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
    """

    axes: tuple[np.ndarray, np.ndarray, np.ndarray]
    values: np.ndarray
    valid: np.ndarray
    throws: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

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
        x0s = self.axes[0]
        fine = np.linspace(x0s[0], x0s[-1], max(2, 40 * (x0s.size - 1) + 1))
        cols = np.column_stack([np.interp(fine, x0s, self.throws[:, i]) for i in range(6)])
        w = np.array([1.0, 1.0, 0.1, 0.1])
        d = np.sum(((cols[:, :4] - np.asarray(xi_rel)[None, :4]) * w) ** 2, axis=1)
        i = int(np.argmin(d))
        return float(fine[i]), cols[i, 4:6].copy()

    def save(self, path: str | Path) -> Path:
        """Write the table to ``.npz``."""
        import json

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(p, x0=self.axes[0], tau=self.axes[1], dx=self.axes[2],
                            values=self.values, valid=self.valid, throws=self.throws,
                            meta=json.dumps(self.meta))
        return p

    @classmethod
    def load(cls, path: str | Path, expect_meta: dict[str, Any] | None = None) -> NominalTable:
        """Read a table written by :meth:`save`; ``expect_meta`` entries must match.

        Raises
        ------
        TableError
            Unreadable file or differing model constants.
        """
        import json

        try:
            with np.load(Path(path)) as f:
                t = cls((f["x0"], f["tau"], f["dx"]), f["values"], f["valid"], f["throws"],
                        json.loads(str(f["meta"])))
        except (OSError, KeyError, ValueError) as exc:
            raise TableError(f"{path}: not a nominal table ({exc})") from None
        for k, v in (expect_meta or {}).items():
            if t.meta.get(k) != v:
                raise TableError(f"{path}: built with {k} = {t.meta.get(k)!r}, expected {v!r}; "
                                 "rebuild it")
        return t

    @classmethod
    def from_lookup_table(cls, table: Any) -> NominalTable:
        """Adapt a :class:`castopt.lut.table.LookupTable` with axes ``x0, tau, dx`` and the
        fields of :data:`FIELDS` plus ``throw`` (6: throw state relative to ``H``, and ``H``).

        Raises
        ------
        TableError
            Other axes or missing fields.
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
        meta = {k: table.attrs[k] for k in ("m", "g", "y_ground", "u_max") if k in table.attrs}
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
    work = np.empty((9, ok.NL))
    xi = np.ascontiguousarray(xi, dtype=float)
    best_u, best_j = math.nan, math.inf
    for u in np.linspace(0.0, u_max, n_scan):
        code = ok.flight_u(xi, u, H[0], H[1], target[0], target[1], m, g, y_ground, horizon, h,
                           out, work)
        if code < 0 or (u > 0.0 and out[5] < -rdot_tol):
            continue
        j = (out[0] - target[0]) ** 2 + (out[1] - target[1]) ** 2
        if j < best_j:
            best_u, best_j = float(u), j
    if not math.isfinite(best_u):
        return math.nan, np.full(9, np.nan)
    u, _, _, _ = ok.gauss_newton(xi, best_u, H[0], H[1], target[0], target[1], m, g, y_ground,
                                 horizon, h, u_max, 100000, 1e-12, out, work)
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
    end = np.empty(4)
    sens = np.empty((3, 5))
    nxt = np.empty(4)
    for i, x0 in enumerate(x0s):
        rel = throws[i]
        H = rel[4:6]
        xi0 = np.array([rel[0] + H[0], rel[1] + H[1], rel[2], rel[3]])
        for k, dx in enumerate(dxs):
            target = (float(x0 + dx), y_ground)
            u, fl = optimal_tension(xi0, H, target, m, g, y_ground, u_max, horizon, h,
                                    rdot_tol=rdot_tol)
            if not math.isfinite(u):
                continue
            t_land = fl[4]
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
                row = values[i, j, k]
                row[ok.ROW_U] = u
                row[ok.ROW_XI:ok.ROW_XI + 4] = [xi[0] - H[0], xi[1] - H[1], xi[2], xi[3]]
                row[ok.ROW_PF:ok.ROW_PF + 2] = end[0:2] - H
                row[ok.ROW_A:ok.ROW_A + 8] = sens[0:2, 0:4].reshape(-1)
                row[ok.ROW_B:ok.ROW_B + 2] = sens[0:2, 4]
                row[ok.ROW_VF:ok.ROW_VF + 2] = end[2:4]
                # only flights that reach their target are nominal solutions
                reach = math.hypot(fl[0] - target[0], fl[1] - target[1]) <= reach_tol
                valid[i, j, k] = bool(reach and np.all(np.isfinite(row)))
    meta = {"m": float(m), "g": float(g), "y_ground": float(y_ground), "u_max": float(u_max),
            "horizon": float(horizon), "h": float(h)}
    return NominalTable((np.asarray(x0s, float), np.asarray(taus, float),
                         np.asarray(dxs, float)), values.reshape(-1, ok.ROW_SIZE),
                        valid.reshape(-1), throws, meta)


#: Default grid of the closed-loop table (``castopt.online.default_table``).
DEFAULT_GRID = {"x0": (1.4, 2.0, 7), "tau": (0.0, 1.2, 25), "dx": (-0.7, 0.3, 21)}


def default_table(values: dict[str, dict[str, Any]], grid: dict[str, tuple] | None = None,
                  cache: str | Path | None = None) -> NominalTable:
    """The nominal table of a ``planar_manipulator`` problem (built, or read from ``cache``).

    The cache file is reused only when its model constants, throws and grid match.
    """
    from castopt.models.planar_manipulator import PlanarManipulatorParams

    grid = {**DEFAULT_GRID, **(grid or {})}
    axes = {k: np.linspace(*v[:2], int(v[2])) for k, v in grid.items()}
    params = PlanarManipulatorParams.from_mapping(values["model"])
    u_max = float(values["steering"]["u_max"])
    meta_expect = {"m": params.m3, "g": params.g, "y_ground": 0.0, "u_max": u_max}
    key = _digest(values, grid)
    if cache is not None and Path(cache).exists():
        try:
            t = NominalTable.load(cache, expect_meta={**meta_expect, "key": key})
            return t
        except TableError:
            pass
    throws = planar_throws(values, axes["x0"])
    t = build_nominal_table(throws, axes["x0"], axes["tau"], axes["dx"], params.m3, params.g,
                            0.0, u_max)
    t.meta["key"] = key
    if cache is not None:
        t.save(cache)
    return t


def _digest(values: dict[str, dict[str, Any]], grid: dict[str, tuple]) -> str:
    import hashlib
    import json

    keep = {s: values[s] for s in ("model", "swing", "throw", "steering", "sim") if s in values}
    text = json.dumps({"values": keep, "grid": grid, "version": 2}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
