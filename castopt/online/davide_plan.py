"""Tension plans of the DAVIDE closed loop: the program in time, its nominal from the table.

A :class:`Plan` is the program the end-effector flies: ``N`` intervals of a common length ``h``
from ``t0`` (absolute time, the throw at 0), piecewise-constant tensions ``u`` ``(N, 3)``, the
arrival at ``t0 + N h``. The controller asks it for the tensions of the next control periods
(:meth:`Plan.commands`: the average over each period, so that a 1 ms plant flies the plan's
impulses), for the part still ahead at a decision (:meth:`Plan.tail`, its first interval partly
flown) and replaces that part by a corrected one (:meth:`Plan.with_tail`).

The nominal (:meth:`TableSeed.nominal`) is a table entry, the optimum for a grid target turned
by the aim's bearing (the radial symmetry), deformed to reach a goal *state* ``(p, v)``: the
target's predicted position and velocity at the arrival. :func:`solve_goal` is the table-seeded
alternative by the active-set SQP of :mod:`castopt.core.davide_sqp` (the minimum time, with a
goal velocity), kept for the comparison of ``bench/bench_davide_loop.py``: from the table's
corners it converges for fewer aims and takes longer (``docs/davide-closed-loop.md``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from castopt.core.davide_replan import RP_CONVERGED, replan, tail_states
from castopt.core.davide_sqp import SQP_CONVERGED, program_states, sqp_solve
from castopt.errors import ParameterError, TableError
from castopt.lut.davide_seed import check_compatible
from castopt.lut.spec import SPEC_DIR
from castopt.lut.table import LookupTable
from castopt.models.davide import attachment_points, throw_state
from castopt.models.davide_ocp import DavideMinTime, bearing
from castopt.models.davide_sqp import DavideSQP

#: The committed DAVIDE table (radial: distance x height).
DEFAULT_TABLE = SPEC_DIR / "davide.h5"
#: Corners whose relative throwing angles differ by more than this [rad] lie on different
#: branches of the optimum: every corner is tried (as :mod:`castopt.lut.davide_seed` does).
BRANCH_SPREAD = 0.5


@dataclass
class Plan:
    """A tension program in time.

    Attributes
    ----------
    t0
        Start of interval 0 [s] (absolute; the throw is at 0).
    h
        Interval length [s], > 0.
    u
        ``(N, 3)`` tensions [N], each in ``[0, u_max]``.
    alpha0
        Platform angle during the flight [rad] (the attachment points).
    goal
        End state ``(p, v)`` ``(6,)`` the plan reaches (in its model).
    """

    t0: float
    h: float
    u: np.ndarray
    alpha0: float
    goal: np.ndarray
    version: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def N(self) -> int:  # noqa: N802 - the grid's usual name
        """Number of intervals."""
        return int(self.u.shape[0])

    @property
    def arrival(self) -> float:
        """Arrival time [s]: ``t0 + N h``."""
        return self.t0 + self.N * self.h

    def remaining(self, t: float) -> float:
        """Time left to the arrival at ``t`` [s] (0 after it)."""
        return max(0.0, self.arrival - t)

    def commands(self, t: float, dt: float, n: int, u_max: float) -> np.ndarray:
        """Tensions ``(n, 3)`` of the ``n`` periods ``[t + j dt, t + (j + 1) dt]``: the plan's
        average over each period (0 after the arrival), clipped to ``[0, u_max]``."""
        edges = t + dt * np.arange(n + 1)
        cum = self._integral(edges)
        out = np.diff(cum, axis=0) / dt
        return np.clip(out, 0.0, u_max)

    def _integral(self, times: np.ndarray) -> np.ndarray:
        """``int_{t0}^{t} u`` at ``times`` ``(n, 3)`` (constant outside ``[t0, arrival]``)."""
        N, h = self.N, self.h
        tau = np.clip((np.asarray(times, dtype=float) - self.t0) / h, 0.0, N)
        k = np.minimum(np.floor(tau).astype(np.int64), N - 1)
        base = np.vstack([np.zeros((1, 3)), np.cumsum(self.u, axis=0)]) * h
        return base[k] + ((tau - k) * h)[:, None] * self.u[k]

    def tail(self, t: float) -> tuple[int, np.ndarray, np.ndarray] | None:
        """The part ahead at ``t``: ``(k0, weights, z)`` with ``z = (u_k0, ..., u_{N-1}, h)``
        and the intervals' lengths in units of ``h`` (the first partly flown); ``None`` at or
        after the arrival."""
        tau = (t - self.t0) / self.h
        k0 = math.floor(tau)
        frac = k0 + 1 - tau
        if frac < 1e-9:
            k0, frac = k0 + 1, 1.0
        k0 = max(k0, 0) if tau >= 0 else 0
        if tau < 0:
            frac = 1.0
        if k0 >= self.N:
            return None
        M = self.N - k0
        weights = np.ones(M)
        weights[0] = frac
        return k0, weights, np.r_[self.u[k0:].ravel(), self.h]

    def with_tail(self, t: float, k0: int, weights: np.ndarray, z: np.ndarray,
                  goal: np.ndarray) -> Plan:
        """The plan whose part ahead at ``t`` is ``z`` (as :meth:`tail` gives it)."""
        M = self.N - k0
        h = float(z[3 * M])
        u = self.u.copy()
        u[k0:] = np.asarray(z[:3 * M]).reshape(M, 3)
        t0 = t + float(weights[0]) * h - (k0 + 1) * h
        return Plan(t0, h, u, self.alpha0, np.asarray(goal, dtype=float).copy(),
                    self.version + 1)

    def states(self, x0: np.ndarray, t: float, geom: Any) -> tuple[np.ndarray, np.ndarray]:
        """Times and states (nominal model, no disturbance) of the plan's part ahead of ``t``
        from ``x0``: ``(M + 1,)``, ``(M + 1, 6)``."""
        tl = self.tail(t)
        if tl is None:
            return np.array([t]), np.asarray(x0, dtype=float)[None, :]
        k0, w, z = tl
        xs = tail_states(z, w, 1, np.asarray(x0, dtype=float), self.attach(geom.b), geom.m,
                         geom.g, np.zeros(3))
        tt = t + np.concatenate([[0.0], np.cumsum(w)]) * self.h
        return tt, xs

    def attach(self, b: float) -> np.ndarray:
        """Attachment points ``(3, 3)`` (rows) at the plan's platform angle."""
        return np.vstack([np.asarray(a, dtype=float) for a in attachment_points(self.alpha0, b)])


@dataclass
class Nominal:
    """A nominal flight: tensions ``(N, 3)``, minimum time, throwing angle, and how its
    deformation ended (``RP_*`` status of :func:`castopt.core.davide_replan.replan`)."""

    u: np.ndarray
    tf: float
    alpha0: float
    status: int
    iterations: int
    defect: float
    wall_time: float

    @property
    def success(self) -> bool:
        """True when the deformation converged."""
        return self.status == RP_CONVERGED


@dataclass
class GoalSolve:
    """A staged SQP solve towards a goal state (see :func:`solve_goal`)."""

    z: np.ndarray
    status: int
    iterations: int
    defect: float
    wall_time: float
    tf: float
    alpha0: float
    u: np.ndarray

    @property
    def success(self) -> bool:
        """True when the SQP converged."""
        return self.status == SQP_CONVERGED


def solve_goal(sqp: DavideSQP, goal: np.ndarray, u: np.ndarray, tf: float, alpha0: float,
               free_alpha: bool = True) -> GoalSolve:
    """The grid optimum from the throw at ``alpha0`` to the goal *state* ``goal`` ``(6,)``
    near ``(u, tf, alpha0)``: :meth:`DavideSQP.solve_grid` with a goal velocity.

    The start's end state moves to the goal in stages of at most ``stage_step`` (the settings
    of ``sqp``), each but the last solved to ``stage_ctol`` in at most ``stage_iter``
    iterations, as :meth:`DavideSQP.solve_grid` does.
    """
    geom, st = sqp.geom, sqp.settings
    goal = np.asarray(goal, dtype=float).reshape(6)
    prog = sqp.grid_program(free_alpha)
    z = np.r_[np.asarray(u, dtype=float).ravel(), float(tf)]
    if free_alpha:
        z = np.r_[z, float(alpha0)]
    z = np.clip(z, prog.lo, prog.hi)
    xin = np.zeros(6)
    t0 = time.perf_counter()
    start = program_states(z, prog.dur_var, prog.dur_w, prog.u_var, prog.u_fix, prog.substeps,
                           prog.alpha_var, float(alpha0), geom.b, geom.r, geom.omega0, geom.m,
                           geom.g, xin, False)[-1]
    gap = float(np.max(np.abs(start - goal)))
    stages = max(1, math.ceil(gap / st.stage_step)) if math.isfinite(gap) else 1
    total, status, defect = 0, -1, math.inf
    for k in range(1, stages + 1):
        last = k == stages
        gk = goal if last else start + (k / stages) * (goal - start)
        z, _, _, status, it, defect = sqp_solve(
            z, prog.lo, prog.hi, gk, prog.dur_var, prog.dur_w, prog.u_var, prog.u_fix,
            prog.substeps, prog.substeps_h, prog.alpha_var, float(alpha0), geom.b, geom.r,
            geom.omega0, geom.m, geom.g, xin, False, st.bound_tol,
            st.ctol if last else st.stage_ctol, st.gtol if last else st.stage_ctol, st.mtol,
            st.max_iter if last else st.stage_iter)
        total += int(it)
        if not math.isfinite(defect):
            break
    N = sqp.N
    alpha = float(z[-1]) if free_alpha else float(alpha0)
    return GoalSolve(z, int(status), total, float(defect), time.perf_counter() - t0,
                     float(z[3 * N]), alpha, z[:3 * N].reshape(N, 3).copy())


class TableSeed:
    """Nominal plans from the DAVIDE table, by the radial symmetry.

    Parameters
    ----------
    solver
        The ``davide_3d`` problem (robot, grid, SQP) the table was built for.
    table
        A loaded radial DAVIDE table (default: ``lut/davide.h5``).

    Raises
    ------
    TableError
        A table that is not a radial DAVIDE table of ``solver``'s robot and grid.
    """

    def __init__(self, solver: DavideMinTime, table: LookupTable | str | Path | None = None
                 ) -> None:
        if table is None or isinstance(table, str | Path):
            path = Path(table) if table is not None else DEFAULT_TABLE
            if not path.is_file():
                raise TableError(f"{path}: no such DAVIDE table (build it with `castopt lut "
                                 "build davide --out lut/davide.h5`)")
            table = LookupTable.load(path)
        check_compatible(table, solver)
        self.solver = solver
        self.table = table
        self.source = str(table.path)
        self._axes = [np.asarray(a.values, dtype=float) for a in table.axes]
        data = table.data
        self._tf = np.asarray(data["tf"], dtype=float)
        self._u = np.asarray(data["u"], dtype=float)
        self._rel = np.asarray(data["alpha0_relative"], dtype=float)
        self._valid = np.asarray(table.valid, dtype=bool)

    def query_point(self, aim: np.ndarray) -> tuple[np.ndarray, bool]:
        """``(distance, height)`` of ``aim`` clamped into the table's domain, and whether it was
        inside."""
        q = np.array([math.hypot(aim[0], aim[1]), aim[2]])
        lo = np.array([a[0] for a in self._axes])
        hi = np.array([a[-1] for a in self._axes])
        qc = np.clip(q, lo, hi)
        return qc, bool(np.all(qc == q))

    def corners(self, aim: np.ndarray) -> list[int]:
        """Flat indices of the valid corners of the (clamped) grid cell of ``aim``, nearest
        first."""
        q, _ = self.query_point(aim)
        idx = []
        for vals, v in zip(self._axes, q, strict=True):
            i = int(np.clip(np.searchsorted(vals, v) - 1, 0, len(vals) - 2))
            idx.append((i, i + 1))
        spans = [float(v[-1] - v[0]) or 1.0 for v in self._axes]
        out = []
        for i in idx[0]:
            for j in idx[1]:
                flat = int(np.ravel_multi_index((i, j), self.table.grid_shape))
                if self._valid[flat]:
                    pt = np.array([self._axes[0][i], self._axes[1][j]])
                    out.append((float(np.hypot(*((pt - q) / np.asarray(spans)))), flat))
        out.sort()
        return [f for _, f in out]

    def entry_tf(self, aim: np.ndarray) -> float:
        """The minimum time of the nearest valid entry of ``aim``'s cell [s] (NaN: none)."""
        c = self.corners(aim)
        return float(self._tf[c[0]]) if c else math.nan

    def nominal(self, aim: np.ndarray, velocity: np.ndarray, warm: Nominal | None = None, *,
                tf_weight: float = 1e2, penalty: float = 1e10, ctol: float = 1e-9,
                max_iter: int = 20, qp_iter: int = 200) -> tuple[Nominal | None, dict[str, Any]]:
        """The nominal flight from the throw to the goal state ``(aim, velocity)``.

        A table entry (the optimum for a grid target, turned to the aim's bearing: its
        tensions, its minimum time and its throwing angle) is deformed to reach the goal: the
        minimum-deviation program of :func:`castopt.core.davide_replan.replan` from the throw
        state at the entry's angle (tensions and interval length free). The entries tried are
        the corners of the aim's cell (clamped into the table's domain): the nearest one when
        their throwing angles agree, all of them otherwise (the optimum's branch may change in
        the cell), the fastest converged one kept. ``warm``: a previous nominal (a neighbouring
        aim) deformed first. The arrival time is cheap in the deformation (``tf_weight``): the
        nominal's time follows its goal (the closed loop's corrections hold it more firmly).

        Returns the nominal (``None`` when no deformation converged) and a record of the
        entries tried.
        """
        aim = np.asarray(aim, dtype=float)
        goal = np.r_[aim, np.asarray(velocity, dtype=float)]
        _, inside = self.query_point(aim)
        info: dict[str, Any] = {"inside_table": inside, "seeds": []}
        opts = (tf_weight, penalty, ctol, max_iter, qp_iter)
        if warm is not None:
            sol = self._deform(goal, warm.u, warm.tf, warm.alpha0, *opts)
            info["seeds"].append({"seed": "previous", "status": sol.status, "tf": sol.tf,
                                  "iterations": sol.iterations})
            if sol.success:
                return sol, info
        beta = bearing(aim)
        corners = self.corners(aim)
        rel = self._rel[corners] if corners else np.zeros(0)
        spread = float(np.max(np.abs(np.angle(np.exp(1j * (rel - rel[0])))))) if len(rel) \
            else 0.0
        best = None
        for flat in corners:
            if spread <= BRANCH_SPREAD and best is not None:
                break
            sol = self._deform(goal, self._u[flat], float(self._tf[flat]),
                               beta + float(self._rel[flat]), *opts)
            i, j = np.unravel_index(flat, self.table.grid_shape)
            info["seeds"].append({"seed": {"distance": float(self._axes[0][i]),
                                           "height": float(self._axes[1][j])},
                                  "status": sol.status, "tf": sol.tf,
                                  "tf_entry": float(self._tf[flat]),
                                  "iterations": sol.iterations})
            if sol.success and (best is None or sol.tf < best.tf):
                best = sol
        return best, info

    def _deform(self, goal: np.ndarray, u: np.ndarray, tf: float, alpha0: float,
                tf_weight: float, penalty: float, ctol: float, max_iter: int,
                qp_iter: int, restarts: int = 6) -> Nominal:
        """Deform the program ``(u, tf)`` thrown at ``alpha0`` to reach ``goal``. A goal far from
        the entry's (a target moving at 0.5 m/s) may stall the first deformation short of it:
        each restart deforms the last program again (its own reference), up to ``restarts``
        times, until the goal is reached."""
        g = self.solver.geom
        N = u.shape[0]
        zref = np.r_[np.asarray(u, dtype=float).ravel(), tf / N]
        w = np.ones(N)
        attach = np.vstack([np.asarray(a, dtype=float) for a in attachment_points(alpha0, g.b)])
        x0 = np.asarray(throw_state(alpha0, g), dtype=float)
        t0 = time.perf_counter()
        lo = np.r_[np.zeros(3 * N), 1e-4]
        total, st, defect = 0, -1, math.inf
        for _ in range(restarts + 1):
            h = zref[-1]
            wt = np.r_[np.full(3 * N, h), tf_weight * N ** 2]
            hi = np.r_[np.full(3 * N, g.u_max), 4.0 * h]
            z, st, it, d = replan(zref, wt, lo, hi, goal, w, 1, x0, attach, g.m, g.g,
                                  np.zeros(3), penalty, ctol, max_iter, qp_iter)
            total += int(it)
            if not d < defect:  # no progress: stop
                break
            zref, defect = z, d
            if st == RP_CONVERGED:
                break
        return Nominal(zref[:3 * N].reshape(N, 3).copy(), float(zref[3 * N] * N),
                       float(alpha0), int(st), total, float(defect), time.perf_counter() - t0)

    def entry_plan(self, aim: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The nearest valid entry of ``aim``'s cell turned to its bearing: ``(u, tf,
        alpha0)`` (the fallback when no solve converges)."""
        c = self.corners(aim)
        if not c:
            raise ParameterError("aim", f"no valid table entry near {list(aim)}")
        f = c[0]
        return self._u[f].copy(), float(self._tf[f]), bearing(aim) + float(self._rel[f])
