"""Planar steering, constant-tension form: castopt's built NLP re-solved for 100 targets against
the baselines a user writes without castopt, each built once with the target as a parameter:

* the expert raw ``casadi.nlpsol`` NLP over SX, from the same guess, and with a primal-dual warm
  start from the previous target's solution;
* ``casadi.Opti`` with ``opti.parameter``, built once;
* rockit exported with ``ocp.to_function`` (IPOPT), and rockit's FATROP path;

plus castopt's own primal-dual warm start, the full solve pipeline and the numba one-variable
kernel. Every NLP solves the same transcription (multiple shooting, N_constant intervals, RK4
with the same substeps, free tf, one constant tension, ground and pay-out path constraints, same
tolerance) from the same guess (the throw state at every node, tf = 0.7 s, u = 0.3 N).
"""

from __future__ import annotations

import time

import numpy as np
from _common import count_successes, distribution, load_note, strongest, way_rows, write_results
from baselines import SteeringExpert, SteeringOpti, SteeringRockit

from castopt.models.planar_steering import GROUND_TOL
from castopt.problems import load_model


def targets(n: int, seed: int = 5) -> list[tuple[float, float]]:
    """Ground targets 1.5-2.0 m and air targets up to 0.6 m high, all reachable."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        if i % 2 == 0:
            out.append((float(rng.uniform(1.5, 2.0)), 0.0))
        else:
            out.append((float(rng.uniform(1.0, 1.9)), float(rng.uniform(0.1, 0.6))))
    return out


CORE = "castopt core NLP, built once, from the guess"
CORE_WARM = "castopt core NLP, primal-dual warm start from the previous target"
FULL = "PlanarSteering.solve (kernel guess + NLP + polish + regime check)"
KERNEL = "numba one-variable kernel (scan + Gauss-Newton)"
EXPERT = "expert raw nlpsol (SX, parameters), from the guess"
EXPERT_WARM = "expert raw nlpsol, primal-dual warm start from the previous target"
OPTI = "casadi.Opti with opti.parameter, built once"
ROCKIT = "rockit ocp.to_function (IPOPT)"
FATROP = "rockit ocp.to_function (FATROP)"
BASELINES = (EXPERT, EXPERT_WARM, OPTI, ROCKIT, FATROP)
#: a terminal miss above this counts as a failed solve whatever the solver said [m]
MISS_OK = 1e-3


def measure(ps, tg: list[tuple[float, float]], guess: dict) -> tuple[dict, float]:
    """Every way on every target: ``{label: {seconds, ok, u, miss}}`` and the core build time."""
    ways = {k: {"seconds": [], "ok": [], "u": [], "miss": []}
            for k in (CORE, CORE_WARM, FULL, KERNEL, EXPERT, EXPERT_WARM, OPTI, ROCKIT, FATROP)}

    def add(key, seconds, ok, u, miss):
        ways[key]["seconds"].append(seconds)
        ways[key]["ok"].append(bool(ok) and miss <= MISS_OK)
        ways[key]["u"].append(u)
        ways[key]["miss"].append(miss)

    ocp = ps.problem("constant")
    t0 = time.perf_counter()
    nlp = ps.method("constant").transcribe(ocp)
    nlp.built.solver()
    build = time.perf_counter() - t0
    nlp.built.solver(warm=True)
    expert = SteeringExpert(ps, GROUND_TOL)
    opti = SteeringOpti(ps, GROUND_TOL)
    rockits = {ROCKIT: SteeringRockit(ps, GROUND_TOL, "ipopt"),
               FATROP: SteeringRockit(ps, GROUND_TOL, "fatrop")}
    params = [{"x0": ps.xi0, "H": ps.H, "target": t} for t in tg]
    pvec = [np.concatenate([ps.xi0, ps.H, t]) for t in tg]
    w_guess = expert.guess(ps.xi0, guess["tf"], guess["statics"]["u"])
    # first solves outside the timing
    nlp.solve(params[0], guess, raise_on_failure=False)
    ps.solve(tg[0], "constant")
    ps.kernel_optimum(tg[0])
    expert.solve(pvec[0], w_guess)
    opti.solve(pvec[0], ps.xi0, guess["tf"], guess["statics"]["u"])
    for r in rockits.values():
        r.solve(pvec[0], ps.xi0, guess["statics"]["u"])
    prev_core = prev_expert = None
    for p, pv, t in zip(params, pvec, tg, strict=True):
        t1 = time.perf_counter()
        sol = nlp.solve(p, guess, raise_on_failure=False)
        dt = time.perf_counter() - t1
        add(CORE, dt, sol.success, sol.statics["u"], float(np.hypot(*(sol.x[-1, :2] - t))))
        t1 = time.perf_counter()
        solw = nlp.solve(p, guess, warm_start=prev_core, raise_on_failure=False)
        dt = time.perf_counter() - t1
        add(CORE_WARM, dt, solw.success, solw.statics["u"],
            float(np.hypot(*(solw.x[-1, :2] - t))))
        prev_core = sol if sol.success else prev_core
        t1 = time.perf_counter()
        res = ps.solve(t, "constant")
        dt = time.perf_counter() - t1
        add(FULL, dt, res.success, float(res.tensions[0]), float(res.miss))
        t1 = time.perf_counter()
        k = ps.kernel_optimum(t)
        dt = time.perf_counter() - t1
        add(KERNEL, dt, k.feasible and np.isfinite(k.u), k.u, k.miss)
        r = expert.solve(pv, w_guess)
        add(EXPERT, r.seconds, r.success, r.value, expert.miss(r.w, t))
        rw = expert.solve(pv, prev_expert.w, prev_expert.lam_x, prev_expert.lam_g) \
            if prev_expert is not None else expert.solve(pv, w_guess)
        add(EXPERT_WARM, rw.seconds, rw.success, rw.value, expert.miss(rw.w, t))
        prev_expert = r if r.success else prev_expert
        uu, dt, st, miss = opti.solve(pv, ps.xi0, guess["tf"], guess["statics"]["u"])
        add(OPTI, dt, st == "success", uu, miss)
        for key, rk in rockits.items():
            uu, dt, st, miss = rk.solve(pv, ps.xi0, guess["statics"]["u"])
            add(key, dt, st == "success", uu, miss)
    return ways, build


def main(quick: bool = False) -> None:
    """Time every way and write bench/results/planar_steering.{md,json}."""
    n = 20 if quick else 100
    load0 = load_note()
    ps = load_model("planar_steering")
    tg = targets(n)
    guess = {"tf": 0.7, "statics": {"u": 0.3}}
    ways, build = measure(ps, tg, guess)
    rows = way_rows(ways, CORE)
    best = strongest(ways, BASELINES)
    med = {k: float(np.median(w["seconds"])) for k, w in ways.items()}
    ratio = med[best] / med[CORE]
    ratio_warm = med[best] / med[CORE_WARM]
    core_u = np.array(ways[CORE]["u"])
    agree = {}
    for key in BASELINES + (CORE_WARM, KERNEL):
        du = np.abs(np.array(ways[key]["u"], dtype=float) - core_u)
        same = du < 1e-6
        agree[key] = {"max_du_same_optimum_N": float(np.max(du[same], initial=0.0)),
                      "targets_other_optimum": int(np.sum(~same)),
                      "worst_miss_m": float(np.max(ways[key]["miss"])),
                      "targets_missed_over_1mm": int(np.sum(np.array(ways[key]["miss"]) >
                                                            MISS_OK))}
    lines = "; ".join(f"{k}: max |du| {a['max_du_same_optimum_N']:.1e} N on the same optimum, "
                      f"{a['targets_other_optimum']} other optimum, worst miss "
                      f"{a['worst_miss_m']:.1e} m" for k, a in agree.items())
    write_results(
        "planar_steering",
        "Planar steering, constant tension: castopt's built NLP vs the expert baselines",
        ["way", "targets", "successes", "median [ms]", "p90 [ms]", "mean [ms]",
         "median / castopt core"],
        rows,
        {"medians_s": {"value": med, "unit": "s"},
         "strongest_baseline": best,
         "strongest_over_core": {"value": ratio, "unit": "ratio of medians"},
         "strongest_over_core_warm": {"value": ratio_warm, "unit": "ratio of medians"},
         "successes": {k: count_successes(w["ok"]) for k, w in ways.items()},
         "core_build_s": {"value": build, "unit": "s"},
         "agreement_with_core": agree,
         "distributions_s": {k: distribution(w["seconds"]) for k, w in ways.items()},
         "load_at_start": load0, "load_at_end": load_note()},
        notes=f"A success is the solver's success and a terminal miss <= {MISS_OK:g} m (counted "
              f"per target). Every NLP is built once (builds excluded; castopt's core build "
              f"{build:.2f} s) with the target as a parameter. The warm rows start from the "
              f"primal-dual solution of the previous target. Strongest baseline (fastest median "
              f"among those solving every target): **{best}**; its median is {ratio:.3g} x "
              f"castopt's core from the guess and {ratio_warm:.3g} x castopt's warm core (above "
              f"1: castopt faster). Against the core's tension: {lines}. Measured with {load0} "
              f"at the start and {load_note()} at the end of the run: the machine is shared, so "
              f"the times are provisional.",
    )


if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__)
