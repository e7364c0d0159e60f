"""Lookup-table builds: throughput with 1 and 2 workers, warm vs cold starts, NLP built once vs
rebuilt per point.

Baselines, as a user without the table layer would write them:

* *rebuild per point*: construct the problem object (and so its CasADi NLPs) for every grid
  point and solve it cold — the obvious loop over ``OneCable(...).numeric(x0, v0, xt)``-style
  calls;
* *cold*: NLPs built once per process, every point started from the problem's own guess;
* *warm* (the table builder): NLPs built once, each point warm-started from the previous point of
  its batch.

Problems: the numerical 1-cable problem (multiple shooting on phases split at x = 0, one NLP per
admissible number of crossings, plus switching-time refinement) and the planar constant-tension
Problem 10. Throughput is measured end to end through :func:`castopt.lut.build.build_table`
(process pool, spawn and NLP construction included), per-point figures in one process.

Run: ``python bench/run.py lut`` (``--quick``: smaller grids).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from _common import distribution, write_results

from castopt.lut.build import batch_indices, build_table, grid_points
from castopt.lut.spec import BuildSpec, load_spec


def one_cable_spec(quick: bool) -> BuildSpec:
    """Numeric 1-cable on a grid right of the origin (2 or 4 crossings tried per point)."""
    return load_spec("one_cable", {
        "options.method": "numeric", "options.samples": "21",
        "grid.x0.start": "0.6", "grid.x0.stop": "1.4", "grid.x0.num": "3" if quick else "4",
        "grid.v0.start": "-0.5", "grid.v0.stop": "0.5", "grid.v0.num": "4" if quick else "6",
        "table.batch_size": "4" if quick else "6"})


def planar_spec(quick: bool) -> BuildSpec:
    """Planar constant-tension table: a few target lines."""
    return load_spec("planar_steering", {
        "grid.elapsed.num": "2", "grid.elapsed.stop": "0.1",
        "grid.tension_held.num": "1" if quick else "2", "grid.tension_held.stop": "0.2",
        "grid.target_offset.num": "8" if quick else "11", "table.batch_size": "11"})


def planar_throughput_spec(quick: bool) -> BuildSpec:
    """A larger planar grid for the throughput figures (worker start-up amortised)."""
    return load_spec("planar_steering", {
        "grid.elapsed.num": "2", "grid.elapsed.stop": "0.1",
        "grid.tension_held.num": "1" if quick else "2", "grid.tension_held.stop": "0.2",
        "grid.target_offset.num": "21", "table.batch_size": "21"})


def per_point(spec: BuildSpec) -> dict[str, dict[str, list[float]]]:
    """Per-point wall time, CPU time and iterations: warm, cold (NLPs built once), rebuilt.

    The three modes are interleaved batch by batch so that a varying machine load affects them
    alike; CPU seconds (``time.process_time``) are the load-independent measure.
    """
    worker = spec.table_adapter.make_worker()
    batches = batch_indices(spec)
    # build every NLP once before timing (first point of every batch, discarded)
    for b in batches:
        worker.solve_batch(grid_points(spec, b[:1]), b[:1], warm_start=False)
    out: dict[str, dict[str, list[float]]] = {
        m: {"time": [], "cpu": [], "iterations": [], "success": [0]}
        for m in ("warm", "cold", "rebuild")}
    for b in batches:
        pts = grid_points(spec, b)
        for mode, warm in (("warm", True), ("cold", False)):
            c0 = time.process_time()
            r = worker.solve_batch(pts, b, warm_start=warm)
            cpu = (time.process_time() - c0) / len(b)
            out[mode]["time"] += list(r["solve_time"])
            out[mode]["cpu"] += [cpu] * len(b)
            out[mode]["iterations"] += list(r["iterations"].astype(float))
            out[mode]["success"][0] += int(np.sum(r["status"] == 0))
        for k, i in enumerate(b):
            t0, c0 = time.perf_counter(), time.process_time()
            fresh = spec.table_adapter.make_worker()  # a new problem object: NLPs rebuilt
            r = fresh.solve_batch(pts[k:k + 1], np.array([i]), warm_start=False)
            out["rebuild"]["time"].append(time.perf_counter() - t0)
            out["rebuild"]["cpu"].append(time.process_time() - c0)
            out["rebuild"]["iterations"].append(float(r["iterations"][0]))
            out["rebuild"]["success"][0] += int(r["status"][0] == 0)
    return out


def throughput(spec: BuildSpec, workers: int) -> float:
    """Points per second of a full build with a process pool of ``workers``."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        build_table(spec, Path(tmp) / "t.h5", workers=workers, progress=False)
        return spec.n_points / (time.perf_counter() - t0)


def main(quick: bool = False) -> None:
    """Run the benchmark and write ``bench/results/lut.md`` / ``.json``."""
    import os

    rows: list[list[object]] = []
    figures: dict[str, object] = {}
    load0 = os.getloadavg()[0]
    for label, spec, big in (("one_cable numeric", one_cable_spec(quick), one_cable_spec(quick)),
                             ("planar constant tension", planar_spec(quick),
                              planar_throughput_spec(quick))):
        pp = per_point(spec)
        med = {m: distribution(pp[m]["time"])["median"] for m in pp}
        cpu = {m: float(np.mean(pp[m]["cpu"])) for m in pp}
        it = {m: float(np.mean(pp[m]["iterations"])) for m in pp}
        rate1 = throughput(big, 1)
        rate2 = throughput(big, 2)
        rows += [
            [label, "points (per-point figures / throughput)", f"{spec.n_points} / {big.n_points}",
             "", ""],
            [label, "build throughput, 1 worker [points/s]", rate1, "", ""],
            [label, "build throughput, 2 workers [points/s]", rate2, "2w / 1w", rate2 / rate1],
            [label, "mean CPU time per point, warm [s]", cpu["warm"], "", ""],
            [label, "mean CPU time per point, cold [s]", cpu["cold"], "cold / warm",
             cpu["cold"] / cpu["warm"]],
            [label, "mean CPU time per point, NLP rebuilt per point [s]", cpu["rebuild"],
             "rebuild / warm", cpu["rebuild"] / cpu["warm"]],
            [label, "median wall time per point, warm [s]", med["warm"], "", ""],
            [label, "median wall time per point, cold [s]", med["cold"], "cold / warm",
             med["cold"] / med["warm"]],
            [label, "median wall time per point, NLP rebuilt [s]", med["rebuild"],
             "rebuild / warm", med["rebuild"] / med["warm"]],
            [label, "mean IPOPT iterations per point, warm", it["warm"], "", ""],
            [label, "mean IPOPT iterations per point, cold", it["cold"], "cold / warm",
             it["cold"] / it["warm"]],
            [label, "successful points warm / cold / rebuild",
             f"{pp['warm']['success'][0]} / {pp['cold']['success'][0]} / "
             f"{pp['rebuild']['success'][0]}", "", ""],
        ]
        figures[label] = {
            "points": spec.n_points,
            "throughput_points": big.n_points,
            "throughput_1_worker": {"value": rate1, "unit": "points/s"},
            "throughput_2_workers": {"value": rate2, "unit": "points/s"},
            "speedup_2_workers": {"value": rate2 / rate1, "unit": ""},
            "wall_time_per_point": {m: {**distribution(pp[m]["time"]), "unit": "s"} for m in pp},
            "cpu_time_per_point_mean": {m: {"value": cpu[m], "unit": "s"} for m in pp},
            "iterations_per_point": {m: distribution(pp[m]["iterations"]) for m in pp},
            "ratio_cold_over_warm_cpu": cpu["cold"] / cpu["warm"],
            "ratio_rebuild_over_warm_cpu": cpu["rebuild"] / cpu["warm"],
            "ratio_rebuild_over_cold_cpu": cpu["rebuild"] / cpu["cold"],
            "ratio_cold_over_warm_iterations": it["cold"] / it["warm"],
            "successes": {m: pp[m]["success"][0] for m in pp},
        }
    figures["load_average_at_start"] = load0
    notes = f"""
Per-point CPU times (process time, insensitive to other load on the machine) and wall-clock times
of one point's solve inside a worker (all its NLP solves:
every admissible crossing count and the refinement for the 1-cable problem; the NLP, its polish
and the kernel scan for the planar one), NLPs already built, except "rebuilt per point", which
constructs the problem object and its NLPs for every point (what a loop over fresh problem
objects costs). Warm: each point starts from the previous point of its batch (the table
builder's mode); cold: from the problem's own initial guess. Throughput: a whole
`build_table` with a spawned process pool, worker start-up and NLP construction included, so the
2-worker speed-up is below 2 on small grids and when the machine's 2 cores are shared
(1-minute load average {load0:.1f} at the start).
"""
    write_results("lut", "Lookup-table builds: workers, warm starts, NLP reuse",
                  ["problem", "measure", "value", "ratio", "ratio value"], rows, figures, notes)


if __name__ == "__main__":  # pragma: no cover
    import sys

    main(quick="--quick" in sys.argv)
