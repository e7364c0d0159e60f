"""Fig. 7: time-optimal trajectories of the one-cable mass in the phase plane, with the switching
curves (paper Sec. III-A, Problem 2)."""

from __future__ import annotations

import math
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from castopt.analytic.one_cable import solve_time_optimal, switching_curves

#: Initial states as (x0 / xt, v0 / V), V = sqrt(2 u_max xt / m): one per branch of
#: docs/one-cable.md.
STATES: tuple[tuple[float, float, str], ...] = (
    (0.2, 0.8, "direct: coast, brake"),
    (4.0, 0.0, "at rest beyond the target"),
    (1.0, 1.2, "overshoot: loop below the braking speed"),
    (0.0, 2.2, "overshoot: loop at the braking speed"),
    (-2.0, 0.0, "x < 0: switch at the crossing"),
    (-0.8, -0.4, "x < 0: full tension through the crossing"),
    (-2.0, 1.8, "x < 0, inward fast: three crossings"),
    (0.2, -2.0, "x > 0, inward fast"),
    (0.2, -0.9, "x > 0, inward"),
    (0.006, 0.0, "near the origin: energy pumped over swings"),
    (0.0, -0.3, "at the origin towards x < 0"),
)

CURVE_STYLE = {
    "braking": dict(color="black", lw=2.2, label="braking curve (last arc)"),
    "thrust_to_coast_pos": dict(color="tab:green", lw=1.4, ls="--",
                                label="switch u_max → 0 (moving inwards)"),
    "thrust_to_coast_neg": dict(color="tab:green", lw=1.4, ls="--", label=None),
    "coast_to_thrust_pos": dict(color="tab:purple", lw=1.4, ls="-.",
                                label="switch 0 → u_max (moving outwards)"),
    "coast_to_thrust_neg": dict(color="tab:purple", lw=1.4, ls="-.", label=None),
    "direct_boundary": dict(color="tab:orange", lw=1.4, ls=":",
                            label="direct / round the origin boundary"),
}


def _problem(overrides: dict[str, str] | None) -> tuple[float, float, float]:
    """m, u_max and xt from problems/one_cable.toml with ``--set`` overrides."""
    from castopt.problems import load_problem_file

    pf = load_problem_file("one_cable", overrides or None)
    model, defaults = pf.section("model"), pf.section("defaults")
    return float(model["m"]), float(model["u_max"]), float(defaults["xt"])


def make(overrides: dict[str, str] | None = None, quick: bool = False) -> plt.Figure:
    """Draw Fig. 7.

    Parameters
    ----------
    overrides
        ``--set`` values for problems/one_cable.toml (``m``, ``u_max``, ``xt``).
    quick
        Coarser switching curves.

    Returns
    -------
    matplotlib.figure.Figure
        With ``castopt_facts``: the instance and, per start, tf, crossings and arcs.
    """
    m, u_max, xt = _problem(overrides)
    a = u_max / m
    V = math.sqrt(2.0 * a * abs(xt))
    fig, ax = plt.subplots(figsize=(11.5, 7.0))
    facts: list[dict[str, Any]] = []
    xs, vs = [xt], [0.0]
    for rx, rv, label in STATES:
        x0, v0 = rx * xt, rv * V * math.copysign(1.0, xt)
        sol = solve_time_optimal(x0, v0, xt, m=m, u_max=u_max)
        for arc in sol.arcs:
            t = np.linspace(arc.t_start, arc.t_end, 80)
            x, v = sol.state(t)
            on = arc.level > 0.0
            ax.plot(x, v, color="tab:red" if on else "tab:blue", lw=1.6 if on else 1.3,
                    ls="-" if on else (0, (4, 2)))
            xs += list(x)
            vs += list(v)
        ax.plot([x0], [v0], "o", color="0.2", ms=5)
        facts.append({"label": label, "x0": x0, "v0": v0, "tf": sol.tf,
                      "crossings": len(sol.crossing_times),
                      "switches": len(sol.switching_times),
                      "arcs": [[a_.level, a_.side, a_.duration] for a_ in sol.arcs]})
    span_x = np.percentile(np.abs(xs), 99) * 1.08
    span_v = max(np.max(np.abs(vs)) * 1.05, 1.2 * V)
    curves = switching_curves(m, u_max, xt, speed_range=(2e-2, 1.05 * span_v / V),
                              n=60 if quick else 220)
    for name, style in CURVE_STYLE.items():
        x, v = curves[name]
        ax.plot(x, v, **style)
    ax.plot([xt], [0.0], marker="*", color="gold", mec="black", ms=16, ls="none")
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlim(-span_x, span_x)
    ax.set_ylim(-span_v, span_v)
    ax.set_xlabel("position x [m]")
    ax.set_ylabel("velocity v [m/s]")
    ax.set_title(f"Fig. 7 — time-optimal trajectories, m = {m:g} kg, u_max = {u_max:g} N, "
                 f"x_t = {xt:g} m")
    handles = [
        Line2D([], [], color="tab:red", lw=1.6, label="u = u_max"),
        Line2D([], [], color="tab:blue", lw=1.3, ls=(0, (4, 2)), label="u = 0"),
        *[Line2D([], [], **{k: v for k, v in s.items()}) for s in CURVE_STYLE.values()
          if s["label"]],
        Line2D([], [], marker="o", color="0.2", ls="none", label="initial states"),
        Line2D([], [], marker="*", color="gold", mec="black", ms=14, ls="none",
               label="target (x_t, 0)"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.25)
    fig.tight_layout()
    fig.castopt_facts = {"m": m, "u_max": u_max, "xt": xt, "braking_speed": V,
                         "trajectories": facts}
    return fig
