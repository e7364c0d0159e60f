"""Fig. 11: optimal tensions and states of one point-to-point motion without gravity (DAVIDE).

Cable-only bounds ``u in [0, u_max]`` (the problem statement; refined bang-bang solution at the
global throwing angle), and as a labelled comparison the paper's symmetric bounds
``u in [-10, 10]`` N (which need cables that push; grid solution at the same throwing angle).
"""

from __future__ import annotations

import numpy as np

from castopt.models.davide_ocp import DavideMinTime
from castopt.problems import load_problem_file


def point_to_point(g: float, target_key: str, overrides: dict[str, str] | None, quick: bool,
                   number: int):
    """The figure of one point-to-point motion at gravity ``g`` (shared by fig11 and fig12)."""
    import matplotlib.pyplot as plt

    pf = load_problem_file("davide_3d", overrides)
    tg = pf.values["targets"]
    target = np.asarray(tg[target_key], dtype=float)
    cable = DavideMinTime.from_file(pf, g=g)
    if quick:
        res = cable.solve_at(target, 5.4 + float(np.arctan2(target[1], target[0])))
    else:
        res = cable.optimise(target)
    paper = DavideMinTime.from_file(pf, g=g, u_lower=-tg["paper_bound"])
    paper_sol = None
    if res.grid is not None and res.grid.success:
        paper_sol = paper.solve_fixed(target, res.alpha0, guess=res.grid)
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex="col")
    facts: dict[str, object] = {"g": g, "target": target.tolist(), "cable_only": res.summary()}
    sols = [(f"cables, u ∈ [0, {cable.geom.u_max:g}] N",
             res.refined if res.success else res.grid, res.status.value)]
    if paper_sol is not None:
        sols.append((f"paper's symmetric bounds u ∈ [−{tg['paper_bound']:g}, "
                     f"{tg['paper_bound']:g}] N (comparison: cables would push)", paper_sol,
                     paper_sol.status.value))
        facts["paper_bounds"] = {"status": paper_sol.status.value, "tf": paper_sol.tf,
                                 "u_min": float(np.min(paper_sol.u))}
    for col, (label, sol, status) in enumerate(sols):
        if sol is None:
            continue
        t = sol.t
        for j in range(3):
            axes[0, col].step(t[:-1], sol.u[:, j], where="post", label=f"u{j + 1}")
        axes[0, col].set_ylabel("tension [N]")
        axes[0, col].set_title(f"{label}\ntf = {sol.tf:.4f} s, {status}", fontsize=9)
        axes[0, col].legend(fontsize=7)
        for j, name in enumerate("xyz"):
            axes[1, col].plot(t, sol.x[:, j], label=name)
            axes[2, col].plot(t, sol.x[:, 3 + j], label="v" + name)
        axes[1, col].set_ylabel("position [m]")
        axes[2, col].set_ylabel("velocity [m/s]")
        axes[2, col].set_xlabel("t [s]")
        axes[1, col].legend(fontsize=7)
        axes[2, col].legend(fontsize=7)
    fig.suptitle(f"Fig. {number}: point-to-point to {target.tolist()} m, g = {g:g} m/s², "
                 f"α0 = {res.alpha0:.4f} rad{' [quick]' if quick else ''}")
    fig.tight_layout()
    fig.castopt_facts = facts
    return fig


def make(overrides: dict[str, str] | None = None, quick: bool = False):
    """Point-to-point motion without gravity."""
    return point_to_point(0.0, "p2p_no_gravity", overrides, quick, 11)
