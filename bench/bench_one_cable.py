"""1-cable problem: one built NLP re-solved for 100 instances vs plain CasADi Opti rebuilt per
instance; full numeric pipeline; analytic solutions per second.

Both sides solve the same transcription (multiple shooting, phases split at x = 0 with the side
sequence of the instance's optimum, N intervals per phase, RK4, same IPOPT tolerance, same initial
guess). The Opti version is what a user writes without castopt: build the problem for the instance,
solve, read the result.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from _common import distribution, write_results

from castopt.analytic.one_cable import solve_time_optimal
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


def opti_solve(model: OneCable, sides: tuple[int, ...], x0: float, v0: float, xt: float,
               guess: dict) -> tuple[float, str, float]:
    """The same multi-phase multiple-shooting NLP written with casadi.Opti, built per instance."""
    t0 = time.perf_counter()
    opti = ca.Opti()
    N, K = model.N, len(sides)
    T = opti.variable(K)
    X = opti.variable(2, K * N + 1)
    U = opti.variable(1, K * N)
    opti.minimize(ca.sum1(T))
    opti.subject_to(X[:, 0] == ca.vertcat(x0, v0))
    for k, side in enumerate(sides):
        h = T[k] / N
        for i in range(N):
            j = k * N + i
            xk, uk = X[:, j], U[:, j]

            def f(x, u=uk, s=side):
                return ca.vertcat(x[1], -s * u / model.m)

            k1 = f(xk)
            k2 = f(xk + h / 2 * k1)
            k3 = f(xk + h / 2 * k2)
            k4 = f(xk + h * k3)
            opti.subject_to(X[:, j + 1] == xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
            opti.subject_to(side * X[0, j] >= 0)
        opti.subject_to(side * X[0, (k + 1) * N] >= 0)
        if k + 1 < K:
            opti.subject_to(X[0, (k + 1) * N] == 0)
    opti.subject_to(X[:, -1] == ca.vertcat(xt, 0))
    opti.subject_to(opti.bounded(0, U, model.u_max))
    opti.subject_to(opti.bounded(0, T, model.tf_max))
    opti.subject_to(ca.sum1(T) >= 1e-6)
    opti.set_initial(T, guess["T"])
    opti.set_initial(X, guess["X"].T)
    opti.set_initial(U, guess["U"].T)
    opti.solver("ipopt", {"expand": True, "print_time": False},
                {"print_level": 0, "sb": "yes", "tol": model.tol, "max_iter": 3000,
                 "constr_viol_tol": 1e-9})
    try:
        sol = opti.solve()
        tf, status = float(sol.value(ca.sum1(T))), "success"
    except RuntimeError:
        tf, status = float(opti.debug.value(ca.sum1(T))), opti.stats()["return_status"]
    return tf, status, time.perf_counter() - t0


def main(quick: bool = False) -> None:
    """Run the benchmark and write bench/results/one_cable.{md,json}."""
    n = 30 if quick else 100
    model = OneCable()
    instances = random_instances(n)
    exact = [solve_time_optimal(*inst, m=model.m, u_max=model.u_max) for inst in instances]
    sides_of = []
    for sol in exact:
        sides = [sol.arcs[0].side]
        for a in sol.arcs[1:]:
            if a.side != sides[-1]:
                sides.append(a.side)
        sides_of.append(tuple(sides))
    # warm-up: build every NLP the instances need (castopt builds once; excluded from timing)
    for sides in set(sides_of):
        model.method.transcribe(model.problem(sides))
    t_core, t_opti, t_pipe, agree, ok_core, ok_opti = [], [], [], [], 0, 0
    for (x0, v0, xt), sides, ex in zip(instances, sides_of, exact, strict=True):
        nlp = model.method.transcribe(model.problem(sides))
        guess = model.guess(sides, x0, v0, xt)
        p = nlp.problem.parameter_vector({"x0": x0, "v0": v0, "xt": xt})
        w0 = nlp.initial_guess(p, guess)
        T, X, U, _ = nlp.layout.split(w0)
        t0 = time.perf_counter()
        sol = nlp.solve({"x0": x0, "v0": v0, "xt": xt}, guess, raise_on_failure=False)
        t_core.append(time.perf_counter() - t0)
        ok_core += sol.success
        tf_o, st_o, dt_o = opti_solve(model, sides, x0, v0, xt, {"T": T, "X": X, "U": U})
        t_opti.append(dt_o)
        ok_opti += st_o == "success"
        if sol.success and st_o == "success":
            agree.append(abs(sol.tf - tf_o) / ex.tf)
        t0 = time.perf_counter()
        model.numeric(x0, v0, xt, raise_on_failure=False)
        t_pipe.append(time.perf_counter() - t0)
    # analytic solutions per second
    reps = 2000 if quick else 20000
    rng = np.random.default_rng(3)
    xs = rng.uniform(-2, 2, (reps, 2))
    xts = rng.choice([-1, 1], reps) * rng.uniform(0.2, 2.0, reps)
    t0 = time.perf_counter()
    for (x0, v0), xt in zip(xs, xts, strict=True):
        solve_time_optimal(float(x0), float(v0), float(xt), m=model.m, u_max=model.u_max)
    rate = reps / (time.perf_counter() - t0)
    dc, do, dp = distribution(t_core), distribution(t_opti), distribution(t_pipe)
    ratio = do["median"] / dc["median"]
    rows = [
        ["castopt: one built NLP, re-solved", n, ok_core, dc["median"] * 1e3, dc["p90"] * 1e3,
         sum(t_core) / n * 1e3, 1.0],
        ["plain CasADi Opti, rebuilt per instance", n, ok_opti, do["median"] * 1e3,
         do["p90"] * 1e3, sum(t_opti) / n * 1e3, ratio],
        ["castopt numeric pipeline (all crossings + refinement)", n, n, dp["median"] * 1e3,
         dp["p90"] * 1e3, sum(t_pipe) / n * 1e3, dp["median"] / dc["median"]],
    ]
    write_results(
        "one_cable",
        "1-cable minimum time: re-solving one built NLP vs rebuilding with Opti",
        ["method", "instances", "successes", "median [ms]", "p90 [ms]", "mean [ms]",
         "median time / castopt"],
        rows,
        {
            "instances": n,
            "castopt_median_s": {"value": dc["median"], "unit": "s"},
            "opti_median_s": {"value": do["median"], "unit": "s"},
            "pipeline_median_s": {"value": dp["median"], "unit": "s"},
            "speedup_opti_over_castopt": {"value": ratio, "unit": "ratio of medians"},
            "max_rel_tf_difference": {"value": max(agree) if agree else None, "unit": "1"},
            "analytic_solutions_per_second": {"value": rate, "unit": "1/s"},
        },
        notes=(f"Same transcription on both sides (N = {model.N} per phase, RK4, tol "
               f"{model.tol}); per-instance side sequence taken from the analytic optimum. "
               f"Largest relative tf difference between the two: "
               f"{max(agree) if agree else float('nan'):.2e}. "
               f"Analytic solutions (closed form, Pontryagin): {rate:,.0f} per second "
               f"({reps} random instances)."),
    )


if __name__ == "__main__":
    main()
