"""Full-scale radial-symmetry check of DAVIDE: global optimum (angle sweep, local solves,
refinement, independent check) at 3 distances x 8 bearings; prints the spread per distance.

Run: ``.venv/bin/python bench/check_davide_symmetry.py`` (about 10-20 minutes on 2 cores); the
slow test ``tests/test_davide_ocp.py::test_radial_symmetry_three_distances_eight_bearings``
asserts the same.
"""

from __future__ import annotations

import json
import math
import sys
from multiprocessing import Pool

import numpy as np

_SOLVER = None


def _solve(job: tuple[float, int]) -> tuple[float, int, str, float, float, float]:
    global _SOLVER
    from castopt.models.davide_ocp import DavideMinTime
    from castopt.problems import load_problem_file

    if _SOLVER is None:
        _SOLVER = DavideMinTime.from_file(load_problem_file("davide_3d"))
    d, k = job
    beta = 2 * math.pi * k / 8 + 0.1
    res = _SOLVER.optimise(np.array([d * math.cos(beta), d * math.sin(beta), 0.0]))
    return d, k, res.status.value, res.tf, res.alpha0_relative, res.defect


def main() -> int:
    """Run the 24 optimisations on all cores and print a JSON summary."""
    jobs = [(d, k) for d in (1.0, 1.5, 2.0) for k in range(8)]
    with Pool(2) as pool:
        rows = pool.map(_solve, jobs, chunksize=1)
    out = {}
    for d in (1.0, 1.5, 2.0):
        sel = [r for r in rows if r[0] == d]
        tf = np.array([r[3] for r in sel])
        out[str(d)] = {"status": [r[2] for r in sel], "tf": tf.tolist(),
                       "alpha0_relative": [r[4] for r in sel], "defect": [r[5] for r in sel],
                       "relative_spread": float((tf.max() - tf.min()) / tf.mean())}
    print(json.dumps(out, indent=1))
    ok = all(all(s == "success" for s in v["status"]) and v["relative_spread"] < 1e-6
             for v in out.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
