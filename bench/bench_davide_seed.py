"""DAVIDE 3D: the global optimum (throwing angle free) of a new target, from the table vs the
full global search.

For random in-domain targets (any bearing, horizontal distance 1.0-2.0 m, height -0.5..0.5 m)
two ways find the minimum time with the optimal throwing angle, refined to exact switching times
and checked by an independent integration:

* **seeded** (:func:`castopt.lut.davide_seed.optimum_from_table`): the committed table
  ``lut/davide.h5``, its grid cell's entries rotated by the target's bearing (the radial
  symmetry) and solved with the angle free by the active-set SQP, then the SQP refinement;
* **full global search** (:meth:`castopt.models.davide_ocp.DavideMinTime.optimise`): the sweep of
  ``sweep_points`` fixed angles from simulated flights (IPOPT, cold), free-angle solves from its
  best minima, the refinement; the reference for ``tf``.

The seeded solve time excludes loading the table (done once); both run in this process on the
same targets, interleaved. Run: ``python bench/run.py davide_seed`` (``--quick``: 5 targets).
"""

from __future__ import annotations

import math
import time

import numpy as np
from _common import count_successes, distribution, load_note, write_results

from castopt.lut.davide_seed import optimum_from_table
from castopt.lut.spec import SPEC_DIR
from castopt.lut.table import LookupTable
from castopt.models.davide_ocp import DavideMinTime
from castopt.problems import load_problem_file

#: tf agreement required between the seeded and the full search [s].
TF_TOL = 1e-6


def random_targets(n: int, seed: int = 2026) -> np.ndarray:
    """``n`` targets: uniform bearing, distance in [1, 2] m, height in [-0.5, 0.5] m."""
    rng = np.random.default_rng(seed)
    b = rng.uniform(-math.pi, math.pi, n)
    d = rng.uniform(1.0, 2.0, n)
    h = rng.uniform(-0.5, 0.5, n)
    return np.column_stack([d * np.cos(b), d * np.sin(b), h])


def main(quick: bool = False) -> None:
    """Solve the targets both ways; write ``bench/results/davide_seed.md`` / ``.json``."""
    n = 5 if quick else 20
    load0 = load_note()
    solver = DavideMinTime.from_file(load_problem_file("davide_3d"))
    table = LookupTable.load(SPEC_DIR / "davide.h5")
    targets = random_targets(n)
    optimum_from_table(solver, table, targets[0])  # compile the kernels (not timed)
    rows, per = [], []
    for k, tgt in enumerate(targets):
        seeded = optimum_from_table(solver, table, tgt)
        t0 = time.perf_counter()
        full = solver.optimise(tgt)
        t_full = time.perf_counter() - t0
        diff = seeded.result.tf - full.tf
        per.append({"target_m": tgt.tolist(), "seeded_status": seeded.result.status.value,
                    "seeded_source": seeded.source, "seeded_tf_s": seeded.result.tf,
                    "seeded_s": seeded.solve_time_s, "full_status": full.status.value,
                    "full_tf_s": full.tf, "full_s": t_full, "tf_difference_s": diff,
                    "seeded_alpha0_relative": seeded.result.alpha0_relative,
                    "full_alpha0_relative": full.alpha0_relative,
                    "seeded_message": seeded.result.message, "reason": seeded.reason})
        rows.append([k, f"{math.hypot(tgt[0], tgt[1]):.3f}", f"{tgt[2]:+.3f}",
                     f"{math.degrees(math.atan2(tgt[1], tgt[0])):+.0f}",
                     seeded.result.status.value, seeded.source, f"{seeded.result.tf:.9f}",
                     f"{1e3 * seeded.solve_time_s:.1f}", full.status.value, f"{full.tf:.9f}",
                     f"{t_full:.1f}", f"{diff:+.1e}"])
    ok_both = [p["seeded_status"] == "success" and p["full_status"] == "success" for p in per]
    pairs = list(zip(ok_both, per, strict=True))
    equal = [ok and abs(p["tf_difference_s"]) <= TF_TOL for ok, p in pairs]
    lower = sum(1 for ok, p in pairs if ok and p["tf_difference_s"] < -TF_TOL)
    higher = sum(1 for ok, p in pairs if ok and p["tf_difference_s"] > TF_TOL)
    seeded_s = [p["seeded_s"] for p in per]
    full_s = [p["full_s"] for p in per]
    from_table = sum(p["seeded_source"] == "table" for p in per)
    figures = {
        "targets": n, "tf_tolerance_s": TF_TOL,
        "seeded_successes": count_successes([p["seeded_status"] == "success" for p in per]),
        "full_successes": count_successes([p["full_status"] == "success" for p in per]),
        "seeded_from_table": from_table,
        "tf_equal_within_tolerance": count_successes(equal),
        "seeded_lower_by_more_than_tolerance": lower,
        "seeded_higher_by_more_than_tolerance": higher,
        "seeded_solve_s": distribution(seeded_s), "full_search_s": distribution(full_s),
        "full_over_seeded_median": float(np.median(full_s) / np.median(seeded_s)),
        "per_target": per, "load_at_start": load0, "load_at_end": load_note(),
    }
    notes = f"""
{n} random targets (seed 2026): bearing uniform in [-180, 180) deg, horizontal distance in
[1, 2] m, height in [-0.5, 0.5] m. Seeded from the committed table (`lut/davide.h5`, loaded
once): median solve time **{1e3 * np.median(seeded_s):.1f} ms** (p90
{1e3 * distribution(seeded_s)['p90']:.1f} ms, max {1e3 * max(seeded_s):.1f} ms; {from_table} of
{n} from the table, the others by the full search), full global search median
{np.median(full_s):.1f} s: {figures['full_over_seeded_median']:.0f} x. Statuses: seeded
{figures['seeded_successes']} / {n} success, full search {figures['full_successes']} / {n}.
tf equal to the full search's within {TF_TOL:g} s on **{figures['tf_equal_within_tolerance']}
of {n}**; seeded lower by more than that on {lower}, higher on {higher} (a lower tf is a better
optimum the full search missed: both are checked solutions of the same problem). Measured with
{load0} at the start and {load_note()} at the end: the machine is shared, so the times are
provisional.
"""
    write_results("davide_seed", "DAVIDE 3D: global optimum of a new target, table-seeded vs "
                  "full global search",
                  ["k", "distance [m]", "height [m]", "bearing [deg]", "seeded status",
                   "source", "seeded tf [s]", "seeded [ms]", "full status", "full tf [s]",
                   "full [s]", "seeded - full tf [s]"], rows, figures, notes)
    print(notes)


if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__)
