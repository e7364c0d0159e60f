"""The DAVIDE table (Sec. III-B): minimum time with the optimal throwing angle over targets.

**Radial symmetry.** The platform turns about the vertical axis ``z`` and gravity is along
``-z``: rotating a target by ``phi`` about ``z`` rotates the optimal trajectory by ``phi`` and
adds ``phi`` to the optimal throwing angle, with the same tensions and ``tf``. The default table
(axes ``distance``, ``height``) therefore stores targets ``(distance, 0, height)`` only; a query
``(x, y, z)`` is mapped to ``(hypot(x, y), z)`` and the entry rotated back by
``phi = atan2(y, x)``. Axes ``x``, ``y``, ``z`` give a full 3D grid (no rotation).

**Solve per point.** The throwing angle is not convex: the first point of every batch sweeps
``sweep_angles`` fixed angles relative to the target bearing (each seeded by a simulated flight)
and starts a free-angle solve from each of the ``basins`` best local minima of that sweep. Every
later point of the batch continues each of these basins from the previous point's solution
(warm start) and keeps the fastest; if every continuation fails it sweeps again. ``refine = true``
adds the bang-bang switching-time refinement and its independent check (exact switching times,
about a minute per point); by default the multiple-shooting solution is stored and the switching
times are those of its control grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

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
    version = 1
    problem_kinds = ("davide_3d",)
    AXES = RADIAL
    ALT_AXES = (CARTESIAN,)
    OPTIONS: ClassVar[dict[str, Field]] = {
        "sweep_angles": Field("int", 8, lower=2, upper=256,
                              doc="fixed throwing angles of a batch's first sweep"),
        "basins": Field("int", 2, lower=1, upper=8,
                        doc="sweep minima continued along the batch"),
        "seed_dt": Field("float", 0.04, lower=1e-3, upper=0.2, unit="s",
                         doc="step of the simulated flights seeding the sweep"),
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
            FieldSpec("basin_count", (), "i4", "", "throwing-angle basins tried",
                      interpolate=False),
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
    """Builds the DAVIDE NLP once; continues throwing-angle basins along a batch."""

    def __init__(self, adapter: DavideTable) -> None:
        super().__init__(adapter)
        from castopt.models.davide_ocp import DavideMinTime

        self.d = DavideMinTime.from_file(adapter.problem)
        self.opt = adapter.options
        self.radial = adapter.radial

    def _target(self, point: np.ndarray) -> np.ndarray:
        if self.radial:
            return np.array([float(point[0]), 0.0, float(point[1])])
        return np.asarray(point, dtype=float)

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

    def solve_point(self, point: np.ndarray, warm: Any | None) -> PointResult:
        from castopt.models.davide import check_target
        from castopt.models.davide_ocp import bearing, wrap

        d = self.d
        target = check_target(self._target(point), d.geom)
        iterations = 0
        starts = list(warm) if warm else []
        if not starts:
            starts, iterations = self._sweep(target)
        found = [d.solve_free(target, st) for st in starts]
        iterations += sum(s.iterations for s in found)
        ok = [s for s in found if s.success]
        if not ok and warm:
            starts, it = self._sweep(target)
            iterations += it
            found = [d.solve_free(target, st) for st in starts]
            iterations += sum(s.iterations for s in found)
            ok = [s for s in found if s.success]
        if not ok:
            status = found[0].status if found else SolveStatus.UNREACHABLE
            return PointResult(status=status, iterations=iterations,
                               basin_count=len(starts))
        best = min(ok, key=lambda s: s.tf)
        tf = best.tf
        k = self.opt["max_switches"]
        u = best.u
        if self.opt["refine"]:
            refined, _ = d.refine(best)
            iterations += refined.iterations
            if not refined.success:
                return PointResult(status=refined.status, iterations=iterations,
                                   basin_count=len(starts))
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
        res = PointResult(status=SolveStatus.SUCCESS, tf=tf, alpha0=alpha,
                          alpha0_relative=wrap(alpha - bearing(target)), x=best.x, u=u,
                          switching_times=switches, n_switches=counts,
                          iterations=iterations, basin_count=len(starts))
        res.warm = ok
        return res
