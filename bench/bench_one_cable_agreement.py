"""Numeric (multiple shooting + switching-time refinement) vs analytic 1-cable optimum on many
initial states: relative tf error and arc-sequence agreement, per branch (arc sequence).

Not a timing benchmark: a measured cross-method agreement table (``make bench`` regenerates it).
"""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np
from _common import write_results

from castopt.analytic.one_cable import solve_time_optimal
from castopt.models.one_cable import OneCable


def states(n: int, seed: int = 11) -> list[tuple[float, float, float]]:
    """Random states over |x0|, |v0| <= 2.5 and targets of both signs, |xt| in [0.2, 2]."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x0, v0 = rng.uniform(-2.5, 2.5, 2)
        xt = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 2.0)
        out.append((float(x0), float(v0), float(xt)))
    return out


def label(seq: tuple[tuple[float, int], ...]) -> str:
    """Compact branch label, e.g. ``U+ 0+ U- 0+ U+`` (U: full tension, 0: no tension)."""
    return " ".join(("U" if lv > 0 else "0") + ("+" if sd > 0 else "-") for lv, sd in seq)


def main(quick: bool = False) -> None:
    """Compare on 200 states (60 with --quick) and write bench/results/one_cable_agreement.*"""
    model = OneCable(max_crossings=6)
    insts = states(60 if quick else 200)
    by_branch: dict[str, list[float]] = defaultdict(list)
    mismatch: Counter[str] = Counter()
    failures = []
    for x0, v0, xt in insts:
        ex = solve_time_optimal(x0, v0, xt, m=model.m, u_max=model.u_max)
        nu = model.numeric(x0, v0, xt, raise_on_failure=False)
        key = label(ex.arc_sequence())
        if not nu.success:
            failures.append(((x0, v0, xt), nu.status.value))
            mismatch[key] += 1
            continue
        by_branch[key].append(abs(nu.tf - ex.tf) / ex.tf)
        if nu.arc_sequence() != ex.arc_sequence():
            mismatch[key] += 1
    rows = []
    for key in sorted(by_branch, key=lambda k: (len(k), k)):
        errs = by_branch[key]
        rows.append([key, len(errs) + (mismatch[key] if not errs else 0), mismatch[key],
                     max(errs), float(np.median(errs))])
    all_err = [e for v in by_branch.values() for e in v]
    write_results(
        "one_cable_agreement",
        "1-cable: refined numeric optimum vs analytic (Pontryagin) optimum",
        ["analytic arc sequence", "states", "sequence mismatches", "max rel. tf error",
         "median rel. tf error"],
        rows,
        {
            "states": len(insts),
            "branches": len(by_branch),
            "failures": len(failures),
            "sequence_mismatches": int(sum(mismatch.values())),
            "max_rel_tf_error": {"value": max(all_err), "unit": "1"},
        },
        notes=(f"{len(insts)} random states, {len(by_branch)} distinct arc sequences "
               f"(U: u = u_max, 0: u = 0; +/-: side of the origin). Numeric: multiple shooting "
               f"with N = {model.N} per phase on every admissible crossing count up to "
               f"{model.max_crossings}, then switching-time refinement; failures: {failures}."),
    )


if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__, quick=False)
