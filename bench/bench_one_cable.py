"""1-cable problem: castopt's built NLP re-solved per instance against the baselines a user writes
without castopt, each built once per side sequence with the instance as NLP parameters:

* the expert raw ``casadi.nlpsol`` NLP over SX, from the same primal guess, and with a primal-dual
  warm start from the solution of the previous instance of the same side sequence;
* ``casadi.Opti`` with ``opti.parameter``, built once, from the same primal guess;
* rockit, one stage per side, exported with ``ocp.to_function`` (IPOPT; rockit's FATROP path
  is tried on one side sequence and what it gives is reported);

plus castopt's own primal-dual warm start, the full numeric pipeline, and the closed form
(Pontryagin) one instance at a time with its trajectory and as a compiled batch (one compiled
chain, :mod:`castopt.core.one_cable`, behind both).

Every NLP solves the same transcription (multiple shooting, phases split at x = 0 with the side
sequence of the instance's optimum, N intervals per phase, RK4, same IPOPT tolerance).
"""

from __future__ import annotations

import time

import numpy as np
from _common import count_successes, load_note, strongest, way_rows, write_results
from baselines import OneCableExpert, OneCableOpti, OneCableRockit

from castopt.analytic.one_cable import solve_time_optimal, solve_time_optimal_batch
from castopt.models.one_cable import OneCable


def random_instances(n: int, seed: int = 7) -> list[tuple[float, float, float]]:
    """Random (x0, v0, xt) with |x0| <= 2, |v0| <= 2, 0.2 <= |xt| <= 2."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        x0, v0 = rng.uniform(-2, 2, 2)
        xt = rng.choice([-1, 1]) * rng.uniform(0.2, 2.0)
        out.append((float(x0), float(v0), float(xt)))
    return out


CASTOPT = "castopt: one built NLP, re-solved from the guess"
CASTOPT_WARM = "castopt: primal-dual warm start from the previous instance"
EXPERT = "expert raw nlpsol (SX, parameters), from the guess"
EXPERT_WARM = "expert raw nlpsol, primal-dual warm start from the previous instance"
OPTI = "casadi.Opti with opti.parameter, built once, from the guess"
ROCKIT = "rockit multi-stage, ocp.to_function (IPOPT), from the guess"
PIPELINE = "castopt numeric pipeline (all crossings + refinement)"
BASELINES = (EXPERT, EXPERT_WARM, OPTI, ROCKIT)


def sides_of(sol) -> tuple[int, ...]:
    """Side sequence (one entry per phase) of an analytic solution."""
    sides = [sol.arcs[0].side]
    for a in sol.arcs[1:]:
        if a.side != sides[-1]:
            sides.append(a.side)
    return tuple(sides)


def measure_nlps(model: OneCable, instances, sides_list) -> tuple[dict, list[float]]:
    """Solve every instance every way: ``(ways, relative tf differences to castopt, what
    building rockit's FATROP path gave)``."""
    ways = {k: {"seconds": [], "ok": [], "tf": []}
            for k in (CASTOPT, CASTOPT_WARM, EXPERT, EXPERT_WARM, OPTI, ROCKIT, PIPELINE)}
    experts, optis, rockits, last_core, last_expert = {}, {}, {}, {}, {}
    for sides in set(sides_list):  # every build outside the timing
        model.method.transcribe(model.problem(sides)).built.solver()
        model.method.transcribe(model.problem(sides)).built.solver(warm=True)
        experts[sides] = OneCableExpert(model.m, model.u_max, model.N, sides, model.tf_max,
                                        model.tol, model.substeps)
        optis[sides] = OneCableOpti(model.m, model.u_max, model.N, sides, model.tf_max,
                                    model.tol, model.substeps)
        rockits[sides] = OneCableRockit(model.m, model.u_max, model.N, sides, model.tf_max,
                                        model.tol, model.substeps)
    fatrop_error = ""
    try:  # rockit's FATROP path on one side sequence (it rejects the stage-linked form)
        sides = max(set(sides_list), key=len)
        OneCableRockit(model.m, model.u_max, model.N, sides, model.tf_max, model.tol,
                       model.substeps, method="fatrop")
        fatrop_error = "built (not timed)"
    except RuntimeError as exc:
        lines = [ln for ln in str(exc).splitlines() if ln.startswith("Fatrop:")]
        fatrop_error = (lines[0] if lines else str(exc).splitlines()[-1]).split(" Structure is")[0]

    def add(key, seconds, ok, tf):
        ways[key]["seconds"].append(seconds)
        ways[key]["ok"].append(bool(ok))
        ways[key]["tf"].append(tf)

    for (x0, v0, xt), sides in zip(instances, sides_list, strict=True):
        nlp = model.method.transcribe(model.problem(sides))
        guess = model.guess(sides, x0, v0, xt)
        par = {"x0": x0, "v0": v0, "xt": xt}
        w0 = nlp.initial_guess(nlp.problem.parameter_vector(par), guess)
        T, X, U, _ = nlp.layout.split(w0)
        t0 = time.perf_counter()
        sol = nlp.solve(par, guess, raise_on_failure=False)
        add(CASTOPT, time.perf_counter() - t0, sol.success, sol.tf)
        prev = last_core.get(sides)
        t0 = time.perf_counter()
        solw = nlp.solve(par, guess, warm_start=prev, raise_on_failure=False)
        add(CASTOPT_WARM, time.perf_counter() - t0, solw.success, solw.tf)
        if sol.success:
            last_core[sides] = sol
        ex = experts[sides]
        p = np.array([x0, v0, xt])
        r = ex.solve(p, ex.pack(T, X, U))
        add(EXPERT, r.seconds, r.success, r.value)
        prev = last_expert.get(sides)
        rw = ex.solve(p, prev.w, prev.lam_x, prev.lam_g) if prev is not None else \
            ex.solve(p, ex.pack(T, X, U))
        add(EXPERT_WARM, rw.seconds, rw.success, rw.value)
        if r.success:
            last_expert[sides] = r
        tf_o, st_o, dt_o = optis[sides].solve(x0, v0, xt, T, X, U)
        add(OPTI, dt_o, st_o == "success", tf_o)
        tf_r, st_r, dt_r = rockits[sides].solve(x0, v0, xt, T, X, U)
        add(ROCKIT, dt_r, st_r == "success", tf_r)
        t0 = time.perf_counter()
        res = model.numeric(x0, v0, xt, raise_on_failure=False)
        add(PIPELINE, time.perf_counter() - t0, res.success, res.tf)
    agree = [abs(ways[k]["tf"][i] - ways[CASTOPT]["tf"][i]) / ways[CASTOPT]["tf"][i]
             for k in BASELINES for i in range(len(instances))
             if ways[k]["ok"][i] and ways[CASTOPT]["ok"][i]]
    return ways, agree, fatrop_error


def analytic_ways(reps: int, m: float, u_max: float, chunk: int = 100) -> dict:
    """The closed form one instance at a time (``solve_time_optimal``: the compiled chain called
    from Python, plus the time-stamped trajectory), timed per chunk of ``chunk`` solves, and the
    compiled batch, timed per batch (one sample: seconds per solve)."""
    rng = np.random.default_rng(3)
    xs = rng.uniform(-2, 2, (reps, 2))
    xts = rng.choice([-1, 1], reps) * rng.uniform(0.2, 2.0, reps)
    py = {"seconds": [], "ok": []}
    for s in range(0, reps, chunk):
        t0 = time.perf_counter()
        ok = []
        for (x0, v0), xt in zip(xs[s:s + chunk], xts[s:s + chunk], strict=True):
            ok.append(np.isfinite(solve_time_optimal(float(x0), float(v0), float(xt), m=m,
                                                     u_max=u_max).tf))
        py["seconds"].append((time.perf_counter() - t0) / len(ok))
        py["ok"] += ok
    batch = {"seconds": [], "ok": [], "max_abs_tf_difference_s": 0.0}
    solve_time_optimal_batch(xs[:10, 0], xs[:10, 1], xts[:10], m=m, u_max=u_max)  # compile
    rng = np.random.default_rng(4)
    big = 50_000 if reps < 20000 else 200_000
    bx = rng.uniform(-2, 2, (big, 2))
    bxt = rng.choice([-1, 1], big) * rng.uniform(0.2, 2.0, big)
    for _ in range(5):
        t0 = time.perf_counter()
        b = solve_time_optimal_batch(bx[:, 0], bx[:, 1], bxt, m=m, u_max=u_max)
        batch["seconds"].append((time.perf_counter() - t0) / big)
        batch["ok"] += list(b.status == 0)
    same = solve_time_optimal_batch(xs[:, 0], xs[:, 1], xts, m=m, u_max=u_max)
    ref = np.array([solve_time_optimal(float(x0), float(v0), float(xt), m=m, u_max=u_max).tf
                    for (x0, v0), xt in zip(xs, xts, strict=True)])
    batch["max_abs_tf_difference_s"] = float(np.max(np.abs(same.tf - ref)))
    return {"closed form, one instance with its trajectory (solve_time_optimal), per solve": py,
            f"closed form, numba batch of {big} (solve_time_optimal_batch), per solve": batch}


def main(quick: bool = False) -> None:
    """Run the benchmark and write bench/results/one_cable.{md,json}."""
    n = 30 if quick else 100
    load0 = load_note()
    model = OneCable()
    instances = random_instances(n)
    exact = [solve_time_optimal(*inst, m=model.m, u_max=model.u_max) for inst in instances]
    sides_list = [sides_of(s) for s in exact]
    ways, agree, fatrop_error = measure_nlps(model, instances, sides_list)
    rows = way_rows(ways, CASTOPT)
    best = strongest(ways, BASELINES)
    med = {k: float(np.median(w["seconds"])) for k, w in ways.items()}
    ratio = med[best] / med[CASTOPT]
    ratio_warm = med[best] / med[CASTOPT_WARM]
    reps = 2000 if quick else 20000
    an = analytic_ways(reps, model.m, model.u_max)
    an_rows = way_rows(an, next(iter(an)), scale=1e6)
    rate = {k: 1.0 / float(np.median(w["seconds"])) for k, w in an.items()}
    batch_dtf = next(w["max_abs_tf_difference_s"] for w in an.values()
                     if "max_abs_tf_difference_s" in w)
    err = [abs(e.tf - t) / e.tf for e, t, ok in zip(exact, ways[CASTOPT]["tf"],
                                                    ways[CASTOPT]["ok"], strict=True) if ok]
    write_results(
        "one_cable",
        "1-cable minimum time: castopt's built NLP vs the expert baselines",
        ["way", "solves", "successes", "median", "p90", "mean", "median / first row"],
        [*rows, ["(closed form: times in microseconds)", "", "", "", "", "", ""], *an_rows],
        {
            "instances": n,
            "medians_s": {"value": med, "unit": "s"},
            "strongest_baseline": best,
            "strongest_over_castopt": {"value": ratio, "unit": "ratio of medians"},
            "strongest_over_castopt_warm": {"value": ratio_warm, "unit": "ratio of medians"},
            "successes": {k: count_successes(w["ok"]) for k, w in {**ways, **an}.items()},
            "max_rel_tf_difference_baselines_vs_castopt": {
                "value": max(agree) if agree else None, "unit": "1"},
            "max_rel_tf_error_castopt_vs_closed_form": {"value": max(err) if err else None,
                                                        "unit": "1"},
            "closed_form_solutions_per_second": {"value": rate, "unit": "1/s",
                                                 "of": "median time per solve"},
            "batch_vs_single_max_abs_tf_difference": {"value": batch_dtf, "unit": "s"},
            "rockit_fatrop": fatrop_error,
            "load_at_start": load0, "load_at_end": load_note(),
        },
        notes=(f"NLP rows in milliseconds per solve, closed-form rows in microseconds per solve. "
               f"Same transcription everywhere (N = {model.N} per phase, RK4, tol {model.tol}); "
               f"per-instance side sequence taken from the analytic optimum; every baseline is "
               f"built once per side sequence (builds excluded from the timing) and takes "
               f"(x0, v0, xt) as NLP parameters. The warm rows start from the primal-dual "
               f"solution of the previous instance with the same side sequence (the first "
               f"instance of a sequence from the guess). Strongest baseline (fastest median "
               f"among those solving every instance): **{best}**; it takes {ratio:.3g} x "
               f"castopt's median from the guess and {ratio_warm:.3g} x castopt's warm median "
               f"(above 1: castopt faster). rockit's FATROP path (each stage's duration a "
               f"state) on the longest side sequence: {fatrop_error}. Largest relative tf "
               f"difference baselines vs castopt: "
               f"{max(agree) if agree else float('nan'):.2e}; castopt (grid, before refinement) "
               f"vs closed form "
               f"{max(err) if err else float('nan'):.2e}. Closed-form solves per second: "
               + ", ".join(f"{k}: {v:,.0f}" for k, v in rate.items())
               + f" (one instance at a time: {reps} random instances in chunks of 100; batch: 5 "
               f"batches; both run the one compiled chain of castopt.core.one_cable). "
               f"Batch vs one-instance closed form on the same {reps} instances: largest |tf "
               f"difference| {batch_dtf:.1e} s. Measured with {load0} at the start of the "
               f"run and {load_note()} at its end: the machine is shared, so the times are "
               f"provisional."),
    )


if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__)
