"""The global DAVIDE optimum for a new target, seeded from the DAVIDE table.

The table stores the global optimum (throwing angle free) for targets ``(distance, 0, height)``;
by the radial symmetry an entry rotated by the target's bearing ``beta`` is the optimum of the
rotated target (same tensions and ``tf``, throwing angle ``beta + alpha0_relative``). For a
target between grid points the corners of its grid cell, rotated, seed a local solve with the
angle free (the active-set SQP of :mod:`castopt.models.davide_sqp`, about a millisecond each);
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
from castopt.models.davide import check_target
from castopt.models.davide_ocp import DavideMinTime, DavideResult, bearing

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
        ``[{distance, height, tf_entry, status, tf}]`` of the corners tried.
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
        could not seed it.
    """
    check_compatible(table, solver)
    target = check_target(target, solver.geom)
    t0 = time.perf_counter()
    q = np.array([math.hypot(target[0], target[1]), target[2]])
    outside = [f"{a.name} = {v:.6g} {a.unit} not in [{a.values[0]:.6g}, {a.values[-1]:.6g}]"
               for a, v in zip(table.axes, q, strict=True)
               if not a.values[0] <= v <= a.values[-1]]
    seeds: list[dict[str, Any]] = []
    if outside:
        reason = "outside the table's domain (" + "; ".join(outside) + "): full global search"
        return SeededResult(solver.optimise(target), "global_search", reason, seeds,
                            time.perf_counter() - t0)
    beta = bearing(target)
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
        alpha = beta + float(data["alpha0_relative"][flat])
        sol = solver.sqp.solve_grid(target, data["u"][flat], float(data["tf"][flat]), alpha,
                                    free_alpha=True)
        seeds.append({"distance": float(table.axes[0].values[i]),
                      "height": float(table.axes[1].values[j]),
                      "tf_entry": float(data["tf"][flat]), "status": sol.status.value,
                      "tf": sol.tf, "iterations": sol.iterations})
        if sol.success and (best is None or sol.tf < best.tf):
            best = sol
    if best is None:
        reason = (f"no seed from the {len(seeds)} corners of the grid cell converged "
                  f"({', '.join(s['status'] for s in seeds) or 'no valid corner'}): full "
                  "global search")
        return SeededResult(solver.optimise(target), "global_search", reason, seeds,
                            time.perf_counter() - t0)
    result = solver.finish(target, best)
    return SeededResult(result, "table", "", seeds, time.perf_counter() - t0)
