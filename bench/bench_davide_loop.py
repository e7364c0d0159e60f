"""DAVIDE 3D closed-loop benchmark: compute per decision of the closed loop against the re-solve
baseline in the same run, the real-time factor, and the alternatives measured on the same
decisions.

Scenarios: ``castopt.sim.davide_montecarlo.sample_scenarios`` (issue 16's distribution: target
1.2-1.8 m from the axis, -0.3..0.3 m high, any bearing, up to 0.5 m/s in any direction, camera
noise 2-6 mm, +-5 % model error, wind up to 0.5 N in half the trials), 6 of them (3 with
``--quick``). Each is flown by the closed loop (``closed_loop``: the minimum-deviation
correction of :mod:`castopt.core.davide_replan`) and by the re-solve baseline (``resolve``: the
full minimum-time NLP from the measured state by CasADi/IPOPT, warm-started from its previous
plan, ``tol = constr_viol_tol = 1e-8``, the correction's end-state tolerance being 1e-6): every
decision's wall-clock and CPU time (``time.thread_time``; the machine is shared, the wall clock
also counts the waits for a core).

Alternatives on the same scenarios:

* the active-set SQP of :mod:`castopt.models.davide_sqp` as the re-plan (``solve_grid`` with
  ``x0`` = the measured state, warm-started from the closed loop's plan at that decision
  resampled on ``N = 40`` intervals of the remaining time), at the first 3 decisions of each
  cast of the *static* version of each scenario (that SQP aims at rest: with a static target
  the closed loop's plan ends at rest too);
* the table-seeded nominal by that SQP with a goal velocity
  (:func:`castopt.online.davide_plan.solve_goal`, nearest table corner) against the nominal by
  deformation of the same corner (:meth:`~castopt.online.davide_plan.TableSeed.nominal`), at
  each scenario's aim.

Run: ``.venv/bin/python bench/run.py davide_loop`` (``--quick``: 3 scenarios).
"""

from __future__ import annotations

import math
import os
import statistics
import time

import numpy as np
from _common import distribution, write_results

from castopt.models.davide_ocp import DavideMinTime, bearing
from castopt.online.davide_controller import make_controller
from castopt.online.davide_plan import TableSeed, solve_goal
from castopt.problems import load_problem_file
from castopt.sim.davide_loop import DavideLoop, DavideScenario
from castopt.sim.davide_montecarlo import sample_scenarios

SQP_DECISIONS = 3


def _scenario(tr: dict) -> DavideScenario:
    return DavideScenario(tuple(tr["target"]), tuple(tr["velocity"]), tr["noise_m"],
                          tr["mass_error"], tr["attach_error"], tuple(tr["wind"]), tr["seed"])


def _sqp_replans(seed: TableSeed, result, scenario: DavideScenario) -> dict[str, list]:
    """The SQP's minimum-time re-plan from the closed loop's decision states."""
    sqp = seed.solver.sqp
    N = sqp.N
    out = {"seconds": [], "ok": []}
    log = result.log
    ctrl_plans = [d for d in result.decisions if d.time >= 0.0 and d.status_text.startswith(
        "solved")][:SQP_DECISIONS]
    target = np.asarray(scenario.target)
    for d in ctrl_plans:
        j = int(np.searchsorted(log["t"], d.time - 1e-9))
        x = log["x"][j]
        T = d.arrival - d.time
        if T <= 0.05:
            continue
        # the plan at that decision, resampled: the commands the closed loop flew next
        # (its plan's tensions) averaged over N intervals of the remaining time
        t_end = min(len(log["u"]), j + int(T / 1e-3))
        u = log["u"][j:t_end]
        k = np.minimum((np.arange(len(u)) * N) // max(len(u), 1), N - 1)
        ug = np.array([u[k == i].mean(axis=0) if np.any(k == i) else u[-1] for i in range(N)])
        t0 = time.perf_counter()
        sol = sqp.solve_grid(target, ug, T, result.summary["throw"]["alpha0"], x0=x)
        out["seconds"].append(time.perf_counter() - t0)
        out["ok"].append(bool(sol.success))
    return out


def main(quick: bool = False) -> None:
    """Run the benchmark and write ``bench/results/davide_loop.md/.json``."""
    n = 3 if quick else 6
    load_before = os.getloadavg()[0]
    seed = TableSeed(DavideMinTime.from_file(load_problem_file("davide_3d")))
    trials = sample_scenarios(n, seed=20)
    # warm-up: the kernels and the IPOPT NLP (built once per process), the stereo rig
    for name in ("closed_loop", "resolve"):
        DavideLoop(make_controller(name, seed), _scenario(trials[0])).run()
    per = {name: {"wall": [], "cpu": [], "caught": [], "rtf": [], "rtf_cpu": [],
                  "rtf_no_vision": [], "vision_share": []} for name in ("closed_loop", "resolve")}
    sqp = {"seconds": [], "ok": []}
    for tr in trials:
        sc = _scenario(tr)
        for name in per:
            r = DavideLoop(make_controller(name, seed), sc).run()
            after = [d for d in r.decisions if d.time >= 0.0 and d.compute_s > 0.0]
            p = per[name]
            p["wall"] += [d.compute_s for d in after]
            p["cpu"] += [d.compute_cpu_s for d in after]
            p["caught"].append(bool(r.summary["caught"]))
            p["rtf"].append(r.summary["real_time_factor"])
            p["rtf_cpu"].append(r.summary["real_time_factor_cpu"])
            p["rtf_no_vision"].append(r.summary["real_time_factor_without_vision"])
            p["vision_share"].append(r.summary["wall_time_by_part"]["camera"]
                                     / r.summary["wall_time"])
        static = DavideScenario(sc.target, (0.0, 0.0, 0.0), sc.noise_m, sc.mass_error,
                                sc.attach_error, sc.wind, sc.seed)
        r = DavideLoop(make_controller("closed_loop", seed), static).run()
        got = _sqp_replans(seed, r, static)
        sqp["seconds"] += got["seconds"]
        sqp["ok"] += got["ok"]
    # nominal: the SQP with a goal velocity against the deformation, same corner, same aims
    nominal = {"sqp": {"seconds": [], "ok": []}, "deformation": {"seconds": [], "ok": []}}
    for tr in trials:
        aim = np.asarray(tr["target"]) + 1.2 * np.asarray(tr["velocity"])
        vel = np.asarray(tr["velocity"])
        c = seed.corners(aim)[0]
        alpha = bearing(aim) + float(seed._rel[c])
        t0 = time.perf_counter()
        s = solve_goal(seed.solver.sqp, np.r_[aim, vel], seed._u[c], float(seed._tf[c]), alpha)
        nominal["sqp"]["seconds"].append(time.perf_counter() - t0)
        nominal["sqp"]["ok"].append(bool(s.success))
        nom = seed._deform(np.r_[aim, vel], seed._u[c], float(seed._tf[c]), alpha, 1e2, 1e10,
                           1e-9, 20, 200)
        nominal["deformation"]["seconds"].append(nom.wall_time)
        nominal["deformation"]["ok"].append(bool(nom.success))
    load_after = os.getloadavg()[0]

    cl, rs = per["closed_loop"], per["resolve"]
    dw_cl, dw_rs = distribution(cl["wall"]), distribution(rs["wall"])
    dc_cl, dc_rs = distribution(cl["cpu"]), distribution(rs["cpu"])
    rows = []
    figures: dict = {}
    for label, p, dw, dc in (("closed loop (minimum-deviation correction)", cl, dw_cl, dc_cl),
                             ("re-solve baseline (minimum-time NLP, IPOPT)", rs, dw_rs, dc_rs)):
        rows.append([label, dw["n"], f"{sum(p['caught'])}/{len(p['caught'])}",
                     1e3 * dw["median"], 1e3 * dw["p99"], 1e3 * dc["median"], 1e3 * dc["p99"],
                     1e3 * dc["max"], statistics.median(p["rtf"]),
                     statistics.median(p["rtf_cpu"]), statistics.median(p["rtf_no_vision"])])
        figures[label] = {"decisions": dw["n"], "caught": sum(p["caught"]),
                          "casts": len(p["caught"]),
                          "wall_ms": {k: 1e3 * v for k, v in dw.items() if k != "n"},
                          "cpu_ms": {k: 1e3 * v for k, v in dc.items() if k != "n"},
                          "real_time_factor_median": statistics.median(p["rtf"]),
                          "real_time_factor_cpu_median": statistics.median(p["rtf_cpu"]),
                          "real_time_factor_without_vision_median":
                              statistics.median(p["rtf_no_vision"]),
                          "real_time_factor_min": min(p["rtf"]),
                          "vision_share_of_wall_median": statistics.median(p["vision_share"])}
    ratio_wall = dw_rs["median"] / dw_cl["median"]
    ratio_cpu = dc_rs["median"] / dc_cl["median"]
    figures["ratio_resolve_over_closed_loop"] = {"wall_median": ratio_wall,
                                                 "cpu_median": ratio_cpu}
    figures["acceptance"] = {
        "median_ms_limit": 1.0, "p99_ms_limit": 5.0,
        "median_wall_ms": 1e3 * dw_cl["median"], "p99_wall_ms": 1e3 * dw_cl["p99"],
        "median_cpu_ms": 1e3 * dc_cl["median"], "p99_cpu_ms": 1e3 * dc_cl["p99"],
        "real_time_factor_limit": 50.0}
    sq = distribution(sqp["seconds"]) if sqp["seconds"] else {"median": math.nan,
                                                                 "p90": math.nan}
    figures["sqp_minimum_time_replan"] = {"solves": len(sqp["ok"]), "converged": sum(sqp["ok"]),
                                          "median_ms": 1e3 * sq["median"],
                                          "p90_ms": 1e3 * sq["p90"]}
    for k, v in nominal.items():
        d = distribution(v["seconds"])
        figures[f"nominal_{k}"] = {"solves": len(v["ok"]), "converged": sum(v["ok"]),
                                   "median_ms": 1e3 * d["median"], "max_ms": 1e3 * d["max"]}
    figures["load_average"] = {"before": load_before, "after": load_after}
    notes = f"""
Per-decision compute of the closed loop and of the re-solve baseline in the same run ({n}
scenarios of issue 16's distribution, each flown by both; {dw_cl['n']} and {dw_rs['n']}
decisions): wall clock and CPU time (``time.thread_time``) per decision, ms. Ratio of the
medians, re-solve over closed loop: {ratio_wall:.0f}x (wall), {ratio_cpu:.0f}x (CPU).
Real-time factors: simulated time (0.48 s of observation before the throw, then the flight) over
the wall time of the whole cast (stereo estimate of every frame, throw decision, decisions,
plant), the same in CPU time, and without the stereo estimator (castopt.vision, render-free,
32 frames measured at once by ``StereoRig.observe_many``): median
{100 * statistics.median(cl['vision_share']):.0f} % of a closed-loop cast's wall time.

Load average {load_before:.2f} before, {load_after:.2f} after (2 cores shared): the wall-clock
p99 counts the waits for a core; the CPU p99 is the computation's.

Alternatives on the same scenarios: the minimum-time re-plan by the active-set SQP of
castopt.models.davide_sqp (``solve_grid(x0=...)`` from the closed loop's decision states on the
scenarios made static, warm from its plan resampled on N = 40): {sum(sqp['ok'])} of
{len(sqp['ok'])} solves converged,
median {1e3 * sq['median']:.1f} ms. The nominal with a goal velocity by that SQP from the
nearest table corner: {sum(nominal['sqp']['ok'])} of {n} converged; by deformation of the same
corner: {sum(nominal['deformation']['ok'])} of {n}.
"""
    write_results("davide_loop", "DAVIDE 3D closed loop: compute per decision, real-time factor",
                  ["controller", "decisions", "caught", "wall median [ms]", "wall p99 [ms]",
                   "CPU median [ms]", "CPU p99 [ms]", "CPU max [ms]", "real-time factor",
                   "real-time factor (CPU)", "real-time factor without vision"],
                  rows, figures, notes)


if __name__ == "__main__":  # pragma: no cover
    from _common import run_main

    run_main(main, __doc__)
