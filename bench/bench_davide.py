"""DAVIDE 3D minimum time: a sweep of 50 targets through castopt's built NLP vs the baselines.

Ways to solve the same problem (Eq. 12, ``min tf``, throw state at a fixed throwing angle,
rest at the target, ``0 <= u_i <= u_max``), all with multiple shooting, N = 40 intervals, one RK4
step per interval, the same IPOPT settings (``expand``, tol) and the same first guess (a simulated
flight):

* castopt (``method = "sqp"``, the default): ``DavideMinTime.solve_fixed`` warm-started from
  its neighbour's solution by the active-set SQP of :mod:`castopt.models.davide_sqp` (the same
  NLP with the states eliminated; its bang-bang tensions end exactly on their bounds);
* castopt (``method = "ipopt"``): ``DavideMinTime.nlp`` built once, the target an NLP
  parameter, each target warm-started (primal and dual) from its neighbour's solution;
* rockit rebuilt: a new ``rockit.Ocp`` per target, as a script written per target would do, with
  the previous target's solution as its initial trajectory;
* rockit parametric: one ``rockit.Ocp`` with ``ocp.parameter`` for the target, ``set_value`` and
  ``set_initial`` (the previous solution, rockit's documented practice for repeated solves) per
  target;
* the expert raw ``casadi.nlpsol`` over SX (:class:`baselines.DavideExpert`), built once, the
  target a parameter, each target warm-started from the previous solution: primal and dual, or
  primal only; and primal-dual at ``tol = 1e-12`` (the accuracy reference: IPOPT at the
  benchmark's ``tol`` stops with the tensions about 1e-6 N inside their bounds, which leaves its
  ``tf`` about 1e-8 s above the NLP's optimum);
* rockit's fast path: one ``rockit.Ocp`` exported once with ``ocp.to_function`` (inputs: target
  and the previous solution as initial trajectory), with IPOPT, and with FATROP (time scale as a
  state).

Per-target wall time includes everything a user waits for (build, for rebuilt rockit).
"""

from __future__ import annotations

import math
import time
from typing import Any

import casadi as ca
import numpy as np
from _common import count_successes, distribution, load_note, strongest, way_rows, write_results
from baselines import DavideExpert, DavideRockitFunction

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
    """Run the sweep every way and write ``bench/results/davide.md`` / ``.json``."""
    n = 12 if quick else 50
    load0 = load_note()
    geom = DavideGeometry(g=0.0)
    tol = 1e-9
    solver = DavideMinTime(geom, SolverSettings(N=N, substeps=1, tol=tol, method="sqp"))
    solver_ip = DavideMinTime(geom, SolverSettings(N=N, substeps=1, tol=tol, method="ipopt"))
    tg = targets(n)
    attach = solver.attachments(ALPHA0)

    # every fast way built once (builds timed separately), then the sweeps interleaved target
    # by target (castopt, expert, rockit functions in turn) so that a change of the machine's
    # load during the run hits them alike; the slow rockit Ocp ways run after
    t0 = time.perf_counter()
    nlp = solver.nlp
    nlp.built.solver(warm=False)
    nlp.built.solver(warm=True)
    build_castopt = time.perf_counter() - t0
    solver_ip.nlp.built.solver(warm=False)
    solver_ip.nlp.built.solver(warm=True)
    seed = solver.simulate_seed(tg[0], ALPHA0)
    w0 = nlp.initial_guess(np.asarray(tg[0]), seed)
    T, X, U, _ = nlp.layout.split(w0)
    first_guess = {"x": X, "u": U, "tf": float(np.sum(T))}
    x0 = throw_state(ALPHA0, geom)
    st = solver.settings
    t0 = time.perf_counter()
    expert = DavideExpert(x0, attach, geom.m, geom.g, geom.u_max, N, tol, (1e-3, st.tf_max),
                          max_iter=st.max_iter)
    build_expert = time.perf_counter() - t0
    tight = DavideExpert(x0, attach, geom.m, geom.g, geom.u_max, N, 1e-12, (1e-3, st.tf_max),
                         max_iter=st.max_iter)
    w_first = expert.pack(first_guess["tf"], first_guess["x"], first_guess["u"])
    fns, fn_results = {}, {}
    for method in ("ipopt", "fatrop"):
        t0 = time.perf_counter()
        try:
            fns[method] = DavideRockitFunction(x0, attach, geom.m, geom.g, geom.u_max, N, tol,
                                               (1e-3, st.tf_max), method=method,
                                               max_iter=st.max_iter)
        except RuntimeError as exc:
            fn_results[method] = {"error": str(exc).splitlines()[-1][:200]}
            continue
        fn_results[method] = {"tf": [], "time": [], "ok": [],
                              "build_s": time.perf_counter() - t0}

    c_tf, c_time, c_it, c_status = [], [], [], []
    i_tf, i_time, i_it, i_status = [], [], [], []
    c_msg: list[str] = []

    def castopt_chain(sv, tfs, times, its, stats, msgs=None):
        prev, sd = None, seed
        for k in range(n):
            t0 = time.perf_counter()
            sol = (sv.solve_fixed(tg[k], ALPHA0, guess=sd) if prev is None
                   else sv.solve_fixed(tg[k], ALPHA0, warm=prev))
            times.append(time.perf_counter() - t0)
            tfs.append(sol.tf)
            its.append(sol.iterations)
            stats.append(sol.status.value)
            if msgs is not None:
                msgs.append(sol.message)
            prev = sol if sol.success else None
            if prev is None and k + 1 < n:
                sd = sv.simulate_seed(tg[k + 1], ALPHA0)
            yield

    chains = {True: ([], [], [], []), False: ([], [], [], [])}

    chains["tight"] = ([], [], [], [])

    def expert_chain(dual: bool | str):
        tfs, times, its, oks = chains[dual]
        ex = tight if dual == "tight" else expert
        prev = None
        for k in range(n):
            if prev is None:
                r = ex.solve(tg[k], w_first)
            elif dual:
                r = ex.solve(tg[k], prev.w, prev.lam_x, prev.lam_g)
            else:
                r = ex.solve(tg[k], prev.w)
            tfs.append(r.value if r.success else math.nan)
            times.append(r.seconds)
            its.append(r.iterations)
            oks.append(r.success)
            prev = r if r.success else prev
            yield

    def fn_chain(method: str):
        fr, fn = fn_results[method], fns[method]
        g_tf, g_x, g_u = first_guess["tf"], first_guess["x"], first_guess["u"]
        for k in range(n):
            tf_k, status, dt, Xk, Uk = fn.solve(tg[k], g_tf, g_x, g_u)
            fr["tf"].append(tf_k)
            fr["time"].append(dt)
            fr["ok"].append(status == "success")
            if status == "success":
                g_tf, g_x, g_u = tf_k, Xk, Uk
            yield

    running = [castopt_chain(solver, c_tf, c_time, c_it, c_status, c_msg),
               castopt_chain(solver_ip, i_tf, i_time, i_it, i_status), expert_chain(True),
               expert_chain(False), expert_chain("tight")] + \
        [fn_chain(m) for m in fns]
    for _ in range(n):
        for chain in running:
            next(chain)
    e_tf, e_time, e_it, e_ok = chains[True]
    ep_tf, ep_time, ep_it, ep_ok = chains[False]
    t_tf, t_time, t_it, t_ok = chains["tight"]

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

    CAST = "castopt DavideMinTime.solve_fixed chain, active-set SQP (method sqp)"
    CIP = "castopt DavideMinTime.solve_fixed chain, IPOPT primal-dual warm (method ipopt)"
    EXP = "expert raw nlpsol (SX, target parameter), primal-dual warm"
    TIGHT = "expert raw nlpsol, primal-dual warm, tol 1e-12 (accuracy reference)"
    EXPP = "expert raw nlpsol, primal warm only"
    FN = "rockit ocp.to_function (IPOPT), previous solution as guess"
    FAT = "rockit ocp.to_function (FATROP, time-scale state), previous solution as guess"
    PAR = "rockit parametric Ocp, set_value + set_initial + solve"
    REB = "rockit Ocp rebuilt per target"
    per = {CAST: (c_tf, c_time, [s == "success" for s in c_status]),
           CIP: (i_tf, i_time, [s == "success" for s in i_status]),
           EXP: (e_tf, e_time, e_ok), EXPP: (ep_tf, ep_time, ep_ok),
           TIGHT: (t_tf, t_time, t_ok),
           PAR: (p_tf, p_time, [math.isfinite(t) for t in p_tf]),
           REB: (r_tf, r_time, [math.isfinite(t) for t in r_tf])}
    for key, method in ((FN, "ipopt"), (FAT, "fatrop")):
        if "tf" in fn_results[method]:
            fr = fn_results[method]
            per[key] = (fr["tf"], fr["time"], fr["ok"])
    # the summary: the warm-started targets 1..n-1 (target 0 is a cold solve for every way)
    ways = {k: {"seconds": list(v[1][1:]), "ok": list(v[2][1:])} for k, v in per.items()}
    baselines = [k for k in per if k not in (CAST, CIP)]
    best = strongest(ways, baselines)
    med = {k: float(np.median(w["seconds"])) for k, w in ways.items()}
    ratio_best = med[best] / med[CAST]
    ratio_expert = med[EXP] / med[CAST]
    ratio_tight = med[TIGHT] / med[CAST]
    ratio_ipopt = med[CIP] / med[CAST]
    fallbacks = sum(1 for m in c_msg[1:] if "solved by IPOPT" in m)
    ratio_fn = med[FN] / med[CAST] if FN in med else math.nan
    c_arr = np.array(c_tf, dtype=float)
    # over the warm targets 1..n-1 (target 0 is a cold IPOPT solve for castopt too)
    dev = {k: float(np.nanmax(np.abs(np.array(v[0], dtype=float)[1:] - c_arr[1:])))
           for k, v in per.items() if k != CAST}
    rows = way_rows(ways, CAST)
    per_target = [[k, float(tg[k][0])] + [float(per[w][0][k]) for w in per]
                  + [1e3 * float(per[w][1][k]) for w in per] for k in range(n)]
    figures = {
        "targets": n,
        "ways": list(per),
        "castopt_build_s": {"value": build_castopt, "unit": "s"},
        "rockit_parametric_build_s": {"value": build_param, "unit": "s"},
        "expert_build_s": {"value": build_expert, "unit": "s"},
        "rockit_function": {m: {k: v for k, v in r.items() if k in ("build_s", "error")}
                            for m, r in fn_results.items()},
        "warm_median_s": {"value": med, "unit": "s", "over": "targets 1..n-1"},
        "cold_first_target_s": {k: float(v[1][0]) for k, v in per.items()},
        "strongest_baseline": best,
        "strongest_over_castopt_median": ratio_best,
        "expert_over_castopt_median": ratio_expert,
        "expert_tight_over_castopt_median": ratio_tight,
        "castopt_ipopt_over_castopt_sqp_median": ratio_ipopt,
        "sqp_fallbacks_to_ipopt": fallbacks,
        "rockit_function_over_castopt_median": ratio_fn,
        "max_tf_deviation_from_castopt_s": dev,
        "successes": {k: count_successes(v[2]) for k, v in per.items()},
        "iterations_median": {"castopt_sqp_newton": float(np.median(c_it[1:])),
                              "castopt_ipopt": float(np.median(i_it[1:])),
                              "expert_tight": float(np.median(t_it[1:])),
                              "expert_primal_dual": float(np.median(e_it[1:])),
                              "expert_primal": float(np.median(ep_it[1:])),
                              "rockit_parametric": float(np.median(p_it[1:])),
                              "rockit_rebuilt": float(np.median(r_it[1:]))},
        "per_target": {"columns": ["k", "distance_m"] + [f"tf {w}" for w in per]
                       + [f"ms {w}" for w in per], "rows": per_target},
        "distributions_s": {k: distribution(w["seconds"]) for k, w in ways.items()},
        "load_at_start": load0, "load_at_end": load_note(),
    }
    fn_builds = ", ".join(f"{m} {r['build_s']:.2f} s" for m, r in fn_results.items()
                          if "build_s" in r)
    fat_note = (f"rockit's FATROP path failed to build: {fn_results['fatrop']['error']}"
                if "error" in fn_results.get("fatrop", {}) else "")
    notes = f"""
Same problem every way: multiple shooting N = {N}, RK4 with one step per interval, tol {tol:g},
expand, throwing angle fixed at {ALPHA0} rad, g = 0, {n} targets at distances
{DISTANCES[0]}-{DISTANCES[1]} m (chosen as one branch of optima: on 1.3-1.7 m the optimum
changes its switching structure at a few targets, where the ways' warm starts end in different
local optima up to 1.7e-3 s apart and a comparison at equal accuracy is not possible; the
speed there is not measured here), solved in order, each from the previous target's solution (the
first from the same simulated flight, cold; those cold solves are not in the table, see the
JSON). castopt, the expert and the rockit functions run interleaved target by target; the
rockit Ocp ways after them. Builds are excluded (castopt {build_castopt:.2f} s, expert
{build_expert:.2f} s, rockit to_function {fn_builds}; the rockit parametric Ocp builds its
solver at its
first, cold, solve) except for "rebuilt", whose build is in its time.
Strongest baseline (fastest warm median among those solving every target): **{best}**; its
median is {ratio_best:.3g} x castopt's (above 1: castopt faster). Expert primal-dual / castopt
= {ratio_expert:.3g}; expert at tol 1e-12 / castopt = {ratio_tight:.3g}; castopt's own IPOPT
path / its SQP = {ratio_ipopt:.3g}; rockit to_function (IPOPT) / castopt = {ratio_fn:.3g}. The
SQP fell back to IPOPT on {fallbacks} of the {n - 1} warm targets. Largest |tf - castopt's tf|
over the warm targets [s]: {", ".join(f"{k}: {v:.2e}" for k, v in dev.items())}. Against the
tol-1e-12 reference the SQP's tf differs by {dev[TIGHT]:.2e} s; IPOPT at tol {tol:g} stops with
its tf about {dev[EXP]:.2e} s above (its tensions a little inside their bounds). Median
iterations (warm targets): castopt SQP {np.median(c_it[1:]):.0f} Newton steps, castopt IPOPT
{np.median(i_it[1:]):.0f}, expert primal-dual
{np.median(e_it[1:]):.0f}, expert primal only {np.median(ep_it[1:]):.0f}, rockit parametric
{np.median(p_it[1:]):.0f}. {fat_note}
The rockit parametric time includes `set_value`/`set_initial` and rockit's per-solve
bookkeeping; the to_function rows are rockit's fast path. Measured with {load0} at the start
and {load_note()} at the end of the run: the machine is shared, so the times are provisional.
"""
    write_results("davide", "DAVIDE 3D: target sweep, castopt's warm chain vs the baselines",
                  ["way", "warm targets", "successes", "median [ms]", "p90 [ms]", "mean [ms]",
                   "median / castopt"], rows, figures, notes)
    print(notes)

if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__)
