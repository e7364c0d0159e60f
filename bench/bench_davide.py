"""DAVIDE 3D minimum time: a sweep of 50 targets through one built NLP vs rockit.

Three ways to solve the same problem (Eq. 12, ``min tf``, throw state at a fixed throwing angle,
rest at the target, ``0 <= u_i <= u_max``), all with multiple shooting, N = 40 intervals, one RK4
step per interval, the same IPOPT settings (``expand``, tol) and the same first guess (a simulated
flight):

* castopt: ``DavideMinTime.nlp`` built once, the target an NLP parameter, each target
  warm-started (primal and dual) from its neighbour's solution;
* rockit rebuilt: a new ``rockit.Ocp`` per target, as a script written per target would do, with
  the previous target's solution as its initial trajectory;
* rockit parametric: one ``rockit.Ocp`` with ``ocp.parameter`` for the target, ``set_value`` and
  ``set_initial`` (the previous solution, rockit's documented practice for repeated solves) per
  target.

Per-target wall time includes everything a user waits for (build, for rebuilt rockit).
"""

from __future__ import annotations

import math
import time
from typing import Any

import casadi as ca
import numpy as np
from _common import distribution, write_results

from castopt.models.davide import DavideGeometry, throw_state
from castopt.models.davide_ocp import DavideMinTime, SolverSettings

ALPHA0 = 5.4          # rad, fixed throwing angle (near the optimum for these targets)
N = 40


#: Target distances of the sweep. On 1.3-1.7 m the optimum changes switching structure at a few
#: targets, where a primal-dual warm start (castopt) and a primal-only restart (rockit) can end in
#: different local optima (tf differing by up to 1.7e-3 s, measured with --quick on that range);
#: on 1.6-1.7 m the optimum is one smooth branch, so all three must agree.
DISTANCES = (1.6, 1.7)


def targets(n: int) -> np.ndarray:
    """``n`` targets on a segment of distances ``DISTANCES`` at bearing 0, throw height."""
    d = np.linspace(*DISTANCES, n)
    return np.column_stack([d, np.zeros(n), np.zeros(n)])


def build_rockit(geom: DavideGeometry, attach: np.ndarray, tol: float,
                 target: np.ndarray | None) -> dict[str, Any]:
    """The problem in rockit; ``target=None`` makes the target an ``ocp.parameter``."""
    import rockit

    ocp = rockit.Ocp(T=rockit.FreeTime(1.0))
    p = ocp.state(3)
    v = ocp.state(3)
    u = ocp.control(3)
    acc = -ca.vertcat(0, 0, geom.g)
    for i in range(3):
        d = p - ca.DM(attach[i])
        acc = acc - u[i] * d / ca.norm_2(d) / geom.m
    ocp.set_der(p, v)
    ocp.set_der(v, acc)
    x0 = throw_state(ALPHA0, geom)
    tgt = ocp.parameter(3) if target is None else ca.DM(target)
    ocp.subject_to(ocp.at_t0(p) == ca.DM(x0[:3]))
    ocp.subject_to(ocp.at_t0(v) == ca.DM(x0[3:]))
    ocp.subject_to(ocp.at_tf(p) == tgt)
    ocp.subject_to(ocp.at_tf(v) == 0)
    ocp.subject_to(0 <= (u <= geom.u_max))
    ocp.subject_to(1e-3 <= (ocp.T <= 10.0))
    ocp.add_objective(ocp.T)
    ocp.solver("ipopt", {"expand": True, "print_time": False, "ipopt.print_level": 0,
                         "ipopt.sb": "yes", "ipopt.tol": tol, "ipopt.max_iter": 500,
                         "ipopt.constr_viol_tol": 1e-9})
    ocp.method(rockit.MultipleShooting(N=N, M=1, intg="rk"))
    return {"ocp": ocp, "p": p, "v": v, "u": u, "target": tgt}


def set_guess(r: dict[str, Any], guess: dict[str, np.ndarray]) -> None:
    """Initial trajectory for rockit: states on the N + 1 nodes, controls on N intervals, T."""
    ocp = r["ocp"]
    ocp.set_initial(r["p"], guess["x"][:, :3].T)
    ocp.set_initial(r["v"], guess["x"][:, 3:].T)
    ocp.set_initial(r["u"], guess["u"].T)
    ocp.set_initial(ocp.T, guess["tf"])


def rockit_solution(r: dict[str, Any], sol: Any) -> dict[str, Any]:
    """tf, node states, controls and iterations of a rockit solution."""
    ocp = r["ocp"]
    _, pv = sol.sample(r["p"], grid="control")
    _, vv = sol.sample(r["v"], grid="control")
    _, uu = sol.sample(r["u"], grid="control")
    stats = sol.stats  # a property in rockit
    return {"tf": float(sol.value(ocp.T)), "x": np.hstack([pv, vv]), "u": uu[:-1],
            "iterations": int(stats.get("iter_count", -1)),
            "status": str(stats.get("return_status", ""))}


def main(quick: bool = False) -> None:
    """Run the sweep three ways and write ``bench/results/davide.md`` / ``.json``."""
    n = 12 if quick else 50
    geom = DavideGeometry(g=0.0)
    tol = 1e-9
    solver = DavideMinTime(geom, SolverSettings(N=N, substeps=1, tol=tol))
    tg = targets(n)
    attach = solver.attachments(ALPHA0)

    # castopt: build once (timed separately), cold first target from a simulated flight
    t0 = time.perf_counter()
    nlp = solver.nlp
    nlp.built.solver(warm=False)
    nlp.built.solver(warm=True)
    build_castopt = time.perf_counter() - t0
    seed = solver.simulate_seed(tg[0], ALPHA0)
    c_tf, c_time, c_it, c_status = [], [], [], []
    prev = None
    first_guess: dict[str, np.ndarray] | None = None
    for k in range(n):
        t0 = time.perf_counter()
        sol = (solver.solve_fixed(tg[k], ALPHA0, guess=seed) if prev is None
               else solver.solve_fixed(tg[k], ALPHA0, warm=prev))
        c_time.append(time.perf_counter() - t0)
        c_tf.append(sol.tf)
        c_it.append(sol.iterations)
        c_status.append(sol.status.value)
        if k == 0:
            w0 = nlp.initial_guess(np.asarray(tg[0]), seed)
            T, X, U, _ = nlp.layout.split(w0)
            first_guess = {"x": X, "u": U, "tf": float(np.sum(T))}
        prev = sol if sol.success else None
        if prev is None:
            seed = solver.simulate_seed(tg[k], ALPHA0)
    assert first_guess is not None

    def rockit_chain(problem_for):
        """Solve the targets in order, each warm-started from the last success; the time of
        each includes ``problem_for(k)`` (a build, or setting the target parameter)."""
        tfs, times, its = [], [], []
        guess = first_guess
        for k in range(n):
            t0 = time.perf_counter()
            r = problem_for(k)
            set_guess(r, guess)
            try:
                rs = rockit_solution(r, r["ocp"].solve())
            except RuntimeError:
                rs = {"tf": math.nan, "iterations": -1, "status": "failed"}
            times.append(time.perf_counter() - t0)
            tfs.append(rs["tf"])
            its.append(rs["iterations"])
            if "x" in rs:
                guess = rs
        return tfs, times, its

    # rockit rebuilt per target
    r_tf, r_time, r_it = rockit_chain(lambda k: build_rockit(geom, attach, tol, tg[k]))

    # rockit parametric
    t0 = time.perf_counter()
    rp = build_rockit(geom, attach, tol, None)
    build_param = time.perf_counter() - t0

    def parametric(k):
        rp["ocp"].set_value(rp["target"], ca.DM(tg[k]))
        return rp

    p_tf, p_time, p_it = rockit_chain(parametric)

    c_tf_a, r_tf_a, p_tf_a = map(np.array, (c_tf, r_tf, p_tf))
    dev_r = float(np.nanmax(np.abs(c_tf_a - r_tf_a)))
    dev_p = float(np.nanmax(np.abs(c_tf_a - p_tf_a)))
    per_c = [t for t in c_time[1:]]  # warm-started solves (the first one is cold)
    ratio_param = np.array(p_time) / np.array(c_time)
    ratio_rebuilt = np.array(r_time) / np.array(c_time)
    rows = []
    for k in range(n):
        rows.append([k, f"{tg[k][0]:.4f}", f"{c_tf[k]:.9f}", f"{p_tf[k]:.9f}", f"{r_tf[k]:.9f}",
                     c_it[k], p_it[k], r_it[k], f"{c_time[k] * 1e3:.1f}",
                     f"{p_time[k] * 1e3:.1f}", f"{r_time[k] * 1e3:.1f}", c_status[k]])
    med_c = float(np.median(c_time))
    figures = {
        "targets": n,
        "castopt_build_s": {"value": build_castopt, "unit": "s"},
        "rockit_parametric_build_s": {"value": build_param, "unit": "s"},
        "castopt_per_target_s": {"value": distribution(c_time), "unit": "s"},
        "castopt_warm_per_target_s": {"value": distribution(per_c), "unit": "s"},
        "rockit_parametric_per_target_s": {"value": distribution(p_time), "unit": "s"},
        "rockit_rebuilt_per_target_s": {"value": distribution(r_time), "unit": "s"},
        "ratio_parametric_over_castopt_median": float(np.median(p_time)) / med_c,
        "ratio_rebuilt_over_castopt_median": float(np.median(r_time)) / med_c,
        "ratio_parametric_over_castopt_total": float(np.sum(p_time)) / float(np.sum(c_time)),
        "ratio_rebuilt_over_castopt_total": float(np.sum(r_time)) / float(np.sum(c_time)),
        "ratio_parametric_per_target_min": float(np.min(ratio_param)),
        "ratio_rebuilt_per_target_min": float(np.min(ratio_rebuilt)),
        "max_tf_deviation_rebuilt_s": dev_r,
        "max_tf_deviation_parametric_s": dev_p,
        "castopt_all_success": all(s == "success" for s in c_status),
        "iterations_median": {"castopt": float(np.median(c_it)),
                              "rockit_parametric": float(np.median(p_it)),
                              "rockit_rebuilt": float(np.median(r_it))},
    }
    notes = f"""
Same problem three ways: multiple shooting N = {N}, RK4 with one step per interval, IPOPT tol
{tol:g}, expand, throwing angle fixed at {ALPHA0} rad, g = 0, targets at distances
{DISTANCES[0]}-{DISTANCES[1]} m.
castopt: one NLP built once ({build_castopt:.2f} s, not in the per-target times), each target
warm-started (primal + dual) from its neighbour. rockit rebuilt: a new Ocp per target (build in the
time), initial trajectory = previous solution. rockit parametric: one Ocp ({build_param:.2f} s
build), `set_value` + `set_initial` (previous solution) per target.
Median per-target ratio: parametric/castopt = {figures['ratio_parametric_over_castopt_median']:.2f},
rebuilt/castopt = {figures['ratio_rebuilt_over_castopt_median']:.2f}; totals
{figures['ratio_parametric_over_castopt_total']:.2f} and
{figures['ratio_rebuilt_over_castopt_total']:.2f}. Largest |tf difference|: {dev_p:.2e} s
(parametric), {dev_r:.2e} s (rebuilt). Median IPOPT iterations castopt / parametric / rebuilt:
{np.median(c_it):.0f} / {np.median(p_it):.0f} / {np.median(r_it):.0f}.
"""
    write_results("davide", "DAVIDE 3D: 50-target sweep, castopt vs rockit",
                  ["k", "distance m", "tf castopt", "tf rockit param", "tf rockit rebuilt",
                   "it c", "it p", "it r", "ms c", "ms p", "ms r", "status"],
                  rows, figures, notes)
    print(notes)


if __name__ == "__main__":
    main()
