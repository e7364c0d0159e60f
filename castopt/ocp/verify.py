"""Verification of a refined bang-bang solution by the sign of its switching function.

A switching-time solution is optimal for the arc structure it was given, not necessarily for the
problem: a misread structure (e.g. a short singular arc read as a switch) still gives a
stationary point of the switching-time problem. Pontryagin's minimum principle tells them apart.
Along an arc with control ``u``, replacing ``u`` by another admissible value ``v`` on a short
interval ``[t, t + d]`` (a needle variation) changes the cost by ``d * sigma_v(t)`` to first order,
with the *switching function*

    ``sigma_v(t) = lambda(t)' (f(x, v) - f(x, u)) + L(x, v) - L(x, u)``

where ``lambda`` is the costate. At an optimum ``sigma_v(t) >= 0`` for every ``t`` and every
``v``. The costate is read from the multipliers of the switching-time NLP: the multiplier of the
continuity constraint of a shooting segment is the costate at the segment's end (CasADi's
Lagrangian is ``f + lam_g' g``), and the discrete adjoint of the RK4 steps carries it back to every
integration step inside the segment. Since the controls of a bang-bang arc sit at their bounds,
the candidates ``v`` are ``u`` with one control moved to its other bound.

Two measures say whether a wrong sign matters. ``sigma`` relative to its largest magnitude on the
trajectory is blind where the costate is small, e.g. near the end of a horizon with a free final
state (``lambda(tf) = 0``): there a chattering tail (Fuller's problem) hides below any relative
tolerance. So the check also measures, in units of the cost, the first-order gain of the best
needle: ``-sum sigma dt`` over the stretch of consecutive integration steps with ``sigma < 0``
(on one arc, for one control) that gains most. Either measure above its tolerance is a wrong
sign, which the refinement then confirms, or not, by a re-solve.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from castopt.ocp.integrators import as_sx_function, step_function
from castopt.ocp.problem import OptimalControlProblem
from castopt.ocp.solution import Solution


@dataclass(frozen=True)
class SwitchingCheck:
    """Outcome of :func:`check_switching_function`.

    Attributes
    ----------
    ok
        True when no needle variation lowers the cost (``min sigma >= -tol * scale``).
    worst
        The most negative switching-function value found (``>= 0`` when none is negative).
    scale
        Largest ``|sigma|`` over the trajectory (what ``worst`` is compared to).
    t, control, level
        Where the needle to try sits: time, control name, and the level ``v`` it moves to (at
        the worst value, or, when only the gain is above its tolerance, at the most negative
        value of the stretch that gains most).
    gain
        First-order cost gain of the best needle: ``-sum sigma dt`` over the stretch of
        consecutive steps with ``sigma < 0`` (one arc, one control) that gains most; 0 when no
        value is negative.
    """

    ok: bool
    worst: float
    scale: float
    t: float = float("nan")
    control: str = ""
    level: float = float("nan")
    gain: float = 0.0

    @property
    def message(self) -> str:
        """Human-readable verdict."""
        if self.ok:
            return ""
        return (f"switching function has the wrong sign: moving {self.control} to {self.level:g} "
                f"at t = {self.t:.6g} lowers the cost (sigma = {self.worst:.3g}, "
                f"max |sigma| = {self.scale:.3g}, first-order gain {self.gain:.3g}); the arc "
                f"structure is not optimal (singular arc or chattering?)")


def _needle_function(problem: OptimalControlProblem, phase: int, substeps: int) -> ca.Function:
    """``(x, u, v, h, s, p, lam_end) -> (sigma, path_v, x_k, df_k)`` on one segment.

    ``sigma[k]``, ``path_v[k]`` (smallest path-constraint value with control ``v``, ``+inf``
    without path constraints), the state ``x_k`` and ``f(x_k, v) - f(x_k, u)`` (columns) at the
    start of each of the segment's ``substeps`` integration steps.
    """
    pr = problem
    nx, nu, ns, npar = pr.nx, pr.nu, pr.ns, pr.np_
    ph = pr.phases[phase]
    f = as_sx_function(ph.dynamics)
    running = pr.phase_running_cost(phase)
    L = as_sx_function(running) if running is not None else None
    path = as_sx_function(ph.path) if ph.path is not None else None
    step = step_function(ph.dynamics, nx, nu, ns, npar, running, "rk4", 1)
    x0, u, v = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("v", nu)
    h, s, p, lam = ca.SX.sym("h"), ca.SX.sym("s", ns), ca.SX.sym("p", npar), ca.SX.sym("lam", nx)
    dt = h / substeps
    xs = [x0]
    for _ in range(substeps):
        xs.append(step(xs[-1], u, dt, s, p)[0])
    # discrete adjoint: p_k = d/dx_k (q_k + p_{k+1}' x_{k+1}(x_k))
    xk, pn = ca.SX.sym("xk", nx), ca.SX.sym("pn", nx)
    xn, q = step(xk, u, dt, s, p)
    adjoint = ca.Function("adjoint", [xk, pn, u, h, s, p], [ca.gradient(ca.dot(pn, xn) + q, xk)])
    costates: list[ca.SX] = [lam]
    for k in range(substeps - 1, -1, -1):
        costates.append(adjoint(xs[k], costates[-1], u, h, s, p))
    costates = costates[::-1]  # costates[k] at xs[k]
    sig, pv, dfs = [], [], []
    for k in range(substeps):
        dfx = f(xs[k], v, s, p) - f(xs[k], u, s, p)
        dfs.append(dfx)
        val = ca.dot(costates[k], dfx)
        if L is not None:
            val = val + L(xs[k], v, s, p) - L(xs[k], u, s, p)
        sig.append(val)
        pv.append(ca.mmin(path(xs[k], v, s, p)) if path is not None else ca.SX(np.inf))
    return ca.Function("needle", [x0, u, v, h, s, p, lam],
                       [ca.vertcat(*sig), ca.vertcat(*pv), ca.horzcat(*xs[:-1]),
                        ca.horzcat(*dfs)])


def check_switching_function(
    problem: OptimalControlProblem,
    solution: Solution,
    segments: int,
    substeps: int,
    tol: float = 1e-3,
    path_tol: float = 1e-9,
    bound_tol: float = 1e-7,
    cache: dict[tuple, tuple[OptimalControlProblem, ca.Function]] | None = None,
    gain_tol: float = 1e-9,
) -> SwitchingCheck:
    """Check the sign of the switching function of a switching-time solution.

    Parameters
    ----------
    problem
        The problem.
    solution
        A solution of :class:`~castopt.ocp.refine.SwitchingTimeRefinement` (it carries the NLP
        multipliers in ``warm``), with ``segments`` shooting segments per arc of ``substeps`` RK4
        steps each.
    segments, substeps
        The refinement's discretisation.
    tol
        A value below ``-tol * max|sigma|`` is a wrong sign.
    path_tol
        Needles that would violate a path constraint by more than this are not admissible.
    bound_tol
        A state within ``bound_tol * max(max|x|, 1)`` of a bound sits on it; needles that drive
        it outwards are not admissible.
    cache
        Where the per-phase needle functions are kept between calls (keyed by problem, phase
        and ``substeps``); default: built for this call only.
    gain_tol
        A first-order needle gain above ``gain_tol * max(|cost|, 1)`` is a wrong sign, however
        small ``sigma`` is next to ``max|sigma|``.
    """
    lam_g = solution.warm.get("lam_g")
    cont = solution.warm.get("continuity")
    if lam_g is None or cont is None:
        return SwitchingCheck(True, 0.0, 0.0)
    lo, hi = problem.u_bounds
    G, nx = segments, problem.nx
    n_arcs = len(solution.u) // G
    levels = solution.u[::G]
    phases = solution.phase_of_interval[::G]
    durations = np.diff(solution.t)[::G] * G
    s = np.array([solution.statics[v.name] for v in problem.statics], dtype=float)
    par = problem.parameter_vector(solution.parameters)
    xlo, xhi = problem.x_bounds
    xscale = np.maximum(np.max(np.abs(solution.x), axis=0), 1.0)
    funcs = {} if cache is None else cache
    worst = (np.inf, np.nan, "", np.nan)
    best = (0.0, np.nan, np.nan, "", np.nan)  # (gain, sigma, t, control, level) of the best needle
    scale = 0.0
    tf = float(np.sum(durations))
    for a in range(n_arcs):
        if durations[a] <= 1e-9 * tf:  # a zero-length arc is a point of a switch: sigma = 0
            continue
        k = int(phases[a])
        key = (id(problem), k, substeps)
        if key not in funcs:
            funcs[key] = (problem, _needle_function(problem, k, substeps))
        needle = funcs[key][1]
        u = levels[a]
        for j in range(problem.nu):
            if lo[j] == hi[j]:
                continue
            v = u.copy()
            v[j] = lo[j] if abs(u[j] - hi[j]) <= abs(u[j] - lo[j]) else hi[j]
            dt = durations[a] / G / substeps
            run = (0.0, np.inf, np.nan)  # (gain, most negative sigma, its time) of this stretch
            for i in range(G):
                seg = a * G + i
                lam = lam_g[cont[seg]:cont[seg] + nx]
                sig, pv, xk, dfk = needle(solution.x[seg], u, v, durations[a] / G, s, par,
                                            lam)
                sig = np.asarray(sig).reshape(-1)
                xk, dfk = np.asarray(xk), np.asarray(dfk)
                # a needle is admissible if it keeps the path constraints and does not drive a
                # state through a bound it sits on (state-constrained arcs are not checked)
                ok_path = np.asarray(pv).reshape(-1) >= -path_tol
                at_lo = (xk - xlo[:, None] <= bound_tol * xscale[:, None]) & (dfk < 0)
                at_hi = (xhi[:, None] - xk <= bound_tol * xscale[:, None]) & (dfk > 0)
                ok_path &= ~np.any(at_lo | at_hi, axis=0)
                first = 1 if i == 0 else 0  # the arc's start is a switch: sigma = 0 there
                t0 = solution.t[seg]
                for m in range(first, substeps):
                    if not ok_path[m] or not np.isfinite(sig[m]) or sig[m] >= 0.0:
                        run = (0.0, np.inf, np.nan)  # a stretch of sigma < 0 ends here
                    if not ok_path[m] or not np.isfinite(sig[m]):
                        continue
                    scale = max(scale, abs(sig[m]))
                    tm = t0 + m * dt
                    if sig[m] < worst[0]:
                        worst = (float(sig[m]), tm, problem.controls[j], float(v[j]))
                    if sig[m] < 0.0:
                        run = (run[0] - float(sig[m]) * dt,
                               *((float(sig[m]), tm) if sig[m] < run[1] else run[1:]))
                        if run[0] > best[0]:
                            best = (run[0], run[1], run[2], problem.controls[j], float(v[j]))
    if not np.isfinite(worst[0]):
        return SwitchingCheck(True, 0.0, scale)
    if worst[0] < -tol * scale:
        return SwitchingCheck(False, worst[0], scale, worst[1], worst[2], worst[3], best[0])
    if best[0] > gain_tol * max(abs(solution.cost), 1.0):
        return SwitchingCheck(False, best[1], scale, best[2], best[3], best[4], best[0])
    return SwitchingCheck(True, worst[0], scale, worst[1], worst[2], worst[3], best[0])
