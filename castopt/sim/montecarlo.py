"""Monte-Carlo study of the three steering controllers in the closed loop.

Each trial draws a target start ``x0 ~ U[x0_min, x0_max]`` on the ground, a motion (static with
probability ``p_static``, else constant velocity at ``speed ~ U(0, 0.5]`` m/s towards or away from
the base with equal probability), the camera noise ``sigma ~ U[2, 6]`` mm, and the plant's
parameters ``m1, l1, I1, m3, I3, a1`` each scaled by ``U[0.95, 1.05]`` (the controllers keep the
nominal model). The startup swing and throw are simulated once per trial on the perturbed plant;
every controller then steers the same throw against the same target motion and noise stream
(common random numbers, so differences between controllers are not sampling noise of the
scenarios). Trials run in a process pool on every core, with a progress bar.

Reported per controller: success rate (caught: the end-effector reaches the target height within
``catch_radius``) with its 95 % Wilson interval, overall and for static / moving targets; the
miss-distance distribution; the tension total variation; slack-tether events.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from castopt.errors import ParameterError

CONTROLLERS = ("impulse", "variational", "resolve")
PERTURBED = ("a1", "l1", "m1", "I1", "m3", "I3")


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def sample_trials(n: int, seed: int = 0, x0_range: tuple[float, float] = (1.5, 1.9),
                  p_static: float = 0.2, max_speed: float = 0.5,
                  param_error: float = 0.05) -> list[dict[str, Any]]:
    """The trial scenarios (plain dicts, reproducible from ``seed``)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        static = rng.random() < p_static
        speed = 0.0 if static else float(rng.uniform(0.0, max_speed))
        out.append({
            "trial": i, "x0": float(rng.uniform(*x0_range)),
            "speed": speed, "direction": float(rng.choice([-1.0, 1.0])),
            "sigma": float(rng.uniform(0.002, 0.006)),
            "scale": {k: float(rng.uniform(1 - param_error, 1 + param_error)) for k in PERTURBED},
            "seed": int(rng.integers(0, 2**31 - 1)),
        })
    return out


_WORKER: dict[str, Any] = {}


def _init_worker(overrides: dict[str, str], table_path: str | None) -> None:
    from castopt.online.table import default_table
    from castopt.problems import load_problem_file

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    pf = load_problem_file("planar_manipulator", overrides)
    _WORKER["values"] = pf.values
    # the lookup table, with the digest check against this problem (None: no variational)
    _WORKER["table"] = default_table(pf.values, path=table_path) if table_path else None


def run_trial(trial: dict[str, Any], controllers: tuple[str, ...] = CONTROLLERS,
              values: dict | None = None, table: Any = None) -> list[dict[str, Any]]:
    """One scenario, every controller on the same throw; one row per controller."""
    from castopt.models.planar_manipulator import PlanarManipulatorParams
    from castopt.online.controllers import make_controller
    from castopt.sim.closed_loop import Camera, ClosedLoop, TargetMotion, startup

    values = values or _WORKER["values"]
    table = table or _WORKER.get("table")
    nominal = PlanarManipulatorParams.from_mapping(values["model"])
    P_ctrl = nominal.as_array()
    model = dict(values["model"])
    for k, s in trial["scale"].items():
        model[k] = float(model[k]) * s
    P_plant = PlanarManipulatorParams.from_mapping(model).as_array()
    plant_values = {**values, "model": model}
    target = (trial["x0"], float(values["task"]["target_y"]))
    st = startup(plant_values, target, P_plant)
    rows = []
    for name in controllers:
        kind = "static" if trial["speed"] == 0.0 else "constant_velocity"
        motion = TargetMotion(target, kind, speed=trial["speed"],
                              direction=(trial["direction"], 0.0))
        cam = Camera(motion, float(values["task"]["vision_period"]), 0.02, trial["sigma"],
                     seed=trial["seed"])
        ctrl = make_controller(name, P_ctrl, float(values["sim"]["dt"]), values, table=table)
        row = {"trial": trial["trial"], "controller": name, "x0": trial["x0"],
               "speed": trial["speed"], "direction": trial["direction"],
               "sigma": trial["sigma"]}
        if st is None:
            row.update(thrown=False, caught=False, miss=math.inf, tv=0.0, slack=0,
                       status="no_throw")
        else:
            r = ClosedLoop(plant_values, ctrl, motion, cam, plant_P=P_plant).run(st)
            s = r.summary
            row.update(thrown=True, caught=s["caught"], miss=s["miss"],
                       tv=s["tension_total_variation"], slack=s["slack_events"],
                       flight=s["flight_time"], ctrl_time=s["controller_time"],
                       decisions=s["decisions"], status=s["controller_status"],
                       sim_wall=s["wall_time"])
        rows.append(row)
    return rows


def run_montecarlo(trials: int, seed: int = 0, workers: int | None = None,
                   controllers: tuple[str, ...] = CONTROLLERS,
                   overrides: dict[str, str] | None = None, progress: bool = True,
                   table_path: str | None = None) -> dict[str, Any]:
    """Run the study; returns ``{"rows": [...], "summary": {...}, "wall_time": s}``.

    The variational controller's table is ``table_path`` (a ``planar_online`` lookup table,
    digest-checked against the problem) or the one :func:`castopt.online.table.resolve_table`
    finds for it: ``lut/planar_online.h5``, a cached table, or one built in this process
    before the workers start (``table_source`` of the result says which).
    """
    from castopt.online.table import resolve_table
    from castopt.problems import load_problem_file

    if int(trials) != trials or trials < 1:
        raise ParameterError("trials", f"must be an integer >= 1, got {trials}")
    if int(seed) != seed or seed < 0:
        raise ParameterError("seed", f"must be an integer >= 0, got {seed}")
    if workers is not None and (int(workers) != workers or workers < 1):
        raise ParameterError("workers", f"must be an integer >= 1 or None (all cores), got "
                             f"{workers}")
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown or not controllers:
        raise ParameterError("controllers", f"unknown {unknown}; expected some of {CONTROLLERS}")
    overrides = overrides or {}
    pf = load_problem_file("planar_manipulator", overrides)
    path, source = None, None
    if "variational" in controllers:
        if table_path is None:
            found, _, origin = resolve_table(pf.values)  # built once, before the workers
            path, source = str(found), origin
        else:
            path, source = str(table_path), "given"
    scen = sample_trials(trials, seed)
    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=trials, desc="montecarlo", unit="trial")
    if workers <= 1:
        _init_worker(overrides, path)
        for tr in scen:
            rows.extend(run_trial(tr, controllers))
            if bar:
                bar.update(1)
    else:
        chunk = max(1, min(20, trials // (4 * workers) or 1))
        batches = [scen[i:i + chunk] for i in range(0, trials, chunk)]
        with ProcessPoolExecutor(workers, initializer=_init_worker,
                                 initargs=(overrides, path)) as ex:
            futs = {ex.submit(_run_batch, b, controllers): len(b) for b in batches}
            for f in as_completed(futs):
                rows.extend(f.result())
                if bar:
                    bar.update(futs[f])
    if bar:
        bar.close()
    wall = time.perf_counter() - t0
    rows.sort(key=lambda r: (r["trial"], controllers.index(r["controller"])))
    return {"rows": rows, "summary": summarise(rows, controllers), "wall_time": wall,
            "trials": trials, "seed": seed, "workers": workers,
            "table_source": None if path is None else f"{source}: {path}"}


def _run_batch(batch: list[dict[str, Any]], controllers: tuple[str, ...]) -> list[dict]:
    out: list[dict[str, Any]] = []
    for tr in batch:
        out.extend(run_trial(tr, controllers))
    return out


def summarise(rows: list[dict[str, Any]], controllers: tuple[str, ...]) -> dict[str, Any]:
    """Per controller: success rates with Wilson intervals, miss distribution, TV, slack."""
    out: dict[str, Any] = {}
    for name in controllers:
        rs = [r for r in rows if r["controller"] == name]
        entry: dict[str, Any] = {}
        for label, sel in (("all", rs), ("static", [r for r in rs if r["speed"] == 0.0]),
                           ("moving", [r for r in rs if r["speed"] > 0.0]),
                           ("moving_towards", [r for r in rs if r["speed"] > 0.0
                                               and r["direction"] < 0]),
                           ("moving_away", [r for r in rs if r["speed"] > 0.0
                                            and r["direction"] > 0])):
            k = sum(bool(r["caught"]) for r in sel)
            lo, hi = wilson_interval(k, len(sel))
            entry[label] = {"n": len(sel), "caught": k,
                            "rate": k / len(sel) if sel else math.nan, "ci95": [lo, hi]}
        miss = np.array([r["miss"] for r in rs], float)
        fin = miss[np.isfinite(miss)]
        entry["miss_m"] = {q: float(np.percentile(fin, p)) if fin.size else math.nan
                           for q, p in (("p10", 10), ("median", 50), ("p90", 90), ("p99", 99))}
        entry["miss_m"]["mean"] = float(fin.mean()) if fin.size else math.nan
        tv = np.array([r["tv"] for r in rs], float)
        entry["tension_tv_N"] = {"median": float(np.median(tv)), "mean": float(tv.mean()),
                                 "p90": float(np.percentile(tv, 90))}
        sl = np.array([r["slack"] for r in rs], float)
        entry["slack_events"] = {"total": int(sl.sum()), "trials_with": int(np.sum(sl > 0)),
                                 "mean": float(sl.mean())}
        ct = [r.get("ctrl_time", 0.0) / max(1, r.get("decisions", 1)) for r in rs]
        entry["compute_per_decision_s_median"] = float(np.median(ct))
        out[name] = entry
    return out


def markdown_table(result: dict[str, Any]) -> str:
    """The study's table (Markdown)."""
    s = result["summary"]
    lines = ["| controller | success (all) | 95% CI | static | moving | 95% CI (moving) | "
             "towards base | away | miss median [mm] | miss p90 [mm] | tension TV median [N] | "
             "slack events (trials) |", "|" + "---|" * 12]

    def pct(e: dict) -> str:
        return f"{100 * e['rate']:.1f}% ({e['caught']}/{e['n']})" if e["n"] else "-"

    def ci(e: dict) -> str:
        return f"[{100 * e['ci95'][0]:.1f}, {100 * e['ci95'][1]:.1f}]%"

    for name, e in s.items():
        lines.append(
            f"| {name} | {pct(e['all'])} | {ci(e['all'])} | {pct(e['static'])} | "
            f"{pct(e['moving'])} | {ci(e['moving'])} | {pct(e['moving_towards'])} | "
            f"{pct(e['moving_away'])} | {1e3 * e['miss_m']['median']:.1f} | "
            f"{1e3 * e['miss_m']['p90']:.1f} | {e['tension_tv_N']['median']:.2f} | "
            f"{e['slack_events']['total']} ({e['slack_events']['trials_with']}) |")
    return "\n".join(lines)


def figure(result: dict[str, Any]) -> Any:
    """Miss-distance CDF per controller and success rates with their intervals."""
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    s = result["summary"]
    for name in s:
        m = np.sort([r["miss"] for r in result["rows"] if r["controller"] == name
                     and math.isfinite(r["miss"])])
        a.plot(1e3 * m, np.arange(1, m.size + 1) / max(1, m.size), label=name)
    cr = result.get("catch_radius", 0.05)
    a.axvline(1e3 * cr, color="k", lw=0.6)
    a.set_xscale("log")
    a.set_xlabel("miss distance [mm]")
    a.set_ylabel("fraction of trials")
    a.legend()
    labels = ("static", "moving_towards", "moving_away", "all")
    w = 0.8 / max(1, len(s))
    for i, (name, e) in enumerate(s.items()):
        xs = np.arange(len(labels)) + i * w
        r = [e[k]["rate"] for k in labels]
        err = np.array([[e[k]["rate"] - e[k]["ci95"][0], e[k]["ci95"][1] - e[k]["rate"]]
                        for k in labels]).T
        b.bar(xs, r, w, yerr=err, capsize=3, label=name)
    b.set_xticks(np.arange(len(labels)) + 0.4 - w / 2, labels)
    b.set_ylabel("success rate (95% Wilson CI)")
    b.legend()
    fig.suptitle(f"Monte Carlo, {result['trials']} trials")
    fig.tight_layout()
    return fig
