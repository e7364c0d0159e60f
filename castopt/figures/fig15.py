"""Fig. 15: end-effector trajectories of the planar manipulator under the impulse-based law.

A: static ground target; B: the same throw, the target moved closer after the throw, so the
braking time comes earlier. Drawn from :func:`castopt.sim.experiment.impulse_casts` (the one
closed loop).
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from castopt.models.planar_swing import PHASE_BRAKED, PHASE_FLIGHT
from castopt.sim.closed_loop import ClosedLoopResult


def draw(results: Sequence[ClosedLoopResult], labels: Sequence[str]) -> plt.Figure:
    """End-effector path (swing, free flight, braked swing), H, the target(s) and the ground."""
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    colours = ["tab:blue", "tab:red", "tab:green"]
    facts = {}
    named: set[str] = set()

    def once(text: str) -> str | None:
        """``text`` the first time (items shared by the casts are named once)."""
        if text in named:
            return None
        named.add(text)
        return text

    for k, (r, label, c) in enumerate(zip(results, labels, colours, strict=False)):
        # the casts share their throw: earlier ones are drawn wider, under the later ones
        lw = 1.6 + 1.6 * (min(len(results), len(labels)) - 1 - k)
        full = r.full_log()
        ee, ph = full["ee"], full["phase"]
        swing = ph <= 1
        ax.plot(ee[swing, 0], ee[swing, 1], color="0.75", lw=0.6,
                label=once("startup swing (end-effector)"))
        fl = ph == PHASE_FLIGHT
        br = ph == PHASE_BRAKED
        ax.plot(ee[fl, 0], ee[fl, 1], color=c, lw=lw, label=f"{label}: free flight (parabola)")
        ax.plot(ee[br, 0], ee[br, 1], color=c, lw=lw, ls="--",
                label=f"{label}: braked (circle about H)")
        s = r.summary
        if np.any(br):
            i = int(np.argmax(br))
            ax.plot(*ee[i, :2], "o", color=c, ms=5, label=f"{label}: brake engaged")
            ax.plot(*full["H"][i], "k+", ms=9, label=once("H (tether exit) at the brake"))
        # where the target was when the cast ended (a moving target is not at its start)
        tgt = s.get("target_moved_to") or s.get("target_at_end") or s.get("target",
                                                                          s["target_start"])
        ax.plot(*tgt, "*", color=c, ms=14, mec="k", label=f"{label}: target, miss "
                f"{1000 * s['miss']:.1f} mm")
        facts[label] = {"miss_m": s["miss"], "caught": s["caught"], "t_throw": s.get("t_throw"),
                        "t_brake": s.get("t_brake"), "target": tgt}
    base = results[0].log["P"][:2]
    ax.plot(*base, "ks", ms=7, label="base")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Impulse-based control: end-effector trajectories (Fig. 15)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    fig.castopt_facts = {"casts": facts}
    return fig


def make(overrides: dict[str, str] | None = None, quick: bool = False) -> plt.Figure:
    """Simulate casts A and B (``quick``: A only) and draw them."""
    from castopt.sim.experiment import impulse_casts

    results = impulse_casts(overrides, quick)
    return draw(results, ["A", "B"][: len(results)])
