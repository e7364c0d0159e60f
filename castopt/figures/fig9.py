"""Fig. 9: optimal tf versus the throwing angle alpha0 for several target distances (DAVIDE).

Each curve is a sweep of fixed angles (relative to the target bearing) through one built NLP,
seeded from simulated flights and continued between neighbouring angles; the marked point is the
global optimum (local solve with alpha0 free from the best sweep points, then refinement). The
dashed line is the paper's 3 pi / 4 translated into castopt's conventions
(:func:`paper_angle_here`: 7 pi / 4 with the default omega0 > 0).
"""

from __future__ import annotations

import math

import numpy as np

from castopt.models.davide_ocp import DavideMinTime
from castopt.problems import load_problem_file

PAPER_ANGLE = 3 * math.pi / 4


def paper_angle_here(omega0: float) -> float:
    """The paper's optimum 3 pi / 4 as a castopt angle ``alpha0 - bearing`` in ``[0, 2 pi)``.

    The paper's value reads as counted from the platform to the target direction
    (``bearing - alpha0``) with its printed throw state, which is castopt's model with the
    opposite sense of rotation (docs/davide-3d.md). With ``omega0 < 0`` (the printed state) it is
    ``-3 pi / 4``; with ``omega0 > 0`` the mirror ``tf(phi; -w) = tf(pi - phi; w)`` maps it to
    ``pi + 3 pi / 4``.
    """
    return float((-PAPER_ANGLE if omega0 < 0 else math.pi + PAPER_ANGLE) % (2 * math.pi))


def make(overrides: dict[str, str] | None = None, quick: bool = False):
    """Optimal tf(alpha0) for the distances of ``targets.distances`` (g from the file).

    ``quick``: the middle distance only, 12 angles, no optimum (about 35 s instead of several
    minutes); the sweep is continued between neighbouring angles in both modes.
    """
    import matplotlib.pyplot as plt

    pf = load_problem_file("davide_3d", overrides)
    solver = DavideMinTime.from_file(pf)
    tg = pf.values["targets"]
    n = 12 if quick else 48
    distances = list(tg["distances"])
    if quick:  # one continued sweep (the middle distance) instead of rough ones for all
        distances = [distances[len(distances) // 2]]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    facts: dict[str, object] = {"g": solver.geom.g, "sweep_points": n, "distances": {}}
    for d in distances:
        target = np.array([d, 0.0, tg["height"]])
        sw = solver.sweep(target, n=n, continuation=True)
        line, = ax.plot(sw.relative, sw.tf, "o-", ms=3, label=f"d = {d:g} m")
        entry: dict[str, object] = {"alpha0_relative": sw.relative.tolist(),
                                    "tf": [None if not np.isfinite(t) else float(t) for t in sw.tf],
                                    "status": [s.value for s in sw.status]}
        if not quick:
            res = solver.optimise(target, sweep=sw)
            entry.update(optimum_status=res.status.value, tf_opt=res.tf,
                         alpha0_opt=res.alpha0_relative, defect=res.defect)
            if res.success:
                ax.plot([res.alpha0_relative], [res.tf], "*", ms=12, color=line.get_color())
        facts["distances"][str(d)] = entry
    for a in (0.0, math.pi, 2 * math.pi):
        ax.axvline(a, color="0.6", lw=0.8, ls=":")
    here = paper_angle_here(solver.geom.omega0)
    facts["paper_angle_alpha0_minus_bearing"] = here
    ax.axvline(here, color="k", lw=0.8, ls="--",
               label=f"paper's 3π/4 in these conventions ({here / math.pi:.2f}π)")
    ax.set_xlabel("throwing angle α0 − target bearing [rad]  (dotted: target in the platform "
                  "plane, infeasible)")
    ax.set_ylabel("optimal tf [s]")
    ax.set_xlim(0, 2 * math.pi)
    ax.set_title(f"DAVIDE: optimal tf vs throwing angle (g = {solver.geom.g:g} m/s², "
                 f"u ∈ [0, {solver.geom.u_max:g}] N)"
                 + (f"\n[quick: one distance, {n} angles, no optimum marked; full figure: "
                    "castopt figures fig9]" if quick else ""), fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.castopt_facts = facts
    return fig
