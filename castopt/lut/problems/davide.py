"""The DAVIDE table (Sec. III-B): minimum time with the optimal throwing angle over targets.

**Radial symmetry.** The platform turns about the vertical axis ``z`` and gravity is along
``-z``: rotating a target by ``phi`` about ``z`` rotates the optimal trajectory by ``phi`` and
adds ``phi`` to the optimal throwing angle, with the same tensions and ``tf``. The default table
(axes ``distance``, ``height``) therefore stores targets ``(distance, 0, height)`` only; a query
``(x, y, z)`` is mapped to ``(hypot(x, y), z)`` and the entry rotated back by
``phi = atan2(y, x)``. Axes ``x``, ``y``, ``z`` give a full 3D grid (no rotation).

**Solve per point.** The throwing angle is not convex: the first point of every batch sweeps
``sweep_angles`` fixed angles relative to the target bearing (each seeded by a simulated flight)
and starts a free-angle solve from each of the ``basins`` best local minima of that sweep. The
grid NLP also has several local optima at one target, a few tenths of a millisecond to a few
milliseconds apart in ``tf`` (a switch one control interval earlier or later), and a
continuation follows one of them; so every point keeps a pool of its ``basins`` fastest distinct
optima, started from the previous point's pool (the continuation) and from the pools of its grid
neighbours in the batch, and ``relax_passes`` passes over the batch start every point from the
neighbours' pooled solutions it has not started from, until no pool changes (see
:class:`DavideWorker`). If nothing converges at a point it sweeps again. ``refine = true``
adds the bang-bang switching-time refinement and its independent check (exact switching times,
about a minute per point); by default the multiple-shooting solution is stored and the switching
times are those of its control grid.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from castopt.errors import ParameterError
from castopt.lut.adapters import BatchWorker, PointResult, TableAdapter, padded
from castopt.lut.schema import FieldSpec
from castopt.ocp.status import SolveStatus
from castopt.params import Field

RADIAL = ("distance", "height")
CARTESIAN = ("x", "y", "z")


def rotate_z(values: np.ndarray, phi: float) -> np.ndarray:
    """Rotate the (x, y) and (vx, vy) columns of states ``(..., 6)`` by ``phi`` about ``z``."""
    c, s = math.cos(phi), math.sin(phi)
    out = np.array(values, dtype=float, copy=True)
    for i, j in ((0, 1), (3, 4)):
        a, b = values[..., i], values[..., j]
        out[..., i] = c * a - s * b
        out[..., j] = s * a + c * b
    return out


class DavideTable(TableAdapter):
    """Adapter of the ``davide_3d`` minimum-time problem."""

    name = "davide"
    version = 2
    problem_kinds = ("davide_3d",)
    AXES = RADIAL
    ALT_AXES = (CARTESIAN,)
    OPTIONS: ClassVar[dict[str, Field]] = {
        "sweep_angles": Field("int", 8, lower=2, upper=256,
                              doc="fixed throwing angles of a batch's first sweep"),
        "basins": Field("int", 2, lower=1, upper=8,
                        doc="distinct local optima kept per point (sweep minima, continued)"),
        "seed_dt": Field("float", 0.04, lower=1e-3, upper=0.2, unit="s",
                         doc="step of the simulated flights seeding the sweep"),
        "relax_passes": Field("int", 4, lower=0, upper=64,
                              doc="passes over a batch starting every point from its grid "
                                  "neighbours' solutions (0: continuation only)"),
        "refine": Field("bool", False, doc="bang-bang refinement and check of every point"),
        "max_switches": Field("int", 16, lower=1, upper=200,
                              doc="slots for switching times per cable"),
    }

    @property
    def radial(self) -> bool:
        """True for the (distance, height) layout."""
        return self.axis_names == RADIAL

    def check_grid(self) -> None:
        from castopt.errors import ParameterError

        if self.radial and self.axes[0].values[0] <= 0:
            raise ParameterError("grid.distance", "must be > 0 m: targets on the rotation axis "
                                 "lie in the platform plane and cannot be reached at rest")

    def own_fields(self) -> tuple[FieldSpec, ...]:
        n = int(self.problem.values["solver"]["N"])
        k = self.options["max_switches"]
        return (
            FieldSpec("alpha0", (), "f8", "rad", "optimal throwing angle (absolute)"),
            FieldSpec("alpha0_relative", (), "f8", "rad",
                      "optimal throwing angle relative to the target bearing, in [0, 2 pi)"),
            FieldSpec("x", (n + 1, 6), "f8", "m, m/s", "states at the shooting nodes "
                      "(uniform on [0, tf])"),
            FieldSpec("u", (n, 3), "f8", "N", "cable tensions on the shooting intervals"),
            FieldSpec("switching_times", (3, k), "f8", "s",
                      "per cable, instants where the tension changes level (NaN-padded)",
                      interpolate=False),
            FieldSpec("n_switches", (3,), "i4", "", "switches per cable", interpolate=False),
            FieldSpec("basin_count", (), "i4", "", "starts solved with the angle free (basins "
                      "continued, neighbours' solutions)", interpolate=False),
        )

    def attributes(self) -> dict[str, Any]:
        return {"layout": "radial" if self.radial else "cartesian",
                "refined": int(self.options["refine"])}

    def make_worker(self) -> BatchWorker:
        return DavideWorker(self)

    # ------------------------------------------------------------------ queries
    @classmethod
    def to_grid(cls, query: np.ndarray, attrs: Mapping[str, Any]) -> tuple[np.ndarray, Any]:
        q = np.asarray(query, dtype=float).reshape(-1)
        if attrs.get("adapter_layout", "radial") != "radial":
            return q, 0.0
        if q.size != 3:
            from castopt.errors import TableError

            raise TableError(f"a DAVIDE query is a target (x, y, z), got {q.size} numbers")
        return np.array([math.hypot(q[0], q[1]), q[2]]), math.atan2(q[1], q[0])

    @classmethod
    def from_grid(cls, entry: dict[str, np.ndarray], context: Any,
                  attrs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        phi = float(context or 0.0)
        if phi == 0.0:
            return entry
        out = dict(entry)
        out["x"] = rotate_z(entry["x"], phi)
        out["alpha0"] = np.asarray(entry["alpha0"] + phi)
        return out


class DavideWorker(BatchWorker):
    """Builds the DAVIDE NLP once; continues throwing-angle basins along a batch, then relaxes
    the batch over grid neighbours.

    The grid NLP has several local optima at one target, close in ``tf`` (switches one control
    interval apart), and a continuation stays on the branch it follows; the branches of two
    neighbouring targets need not be ordered alike (the fastest at one may continue to the
    second fastest at the next). Every point of a batch therefore keeps a *pool* of its
    ``basins`` fastest distinct local optima and starts from the pools of its grid neighbours
    (``2 d`` of them, the axes ``+-1``): in the forward pass from the previous point's pool
    (the continuation) and from the neighbours already solved, then in up to ``relax_passes``
    passes over the batch (alternately backwards and forwards) from every pooled neighbour
    solution it has not started from yet (except one continued from this point that kept its
    start's bang-bang structure: it leads back), until a pass changes no pool. A start from a
    neighbour other than the previous point is solved by the active-set SQP alone (a probe: its
    failure leaves the point's pool as it was). The table stores the fastest of the pool.
    Nothing crosses a batch: a point's result depends only on the spec.
    """

    #: Two converged solutions are one local optimum when tf agrees to this [s] and alpha0 to
    #: ``SAME_ALPHA`` [rad] (one branch re-solved from different starts agrees to ~1e-12 s).
    SAME_TF = 1e-9
    SAME_ALPHA = 1e-6

    def __init__(self, adapter: DavideTable) -> None:
        super().__init__(adapter)
        from castopt.models.davide_ocp import DavideMinTime

        self.d = DavideMinTime.from_file(adapter.problem)
        self.opt = adapter.options
        self.radial = adapter.radial
        self.shape = tuple(len(a.values) for a in adapter.axes)
        self._reset()

    def _reset(self, indices: np.ndarray | None = None, points: np.ndarray | None = None) -> None:
        """Forget the last batch (and index the points of the next one)."""
        self._index: dict[tuple[float, ...], int] = {}
        if indices is not None and points is not None:
            self._index = {tuple(np.asarray(p, dtype=float)): int(i)
                           for p, i in zip(points, indices, strict=True)}
        #: flat index -> [(solution, serial, source index, same levels as its start)],
        #: fastest first
        self._pool: dict[int, list[tuple[Any, int, int]]] = {}
        self._tried: set[tuple[int, int]] = set()
        self._serial = 0

    def _target(self, point: np.ndarray) -> np.ndarray:
        if self.radial:
            return np.array([float(point[0]), 0.0, float(point[1])])
        return np.asarray(point, dtype=float)

    def _neighbours(self, index: int) -> list[int]:
        """Flat indices of the points next to ``index`` on one axis (batch or not)."""
        sub = np.unravel_index(index, self.shape)
        out = []
        for axis, n in enumerate(self.shape):
            for step in (-1, 1):
                k = int(sub[axis]) + step
                if 0 <= k < n:
                    nb = list(sub)
                    nb[axis] = k
                    out.append(int(np.ravel_multi_index(tuple(nb), self.shape)))
        return out

    def _levels(self, sol: Any) -> np.ndarray:
        """Which tensions of a grid solution are above half of ``u_max`` (its bang-bang
        structure on the grid)."""
        return np.asarray(sol.u) > 0.5 * self.d.geom.u_max

    def _add(self, index: int, sol: Any, source: int, start: Any = None) -> bool:
        """Put a converged solution (solved from ``start`` of point ``source``) into the
        point's pool; True if the pool changed."""
        pool = self._pool.setdefault(index, [])
        for other, *_ in pool:
            if (abs(sol.tf - other.tf) <= self.SAME_TF
                    and abs(sol.statics["alpha0"] - other.statics["alpha0"]) <= self.SAME_ALPHA):
                return False
        self._serial += 1
        same = start is not None and bool(np.array_equal(self._levels(sol), self._levels(start)))
        pool.append((sol, self._serial, source, same))
        pool.sort(key=lambda e: e[0].tf)
        del pool[self.opt["basins"]:]
        return any(e[1] == self._serial for e in pool)

    def _pool_in(self, index: int, found: list[Any], source: int,
                 starts: list[Any] | None = None) -> int:
        """Pool the converged of ``found`` (solved from ``starts`` of point ``source``); their
        iterations."""
        for k, sol in enumerate(found):
            if sol.success:
                self._add(index, sol, source, starts[k] if starts else None)
        return sum(sol.iterations for sol in found)

    def _probe(self, target: np.ndarray, start: Any) -> Any:
        """A free-angle solve from a neighbour's solution (SQP only with ``method = "sqp"``)."""
        d = self.d
        if d.settings.method == "sqp":
            return d.sqp.solve_grid(target, start.u, start.tf, start.statics["alpha0"],
                                    free_alpha=True)
        return d.solve_free(target, start)

    def _from_neighbours(self, index: int, target: np.ndarray) -> tuple[bool, int, int]:
        """Starts from the neighbours' pooled solutions the point has not started from:
        ``(pool changed, iterations, starts)``."""
        changed, iterations, starts = False, 0, 0
        for j in self._neighbours(index):
            for sol, serial, src, same in list(self._pool.get(j, ())):
                # a solution continued from this point with the structure of its start leads
                # back to where it started (6 of 185 such starts changed a pool in a measured
                # batch, none its fastest); one whose structure changed on the way may not
                if (index, serial) in self._tried or (src == index and same):
                    continue
                self._tried.add((index, serial))
                found = self._probe(target, sol)
                iterations += found.iterations
                starts += 1
                if found.success:
                    changed |= self._add(index, found, j, sol)
        return changed, iterations, starts

    def _sweep(self, target: np.ndarray) -> tuple[list[Any], int]:
        from castopt.models.davide_ocp import bearing

        d, n = self.d, self.opt["sweep_angles"]
        beta = bearing(target)
        sols: list[Any] = []
        iterations = 0
        for k in range(n):
            a = beta + (k + 0.5) * 2 * math.pi / n
            if d.in_plane(target, a):
                sols.append(None)
                continue
            s = d.solve_fixed(target, a, guess=d.simulate_seed(target, a, dt=self.opt["seed_dt"]))
            iterations += s.iterations
            sols.append(s if s.success else None)
        tf = np.array([s.tf if s is not None else np.inf for s in sols])
        minima = [i for i in range(n) if np.isfinite(tf[i])
                  and tf[i] <= tf[(i - 1) % n] and tf[i] <= tf[(i + 1) % n]]
        minima.sort(key=lambda i: (tf[i], i))
        return [sols[i] for i in minima[:self.opt["basins"]]], iterations

    # ------------------------------------------------------------------ batch
    def solve_batch(self, points: np.ndarray, indices: np.ndarray,
                    warm_start: bool = True) -> dict[str, np.ndarray]:
        """The forward pass of :class:`BatchWorker` (each point also started from its solved
        neighbours), then the relaxation passes; ``warm_start=False``: cold points only."""
        if not warm_start:
            return super().solve_batch(points, indices, warm_start=False)
        self._reset(indices, points)
        try:
            out = super().solve_batch(points, indices, warm_start=True)
            self._relax(points, indices, out)
        finally:
            self._reset()
        return out

    def _relax(self, points: np.ndarray, indices: np.ndarray, out: dict[str, np.ndarray]) -> None:
        """Relaxation passes; the rows whose fastest solution changed are rewritten in ``out``."""
        from castopt.lut.schema import STATUS_CODE
        from castopt.models.davide import check_target

        rows = {int(i): r for r, i in enumerate(indices)}
        first = {i: self._pool[i][0][1] for i in rows if self._pool.get(i)}
        for p in range(self.opt["relax_passes"]):
            order = list(rows)[::-1] if p % 2 == 0 else list(rows)
            changed = False
            for i in order:
                r = rows[i]
                t0 = time.perf_counter()
                try:
                    target = check_target(self._target(points[r]), self.d.geom)
                except ParameterError:
                    continue
                moved, its, starts = self._from_neighbours(i, target)
                changed |= moved
                out["iterations"][r] += its
                out["basin_count"][r] += starts
                out["solve_time"][r] += time.perf_counter() - t0
            if not changed:
                break
        success = STATUS_CODE[SolveStatus.SUCCESS.value]
        for i, r in rows.items():
            pool = self._pool.get(i)
            if not pool or first.get(i) == pool[0][1]:
                continue
            t0 = time.perf_counter()
            best, _, source, _ = pool[0]
            res = self._result(self._target(points[r]), best, int(out["iterations"][r]),
                               int(out["basin_count"][r]))
            out["iterations"][r] = res["iterations"]
            out["solve_time"][r] += time.perf_counter() - t0
            if not SolveStatus(res["status"]).success and out["status"][r] == success:
                continue  # its refinement failed: the row keeps the checked forward solution
            out["status"][r] = STATUS_CODE[SolveStatus(res["status"]).value]
            out["warm_source"][r] = source
            for spec in self.fields:
                if spec.name in res and spec.name != "status":
                    out[spec.name][r] = np.asarray(res[spec.name], dtype=spec.dtype)

    # ------------------------------------------------------------------ point
    def solve_point(self, point: np.ndarray, warm: Any | None) -> PointResult:
        from castopt.models.davide import check_target

        d = self.d
        target = check_target(self._target(point), d.geom)
        index = self._index.get(tuple(np.asarray(point, dtype=float)), -1)
        source = getattr(warm, "index", -1)
        starts = list(warm) if warm else []
        iterations, tried = 0, len(starts)
        found: list[Any] = []
        if starts:  # the previous point's pool, then the neighbours' (probes)
            found = [self._probe(target, st) for st in starts]
            iterations += self._pool_in(index, found, source, starts)
            self._tried.update((index, serial) for serial in getattr(warm, "serials", ()))
        if index >= 0:
            _, its, n = self._from_neighbours(index, target)
            iterations += its
            tried += n
        if starts and not self._pool.get(index) and d.settings.method == "sqp":
            # no probe converged: the previous point's pool again, IPOPT where the SQP fails
            found = [d.solve_free(target, st) for st in starts]
            iterations += self._pool_in(index, found, source, starts)
            tried += len(starts)
        if not self._pool.get(index):  # the batch's first point, or nothing converged
            starts, its = self._sweep(target)
            found = [d.solve_free(target, st) for st in starts]
            iterations += its + self._pool_in(index, found, -1)
            tried += len(starts)
        pool = self._pool.get(index)
        if not pool:
            status = found[0].status if found else SolveStatus.UNREACHABLE
            self._pool.pop(index, None)
            return PointResult(status=status, iterations=iterations, basin_count=tried)
        res = self._result(target, pool[0][0], iterations, tried)
        if res["status"] is not SolveStatus.SUCCESS:
            self._pool.pop(index, None)
            return res
        res.warm = Pool([e[0] for e in pool], [e[1] for e in pool], index)
        if index < 0:
            self._pool.pop(index, None)
        return res

    def _result(self, target: np.ndarray, best: Any, iterations: int,
                tried: int) -> PointResult:
        """The table row of a converged grid solution (refined with ``refine = true``)."""
        from castopt.models.davide_ocp import bearing, wrap

        d = self.d
        tf = best.tf
        k = self.opt["max_switches"]
        u = best.u
        if self.opt["refine"]:
            refined, _ = d.refine(best)
            iterations += refined.iterations
            if not refined.success:
                return PointResult(status=refined.status, iterations=iterations,
                                   basin_count=tried)
            tf = refined.tf
            times = refined.switching_times()
            lists = [times[name] for name in refined.control_names]
        else:  # level changes of the control grid
            half = 0.5 * d.geom.u_max
            lists = []
            for j in range(3):
                on = u[:, j] > half
                lists.append(best.t[np.flatnonzero(on[1:] != on[:-1]) + 1])
        switches = np.array([padded(v, k) for v in lists])
        counts = np.array([len(v) for v in lists])
        alpha = best.statics["alpha0"]
        return PointResult(status=SolveStatus.SUCCESS, tf=tf, alpha0=alpha,
                           alpha0_relative=wrap(alpha - bearing(target)), x=best.x, u=u,
                           switching_times=switches, n_switches=counts,
                           iterations=iterations, basin_count=tried)


class Pool(list):
    """A point's pooled solutions (fastest first), the next point's warm start: ``serials``
    name them in the batch's pools, ``index`` is the point's flat index."""

    def __init__(self, solutions: list[Any], serials: list[int], index: int) -> None:
        super().__init__(solutions)
        self.serials = tuple(serials)
        self.index = index
