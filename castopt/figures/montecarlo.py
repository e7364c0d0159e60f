"""The Monte-Carlo study's figure: miss-distance CDF per controller and success rates with their
95 % Wilson intervals (from :func:`castopt.sim.montecarlo.run_montecarlo`'s result).

Controllers whose results nearly coincide (the variational and the re-solve controller do, on
most runs) stay distinguishable: every curve has its own line style and marker shape, the markers
of different curves sit at different trials (when there are more trials than curves), and the
pairs whose CDFs as drawn differ by at most :data:`COINCIDE` (misses within :data:`DRAWN_REL` of
each other counted equal, so that a few trials suffice) are named below the curves with their
largest difference.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Largest CDF difference (fraction of trials) at which two controllers are named as coinciding.
COINCIDE = 0.02
#: Misses closer than this fraction of each other count as equal when comparing drawn CDFs: on
#: the figure's log axis 1 % is a small fraction of a tick interval, so two curves whose trials
#: differ by less are drawn on top of each other whatever the number of trials.
DRAWN_REL = 0.01

_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P")
_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _misses(result: dict[str, Any], name: str) -> np.ndarray:
    """Sorted finite miss distances [m] of one controller."""
    return np.sort([r["miss"] for r in result["rows"] if r["controller"] == name
                    and math.isfinite(r["miss"])])


def cdf_gap(a: np.ndarray, b: np.ndarray, rel: float = 0.0) -> float:
    """Largest difference of the empirical CDFs of two samples (fraction of trials).

    With ``rel > 0``, values within a factor ``1 + rel`` of each other count as equal: the
    largest of ``F_a(x) - F_b(x (1 + rel))`` and ``F_b(x) - F_a(x (1 + rel))`` over ``x`` (for
    positive samples), so two samples whose sorted values pair up within ``rel`` have gap 0.
    """
    if a.size == 0 or b.size == 0:
        return math.nan
    x = np.union1d(a, b)
    fa = np.searchsorted(a, x, side="right") / a.size
    fb = np.searchsorted(b, x, side="right") / b.size
    if rel == 0.0:
        return float(np.max(np.abs(fa - fb)))
    fa_up = np.searchsorted(a, x * (1.0 + rel), side="right") / a.size
    fb_up = np.searchsorted(b, x * (1.0 + rel), side="right") / b.size
    return float(max(0.0, np.max(fa - fb_up), np.max(fb - fa_up)))


def coinciding(result: dict[str, Any], tol: float = COINCIDE) -> list[tuple[str, str, float]]:
    """Pairs of controllers whose miss CDFs, as drawn (below 1 mm at 1 mm; misses within
    :data:`DRAWN_REL` of each other equal), differ by at most ``tol``, with that difference."""
    names = list(result["summary"])
    misses = {n: np.maximum(_misses(result, n), 1e-3) for n in names}  # as drawn
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            gap = cdf_gap(misses[a], misses[b], DRAWN_REL)
            if math.isfinite(gap) and gap <= tol:
                out.append((a, b, gap))
    return out


def draw(result: dict[str, Any]) -> Any:
    """Miss-distance CDF per controller and success rates with their intervals.

    Parameters
    ----------
    result
        :func:`castopt.sim.montecarlo.run_montecarlo`'s result (``summary``, ``rows``,
        ``trials``, optionally ``catch_radius`` and ``feasible_fraction``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure; ``castopt_facts`` holds the coinciding pairs.
    """
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    s = result["summary"]
    names = list(s)
    k = len(names)
    for i, name in enumerate(names):
        m = _misses(result, name)
        if m.size == 0:
            continue
        # markers at about 12 trials per curve, shifted per controller so they never overlap
        step = max(1, m.size // 12)
        a.plot(1e3 * np.maximum(m, 1e-3), np.arange(1, m.size + 1) / m.size,
               _STYLES[i % len(_STYLES)], color=_COLOURS[i % len(_COLOURS)], lw=1.5,
               marker=_MARKERS[i % len(_MARKERS)], ms=5, mfc="none",
               markevery=(min(m.size - 1, (i * step) // max(1, k)), step), label=name)
    cr = result.get("catch_radius", 0.05)
    a.axvline(1e3 * cr, color="k", lw=0.6)
    a.text(1e3 * cr, 0.02, " catch radius", fontsize=7)
    pairs = coinciding(result)
    if pairs:
        note = "; ".join(f"{x} and {y} coincide (misses equal within {100 * DRAWN_REL:g} %: "
                         f"CDFs differ by at most {100 * g:.1f} % of trials)" for x, y, g in pairs)
        a.text(0.5, -0.2, note, transform=a.transAxes, ha="center", va="top", fontsize=7)
    a.set_xscale("log")
    a.set_xlabel("miss distance [mm] (below 1 mm drawn at 1 mm)")
    a.set_ylabel("fraction of trials")
    a.set_ylim(0.0, 1.02)
    a.legend(fontsize=8, loc="upper left")
    labels = ("static", "towards", "away", "moving", "feasible")
    w = 0.8 / max(1, k)
    for i, (name, e) in enumerate(s.items()):
        xs = np.arange(len(labels)) + i * w
        g = e["groups"]
        # a group without trials (e.g. "feasible" without the oracle) has no rate: no bar
        r = np.array([g[key]["rate"] if g[key]["n"] else math.nan for key in labels])
        lo = np.array([g[key]["ci95"][0] for key in labels])
        hi = np.array([g[key]["ci95"][1] for key in labels])
        err = np.vstack([np.maximum(0.0, r - lo), np.maximum(0.0, hi - r)])
        b.bar(xs, r, w, yerr=err, capsize=3, color=_COLOURS[i % len(_COLOURS)],
              hatch=("", "//", "..", "xx", "\\\\", "++")[i % 6], edgecolor="white", label=name)
    first = next(iter(s.values()))["groups"] if s else {}
    ticks = [f"{key}\n(n = {first[key]['n']})" if key in first else key for key in labels]
    b.set_xticks(np.arange(len(labels)) + 0.4 - w / 2, ticks)
    b.set_ylabel("success rate (95% Wilson CI)")
    b.set_ylim(0, 1.02)
    # above the axes, outside the bars
    b.legend(fontsize=8, ncol=k, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    feasible = result.get("feasible_fraction", math.nan)
    feasible = (f"feasible fraction {100 * feasible:.1f}%" if feasible is not None
                and math.isfinite(feasible) else "oracle not run: feasible fraction unknown")
    fig.suptitle(f"Monte Carlo, {result['trials']} trials ({feasible})")
    fig.tight_layout()
    fig.castopt_facts = {"coinciding": [{"controllers": [x, y], "max_cdf_difference": g}
                                        for x, y, g in pairs]}
    return fig
