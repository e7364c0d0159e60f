"""Fig. 10: optimal tf at the optimal throwing angle over a grid of targets, and the radial-symmetry
check (same distance, several bearings, each optimum found by its own global search: spread of
the optimal tf). The quick version reads the lookup table instead (:func:`from_table`).

The grid is swept row by row, each target warm-started from its neighbour with alpha0 free
(:meth:`DavideMinTime.continue_from`); targets in a disc around the axis (inside the platform) are
left out. The symmetry check runs the full global optimisation at every bearing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from castopt.models.davide_ocp import DavideMinTime, DavideResult
from castopt.problems import load_problem_file


def _colours(n: int) -> list:
    """``n`` colours of a sequential colour map (one per stored height)."""
    import matplotlib.pyplot as plt

    return [plt.get_cmap("plasma")(0.1 + 0.8 * k / max(1, n - 1)) for k in range(n)]


def _heat_map(xs: np.ndarray, tf: np.ndarray, title: str):
    """The figure: tf over the (x, y) target grid on the left, an empty right panel."""
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    im = ax.pcolormesh(xs, xs, tf, shading="nearest", cmap="viridis")
    fig.colorbar(im, ax=ax, label="optimal tf [s]")
    ax.set_aspect("equal")
    ax.set_xlabel("target x [m]")
    ax.set_ylabel("target y [m]")
    ax.set_title(title)
    return fig, ax, bx


def global_optimum(solver: DavideMinTime, target: np.ndarray, quick: bool) -> DavideResult:
    """Global optimum over alpha0; ``quick``: an 8-angle sweep without continuation."""
    sweep = solver.sweep(target, n=8, continuation=False) if quick else None
    return solver.optimise(target, sweep=sweep)


def radial_spread(solver: DavideMinTime, distance: float, height: float, bearings: int,
                  quick: bool = False) -> dict[str, object]:
    """Optimal tf at ``bearings`` bearings of one distance; relative spread (max-min)/mean."""
    tfs, alphas, stats = [], [], []
    for k in range(bearings):
        beta = 2 * math.pi * k / bearings + 0.1
        target = np.array([distance * math.cos(beta), distance * math.sin(beta), height])
        res = global_optimum(solver, target, quick)
        tfs.append(res.tf)
        alphas.append(res.alpha0_relative)
        stats.append(res.status.value)
    arr = np.array(tfs)
    ok = all(s == "success" for s in stats)
    return {"distance": distance, "tf": tfs, "alpha0_relative": alphas, "status": stats,
            "relative_spread": float((arr.max() - arr.min()) / arr.mean()) if ok else None}


TABLE = Path(__file__).resolve().parents[2] / "lut" / "davide.h5"


def from_table(pf, path: Path = TABLE):
    """Quick preview: the heat map interpolated from the DAVIDE lookup table, and its entries.

    The table (``castopt lut build davide --out lut/davide.h5``) stores the optimum at the optimal
    throwing angle over distance x height at bearing 0; a query is rotated onto it, so the heat
    map is radially symmetric by construction (the symmetry itself is checked by solving, in
    ``castopt reproduce`` and the full figure). The right panel draws the stored entries, tf
    against distance, one line per stored height. The table is loaded with the digest check
    against the problem file, so a stale table is refused, not drawn.
    """

    from castopt.errors import TableError
    from castopt.lut.table import LookupTable

    table = LookupTable.load(path, expect=pf)
    z = pf.values["targets"]["height"]
    xs = np.linspace(-2.2, 2.2, 45)
    tf = np.full((len(xs), len(xs)), np.nan)
    for i, y in enumerate(xs):
        for j, x in enumerate(xs):
            entry = table.query((x, y, z))
            if entry.ok:
                tf[i, j] = float(entry["tf"])
    # the right panel shows what the table stores: one bearing (radial symmetry), so tf at
    # other bearings would repeat these curves; one line per stored height instead
    if tuple(table.axis_names) != ("distance", "height"):
        raise TableError(f"{path}: fig10 expects the axes ('distance', 'height'), the table has "
                         f"{tuple(table.axis_names)}")
    dist, heights = (np.asarray(a.values, dtype=float) for a in table.axes)
    stored: dict[str, list[float | None]] = {}
    fig, ax, bx = _heat_map(xs, tf, f"optimal tf at optimal α0 (z = {z:g} m), table range 1-2 m")
    colours = _colours(len(heights))
    for k, h in enumerate(heights):
        row = []
        for i in range(len(dist)):
            entry = table.point((i, k))
            row.append(float(entry["tf"]) if entry["status"] == "success" else None)
        stored[f"{h:.6g}"] = row
        vals = np.array([np.nan if v is None else v for v in row])
        bx.plot(dist, vals, "o-", ms=2.5, lw=1.0, color=colours[k], label=f"z = {h:+.2f} m")
    bx.set_xlabel("target distance [m]")
    bx.set_ylabel("optimal tf [s]")
    bx.set_title(f"stored entries: {len(dist)} distances x {len(heights)} heights "
                 "(bearing 0; other bearings are its rotations)", fontsize=9)
    bx.legend(fontsize=7, ncol=2, title="target height", title_fontsize=7)
    fig.suptitle(f"DAVIDE (g = {pf.values['model']['g']:g} m/s²) [quick: interpolated from "
                 f"{path.name}, multiple-shooting entries]")
    fig.tight_layout()
    fig.castopt_facts = {"table": str(path), "table_digest": table.attrs.get("digest"),
                         "distance": dist.tolist(), "stored_tf_by_height": stored}
    return fig


def make(overrides: dict[str, str] | None = None, quick: bool = False):
    """Heat map of optimal tf over the target grid; right panel: tf against distance of the grid
    targets and of the global optima solved independently at ``targets.bearings`` bearings per
    distance.

    ``quick``: interpolated from the DAVIDE lookup table (:func:`from_table`) instead of solved;
    the right panel then shows the table's stored entries by height.
    """

    pf = load_problem_file("davide_3d", overrides)
    if quick:
        return from_table(pf)
    solver = DavideMinTime.from_file(pf)
    tg = pf.values["targets"]
    n = 3 if quick else tg["grid_points"]
    ext = tg["grid_extent"]
    xs = np.linspace(-ext, ext, n)
    tf = np.full((n, n), np.nan)
    prev: DavideResult | None = None
    prev_beta = 0.0
    for i, y in enumerate(xs):
        cols = range(n) if i % 2 == 0 else range(n - 1, -1, -1)  # serpentine: neighbours
        for j in cols:
            target = np.array([xs[j], y, tg["height"]])
            if math.hypot(xs[j], y) < 0.5:
                continue
            beta = math.atan2(y, xs[j])
            res = (global_optimum(solver, target, quick) if prev is None or not prev.success
                   else solver.continue_from(target, prev, rotate_by=beta - prev_beta))
            if res.success:
                tf[i, j] = res.tf
                prev, prev_beta = res, beta
    fig, ax, bx = _heat_map(xs, tf, f"optimal tf at optimal α0 (z = {tg['height']:g} m)")
    r = np.hypot(*np.meshgrid(xs, xs))
    bx.plot(r.ravel(), tf.ravel(), "o", ms=4, label="grid targets")
    # quick: the symmetry check is left to `castopt reproduce`'s radial-symmetry claim
    dists = [] if quick else tg["distances"]
    bearings = tg["bearings"]
    checks = [radial_spread(solver, d, tg["height"], bearings, quick) for d in dists]
    for c in checks:
        bx.plot([c["distance"]] * len(c["tf"]), c["tf"], "kx", ms=8)
    if checks:
        bx.plot([], [], "kx", label=f"{bearings} bearings per distance")
    spread = [c["relative_spread"] for c in checks]
    bx.set_xlabel("target distance [m]")
    bx.set_ylabel("optimal tf [s]")
    bx.set_title("radial symmetry: spread " + ", ".join(
        "n/a" if s is None else f"{s:.1e}" for s in spread) if checks else
        "tf against target distance (quick: no bearing check)")
    bx.legend(fontsize=8)
    fig.suptitle(f"DAVIDE (g = {solver.geom.g:g} m/s²){' [quick]' if quick else ''}")
    fig.tight_layout()
    fig.castopt_facts = {"grid": xs.tolist(), "tf": [[None if not np.isfinite(v) else float(v)
                                                       for v in row] for row in tf],
                         "radial_symmetry": checks}
    return fig
