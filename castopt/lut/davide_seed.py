"""The global DAVIDE optimum for a new target, seeded from the DAVIDE table.

The table stores the global optimum (throwing angle free) for targets ``(distance, 0, height)``;
by the radial symmetry an entry rotated by the target's bearing ``beta`` is the optimum of the
rotated target (same tensions and ``tf``, throwing angle ``beta + alpha0_relative``). For a
target between grid points the corners of its grid cell, rotated, seed a local solve with the
angle free (:meth:`~castopt.models.davide_ocp.DavideMinTime.solve_free`: with ``solver.method =
"sqp"`` the active-set SQP of :mod:`castopt.models.davide_sqp`, about a millisecond each, and
IPOPT from the same start where it does not converge; with ``"ipopt"`` IPOPT only);
the fastest converged one is refined and checked like
:meth:`~castopt.models.davide_ocp.DavideMinTime.optimise`'s answer. Where the corners' relative
throwing angles agree (one branch of the optimum in the cell) the nearest converged corner is
used; where they differ (the branch changes inside the cell) every corner is tried.

Outside the table's domain, or when no corner converges, the full global search runs and the
result says so (:attr:`SeededResult.source`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from castopt.errors import TableError
from castopt.lut.table import LookupTable
from castopt.models.davide import CONTROL_NAMES, STATE_NAMES, check_target
from castopt.models.davide_ocp import DavideMinTime, DavideResult, bearing
from castopt.ocp import Solution, SolveStatus

#: A coordinate this far (times the axis span) outside the table's axis is on its edge: the
#: distance ``hypot(x, y)`` of a target written as ``(d cos b, d sin b, z)`` misses ``d`` by
#: about an ulp, which must not send a target on the edge to the full search.
EDGE_TOL = 1e-9

#: Largest spread [rad] of the relative throwing angles of a grid cell's corners taken as one
#: branch of the optimum (a branch change jumps by about a radian or more).
BRANCH_SPREAD = 0.3


@dataclass
class SeededResult:
    """A global optimum and where it came from.

    Attributes
    ----------
    result
        The optimum (refined and checked, as :meth:`DavideMinTime.optimise`'s).
    source
        ``"table"`` (seeded from table entries) or ``"global_search"`` (the full search).
    reason
        Why the full search ran (empty when seeded).
    seeds
        ``[{distance, height, tf_entry, status, tf, iterations, method, message}]`` of the
        corners tried (``message`` says when IPOPT solved a seed the SQP did not).
    solve_time_s
        Wall-clock seconds of the solve (seeds, refinement and check; the table is in memory).
    """

    result: DavideResult
    source: str
    reason: str
    seeds: list[dict[str, Any]]
    solve_time_s: float

    def summary(self) -> dict[str, Any]:
        """JSON-able summary: the result's plus the source."""
        return {**self.result.summary(), "source": self.source, "reason": self.reason,
                "seeds": self.seeds, "solve_time_s": self.solve_time_s}


def check_compatible(table: LookupTable, solver: DavideMinTime) -> None:
    """Raise :class:`TableError` unless ``table`` is a radial DAVIDE table of ``solver``'s robot
    and grid (model values and ``N``)."""
    if table.attrs.get("adapter") != "davide" or table.axis_names != ("distance", "height"):
        raise TableError(f"{table.path}: not a radial DAVIDE table (adapter "
                         f"{table.attrs.get('adapter')!r}, axes {list(table.axis_names)})")
    canon = json.loads(table.attrs["problem_canonical"])["values"]
    model = canon["model"]
    g = solver.geom
    mine = {"b": g.b, "r": g.r, "omega0": g.omega0, "m": g.m, "g": g.g, "u_max": g.u_max}
    diff = [k for k, v in mine.items() if not math.isclose(float(model[k]), v, rel_tol=1e-12)]
    if diff:
        raise TableError(f"{table.path}: built for another robot ({', '.join(diff)} differ: "
                         f"table {[model[k] for k in diff]}, problem "
                         f"{[mine[k] for k in diff]})")
    n_table = int(canon["solver"]["N"])
    if n_table != solver.settings.N:
        raise TableError(f"{table.path}: built with solver.N = {n_table}, the problem has "
                         f"{solver.settings.N}")


def _corners(table: LookupTable, q: np.ndarray) -> list[int]:
    """Flat indices of the grid cell's corners around ``q``, nearest first (valid ones)."""
    idx = []
    for a, v in zip(table.axes, q, strict=True):
        vals = np.asarray(a.values, dtype=float)
        if len(vals) == 1:  # a one-point axis: its only value is every cell's corner
            idx.append((0,))
            continue
        i = int(np.clip(np.searchsorted(vals, v) - 1, 0, len(vals) - 2))
        idx.append((i, i + 1))
    spans = [float(a.values[-1] - a.values[0]) or 1.0 for a in table.axes]
    out = []
    for i in idx[0]:
        for j in idx[1]:
            flat = int(np.ravel_multi_index((i, j), table.grid_shape))
            if table.valid[flat]:
                pt = np.array([table.axes[0].values[i], table.axes[1].values[j]])
                d = float(np.hypot(*((pt - q) / np.asarray(spans))))
                out.append((d, flat))
    out.sort()
    return [f for _, f in out]


def rotated_entry(table: LookupTable, flat: int, target: np.ndarray) -> Solution:
    """Table entry ``flat`` rotated by the bearing of ``target``: a warm start for it.

    The entry is the grid optimum of ``(distance, 0, height)``; turned about the rotation axis
    by ``beta`` its states turn with it (positions and velocities), its tensions and ``tf``
    stay, its throwing angle is ``beta + alpha0_relative``.
    """
    data = table.data
    beta = bearing(target)
    c, s = math.cos(beta), math.sin(beta)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    x = np.asarray(data["x"][flat], dtype=float)
    x = np.hstack([x[:, :3] @ rot.T, x[:, 3:] @ rot.T])
    u = np.asarray(data["u"][flat], dtype=float)
    tf = float(data["tf"][flat])
    n = len(u)
    return Solution(
        problem="davide_3d", status=SolveStatus.SUCCESS, return_status="table entry", tf=tf,
        t=np.linspace(0.0, tf, n + 1), x=x, u=u, phase_of_interval=np.zeros(n, dtype=int),
        phase_durations=np.array([tf]),
        statics={"alpha0": beta + float(data["alpha0_relative"][flat])},
        parameters={"target": np.asarray(target, dtype=float)}, cost=tf, iterations=0,
        wall_time=0.0, max_violation=0.0, state_names=STATE_NAMES,
        control_names=CONTROL_NAMES, method=f"table entry {int(flat)}")


def optimum_from_table(solver: DavideMinTime, table: LookupTable,
                       target: np.ndarray) -> SeededResult:
    """Global minimum time (angle free) for ``target``, seeded from ``table``.

    Parameters
    ----------
    solver
        The problem (its robot and grid must be the table's: :func:`check_compatible`).
    table
        A loaded radial DAVIDE table.
    target
        Target position (3,) [m].

    Returns
    -------
    SeededResult
        The refined optimum, with ``source = "global_search"`` and the reason when the table
        could not seed it (a target :meth:`DavideMinTime.out_of_reach` refuses: its
        ``unreachable`` result, nothing solved).
    """
    check_compatible(table, solver)
    target = check_target(target, solver.geom)
    t0 = time.perf_counter()
    why = solver.out_of_reach(target)
    if why:  # nothing to seed: the search's own refusal (nothing is solved)
        return SeededResult(solver.optimise(target), "global_search", why, [],
                            time.perf_counter() - t0)
    q = np.array([math.hypot(target[0], target[1]), target[2]])
    outside = []
    for k, (a, v) in enumerate(zip(table.axes, q, strict=True)):
        lo, hi = float(a.values[0]), float(a.values[-1])
        tol = EDGE_TOL * max(hi - lo, 1.0)
        if lo - tol <= v <= hi + tol:
            q[k] = min(max(v, lo), hi)  # on the edge: the edge
        else:
            outside.append(f"{a.name} = {v:.12g} {a.unit} not in [{lo:.12g}, {hi:.12g}]")
    seeds: list[dict[str, Any]] = []
    if outside:
        reason = "outside the table's domain (" + "; ".join(outside) + "): full global search"
        return SeededResult(solver.optimise(target), "global_search", reason, seeds,
                            time.perf_counter() - t0)
    best = None
    data = table.data
    corners = _corners(table, q)
    rel = np.array([float(data["alpha0_relative"][f]) for f in corners])
    # one branch in the cell (its corners' relative throwing angles agree): the nearest corner
    # suffices; a branch change inside the cell: every corner, the fastest answer kept
    spread = float(np.max(np.abs(np.angle(np.exp(1j * (rel - rel[0])))))) if len(rel) else 0.0
    one_branch = spread <= BRANCH_SPREAD
    for flat in corners:
        if one_branch and best is not None:
            break
        i, j = np.unravel_index(flat, table.grid_shape)
        # the problem's own warm solve (solver.method: the SQP, IPOPT from the same start when
        # it does not converge, saying so in the message; or IPOPT only)
        sol = solver.solve_free(target, rotated_entry(table, flat, target))
        seeds.append({"distance": float(table.axes[0].values[i]),
                      "height": float(table.axes[1].values[j]),
                      "tf_entry": float(data["tf"][flat]), "status": sol.status.value,
                      "tf": sol.tf, "iterations": sol.iterations, "method": sol.method,
                      "message": sol.message})
        if sol.success and (best is None or sol.tf < best.tf):
            best = sol
    if best is None:
        reason = (f"no seed from the {len(seeds)} corners of the grid cell converged "
                  f"({', '.join(s['status'] for s in seeds)}): full global search" if seeds
                  else "no corner of the grid cell has a valid entry (their points failed in "
                       "the table's build): full global search")
        return SeededResult(solver.optimise(target), "global_search", reason, seeds,
                            time.perf_counter() - t0)
    result = solver.finish(target, best)
    return SeededResult(result, "table", "", seeds, time.perf_counter() - t0)
