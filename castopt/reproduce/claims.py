"""The paper's claims, each checked by measuring through the library and judging the measurement.

A claim is a :class:`ClaimCheck`: ``measure(quick)`` computes numbers now, through the library,
and returns them as a dict; ``judge(measured)`` turns that dict into a :class:`Claim` -- the
verdict (``agree``) and every sentence that depends on a result are chosen from the measured
numbers, so no result is written into this module. The paper's side of each claim (``paper``)
is a fixed quotation of the paper. Add a claim by writing both functions and listing the check
in :data:`CLAIMS`; ``tests/test_reproduce_claims.py`` feeds every judge synthetic measurements
of both outcomes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from castopt.reproduce.claim import Claim

Measured = dict[str, Any]


class ClaimCheck:
    """One claim: ``measure(quick) -> dict`` then ``judge(dict) -> Claim``.

    Calling the check (``check(quick=...)``) does both; :func:`castopt.reproduce.run` calls it.
    """

    def __init__(self, measure: Callable[[bool], Measured], judge: Callable[[Measured], Claim]
                 ) -> None:
        self.measure = measure
        self.judge = judge
        self.__name__ = measure.__name__.removeprefix("measure_")
        self.__doc__ = measure.__doc__

    def __call__(self, quick: bool = False) -> Claim:
        return self.judge(self.measure(quick))

    def __repr__(self) -> str:
        return f"ClaimCheck({self.__name__})"


def _wrap_pi(angle: float) -> float:
    """``angle`` wrapped to ``(-pi, pi]``."""
    a = math.fmod(angle + math.pi, 2 * math.pi)
    return (a + 2 * math.pi if a <= 0 else a) - math.pi


# ---------------------------------------------------------------------------- 1-cable bang-bang
#: Largest relative tf error between the numerical and the closed-form optimum for agreement.
BANG_BANG_TF_TOL = 1e-8


def measure_one_cable_bang_bang(quick: bool = False) -> Measured:
    """Bang-bang optimal controls of the 1-cable case (Sec. III-A)."""
    from castopt.analytic.one_cable import solve_time_optimal
    from castopt.models.one_cable import OneCable
    from castopt.problems import load_problem_file

    model = OneCable.from_file(load_problem_file("one_cable"))
    rng = np.random.default_rng(2024)
    n = 6 if quick else 40
    n_bang, worst, n_ok, same = 0, 0.0, 0, 0
    for _ in range(n):
        x0, v0 = rng.uniform(-2.0, 2.0, 2)
        xt = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 2.0))
        exact = solve_time_optimal(float(x0), float(v0), xt, m=model.m, u_max=model.u_max)
        numeric = model.numeric(float(x0), float(v0), xt, raise_on_failure=False)
        if not numeric.success:
            continue
        n_ok += 1
        levels = np.unique(numeric.refined.u)
        n_bang += bool(np.all(np.isin(levels, [0.0, model.u_max])))
        worst = max(worst, abs(numeric.tf - exact.tf) / exact.tf)
        same += numeric.arc_sequence() == exact.arc_sequence()
    return {"states": n, "successes": n_ok, "bang_bang": n_bang, "same_arc_sequence": same,
            "max_rel_tf_error": worst if n_ok else math.nan}


def judge_one_cable_bang_bang(m: Measured) -> Claim:
    """Agree when every numerical optimum succeeded, is bang-bang, has the closed form's arcs
    and its tf to :data:`BANG_BANG_TF_TOL`."""
    n = m["states"]
    failed = []
    if m["successes"] < n:
        failed.append(f"{n - m['successes']} solves failed")
    if m["bang_bang"] < m["successes"]:
        failed.append(f"{m['successes'] - m['bang_bang']} optima are not bang-bang")
    if m["same_arc_sequence"] < m["successes"]:
        failed.append(f"{m['successes'] - m['same_arc_sequence']} arc sequences differ from "
                      "the closed form")
    if not m["max_rel_tf_error"] <= BANG_BANG_TF_TOL:
        failed.append(f"the largest tf error {m['max_rel_tf_error']:.1e} exceeds "
                      f"{BANG_BANG_TF_TOL:.0e}")
    agree = not failed
    verdict = (f"all {n} optima are bang-bang with the closed form's arcs and tf" if agree
               else "; ".join(failed))
    return Claim(
        "bang-bang optimal controls (1 cable)",
        "optimal controls are bang-bang, u in {0, u_max}",
        f"{m['bang_bang']}/{n} numerical optima bang-bang ({m['successes']} solved); tf = "
        f"analytic to {m['max_rel_tf_error']:.1e} (rel.); arc sequence as the closed form: "
        f"{m['same_arc_sequence']}/{n}",
        agree,
        "multiple shooting on phases split at x = 0, then switching-time refinement, against "
        f"the closed-form Pontryagin solution on {n} random initial states; in this run "
        f"{verdict}",
        dict(m),
    )


# ---------------------------------------------------------------------------- braking time
def measure_braking_time_earlier(quick: bool = False) -> Measured:
    """The braking time moves earlier when the target comes closer (Sec. II-B-1, IV-C)."""
    from castopt.analytic.ballistic import solve_braking
    from castopt.problems import load_model

    steering = load_model("planar_steering")
    state, H, g = steering.xi0, steering.H, steering.model.g
    xs = np.linspace(2.0, 1.5, 6 if quick else 26)
    tbs = []
    for x in xs:
        sol = solve_braking(state, H, (float(x), 0.0), g=g)
        tbs.append(sol.t_b if sol.reachable else math.nan)
    return {"target_x": xs.tolist(), "t_b": tbs}


def judge_braking_time_earlier(m: Measured) -> Claim:
    """Agree when every braking time exists and they strictly decrease as the target nears."""
    xs, tbs = np.asarray(m["target_x"], float), np.asarray(m["t_b"], float)
    finite = bool(np.all(np.isfinite(tbs)))
    rises = [i for i in range(len(tbs) - 1) if not tbs[i + 1] < tbs[i]]
    agree = finite and not rises
    if agree:
        verdict = "t_b strictly decreases as the target comes closer"
    elif not finite:
        verdict = (f"{int(np.sum(~np.isfinite(tbs)))} of {len(tbs)} targets have no braking "
                   "time")
    else:
        i = rises[0]
        verdict = (f"t_b does not decrease from {xs[i]:.2f} m to {xs[i + 1]:.2f} m "
                   f"({tbs[i]:.4f} s -> {tbs[i + 1]:.4f} s)")
    return Claim(
        "braking time earlier for a closer target",
        "t_b(t1) < t_b(t0) when the target moves closer to the base",
        f"t_b from {tbs[0]:.4f} s (target at {xs[0]:.2f} m) to {tbs[-1]:.4f} s (at "
        f"{xs[-1]:.2f} m), strictly decreasing: {agree}",
        agree,
        "explicit root of the braking quartic (ERRATA B2) along the ballistic arc of the default "
        f"throw, for {len(xs)} ground targets moving towards the base; in this run {verdict}",
        dict(m),
    )


# ---------------------------------------------------------------------------- vision
#: The paper's accuracy after calibration [mm].
PAPER_VISION_MM = 4.0


def measure_vision_accuracy(quick: bool = False) -> Measured:
    """Vision accuracy after calibration (Sec. IV-B: 4 mm at about 3 m)."""
    from castopt.vision import CameraModel, Renderer, SceneOptions, Tracker, random_targets

    camera = CameraModel()
    renderer = Renderer(camera)
    tracker = Tracker(camera=camera)
    options = SceneOptions(noise_sigma=2.0)
    tracker.calibrate(renderer.render(None, options, seed=0))
    targets = random_targets(60 if quick else 500, seed=1)
    errors, lost = [], 0
    for k, p in enumerate(targets):
        res = tracker.process(renderer.render(p, options, seed=k + 1), timestamp=k * 0.0625)
        if res.position is None:
            lost += 1
            continue
        errors.append(math.hypot(res.position[0] - p[0], res.position[1] - p[1]))
    err = np.array(errors) * 1e3
    return {"rms_mm": float(np.sqrt(np.mean(err**2))) if err.size else math.nan,
            "p99_mm": float(np.percentile(err, 99)) if err.size else math.nan,
            "targets": int(err.size), "lost": lost}


def judge_vision_accuracy(m: Measured) -> Claim:
    """Agree when the RMS error is at most the paper's 4 mm and no target was lost."""
    rms, lost = m["rms_mm"], m["lost"]
    agree = bool(rms <= PAPER_VISION_MM and lost == 0)
    if agree:
        verdict = (f"the RMS error is {PAPER_VISION_MM / rms:.1f} times below the paper's "
                   f"{PAPER_VISION_MM:g} mm; the frames are synthetic (a perfect plane, no motion "
                   "blur, a known camera), which is expected to favour them")
    elif lost:
        verdict = f"{lost} targets were not found"
    else:
        verdict = f"the RMS error is above the paper's {PAPER_VISION_MM:g} mm"
    return Claim(
        "vision accuracy",
        f"{PAPER_VISION_MM:g} mm after calibration, camera about 3 m in front of the plane",
        f"RMS {rms:.2f} mm, p99 {m['p99_mm']:.2f} mm over {m['targets']} targets "
        f"({lost} not found)",
        agree,
        "synthetic 640x480 frames, noise sigma 2 grey levels, homography from the red markers, "
        f"sub-pixel contour centroids; in this run {verdict}",
        dict(m),
    )


# ---------------------------------------------------------------------------- DAVIDE
#: The paper's optimal throwing angle [rad] (Sec. III-B, Fig. 9).
PAPER_THROW_ANGLE = 3 * math.pi / 4
#: The paper gives the angle as a multiple of pi/4: agreement = ours rounds to it.
THROW_ANGLE_TOL = math.pi / 8
#: Radial symmetry: largest relative tf spread and angle spread [rad] of the independent optima
#: (a different local optimum differs by more than 1e-2 in both; the refined optima agree to
#: about 1e-13 in tf and 1e-7 rad).
SYMMETRY_TF_TOL = 1e-6
SYMMETRY_ANGLE_TOL = 1e-4

_DAVIDE: dict[tuple[bool, bool], tuple] = {}


def _davide_solver(printed_xi0: bool) -> tuple[Any, np.ndarray, float]:
    """(solver, default target, omega0 used) for castopt's convention or the printed xi0.

    The paper's printed throw state is ``(-r S, r C, 0, r w C, r w S, 0)``; castopt's model
    (position ``r n(alpha0)``, velocity ``omega0 e_z x p0``) gives exactly that state with
    ``omega0 = -w`` (ERRATA D4): ``printed_xi0`` solves with the file's omega0 negated.
    """
    from castopt.models.davide_ocp import DavideMinTime
    from castopt.problems import load_problem_file

    pf = load_problem_file("davide_3d")
    omega0 = float(pf.values["model"]["omega0"])
    if printed_xi0:
        omega0 = -omega0
        pf = load_problem_file("davide_3d", {"model.omega0": repr(omega0)})
    target = np.asarray(pf.values["targets"]["default"], dtype=float)
    return DavideMinTime.from_file(pf), target, omega0


def _davide_optimum(quick: bool, printed_xi0: bool = False) -> tuple:
    """(solver, target, omega0, result) of the default DAVIDE target, computed once per run."""
    key = (quick, printed_xi0)
    if key not in _DAVIDE:
        solver, target, omega0 = _davide_solver(printed_xi0)
        sweep = solver.sweep(target, n=12 if quick else 24, continuation=not quick)
        _DAVIDE[key] = (solver, target, omega0, solver.optimise(target, sweep=sweep))
    return _DAVIDE[key]


def measure_davide_throw_angle(quick: bool = False) -> Measured:
    """Optimal throwing angle of DAVIDE (Sec. III-B, Fig. 9: 3 pi / 4)."""
    from castopt.models.davide_ocp import bearing

    solver, target, omega0, res = _davide_optimum(quick, printed_xi0=True)
    _, _, omega_castopt, own = _davide_optimum(quick, printed_xi0=False)
    # the paper's angle, measured from the platform to the target direction: beta - alpha0
    at = solver.solve_at(target, bearing(target) - PAPER_THROW_ANGLE)
    return {"omega0_printed_xi0": omega0, "status": res.status.value, "tf": res.tf,
            "alpha0_minus_bearing": res.alpha0_relative, "defect": res.defect,
            "paper_angle_status": at.status.value, "paper_angle_tf": at.tf,
            "omega0_castopt": omega_castopt, "castopt_status": own.status.value,
            "castopt_tf": own.tf, "castopt_alpha0_minus_bearing": own.alpha0_relative}


def judge_davide_throw_angle(m: Measured) -> Claim:
    """Agree when, under the paper's conventions (printed xi0, angle from the platform to the
    target direction), the optimum rounds to 3 pi / 4 at the paper's pi / 4 resolution; n/a
    when the optimum was not found."""
    ok = m["status"] == "success"
    theta = (-m["alpha0_minus_bearing"]) % (2 * math.pi)  # beta - alpha0
    off = _wrap_pi(theta - PAPER_THROW_ANGLE)
    agree: bool | None = (abs(off) <= THROW_ANGLE_TOL) if ok else None
    excess = (m["paper_angle_tf"] / m["tf"] - 1.0 if m["paper_angle_status"] == "success"
              and ok else math.nan)
    at_paper = (f"tf at 3π/4: {m['paper_angle_tf']:.6f} s ({100 * excess:+.3f} %)"
                if math.isfinite(excess) else
                f"tf at 3π/4: not found (status {m['paper_angle_status']})")
    own = m["castopt_alpha0_minus_bearing"]
    if agree is None:
        verdict = f"the optimum was not found (status {m['status']})"
    elif agree:
        verdict = (f"the optimum is {abs(off):.3f} rad ({math.degrees(abs(off)):.1f} deg) from "
                   "3π/4, which rounds to the paper's value")
    else:
        k = round(theta / (math.pi / 4)) % 8
        verdict = (f"the optimum is {math.degrees(off):+.1f} deg from 3π/4 and rounds to "
                   f"{k}π/4, not to the paper's value")
    return Claim(
        "optimal throwing angle (DAVIDE)",
        "alpha0* = 3 pi / 4 = 2.356 rad relative to the target direction",
        f"paper's conventions (printed ξ0, i.e. omega0 = {m['omega0_printed_xi0']:.4f} rad/s in "
        f"castopt's model; angle from the platform to the target direction, β − α0): "
        f"{theta:.4f} rad ({math.degrees(theta):.1f} deg), tf* = {m['tf']:.6f} s, status "
        f"{m['status']}; {at_paper}. castopt's conventions (omega0 = "
        f"{m['omega0_castopt']:.4f} rad/s, α0 − β): {own:.4f} rad "
        f"({math.degrees(own):.1f} deg), tf* = {m['castopt_tf']:.6f} s, status "
        f"{m['castopt_status']}",
        agree,
        "global search (sweep of fixed angles through one built NLP, local solves with alpha0 "
        "free, bang-bang refinement, independent re-integration) under both conventions "
        "(docs/davide-3d.md, docs/paper-deviations.md); b, r and omega0 are castopt's, the "
        f"paper gives none; in this run {verdict}",
        dict(m),
    )


def measure_davide_radial_symmetry(quick: bool = False) -> Measured:
    """The optimal time depends on the target distance only (Sec. III-B, Fig. 10)."""
    solver, base, _, first = _davide_optimum(quick)
    d = float(np.hypot(base[0], base[1]))
    n = 12 if quick else 24
    bearings = [0.0, 2.0] if quick else [0.0, 2.0, 4.3]
    rows = [{"bearing": math.atan2(base[1], base[0]), "status": first.status.value,
             "tf": first.tf, "alpha0_minus_bearing": first.alpha0_relative}]
    for k, beta in enumerate(bearings[1:], start=1):
        target = np.array([d * math.cos(beta), d * math.sin(beta), base[2]])
        # a sweep grid shifted by a fraction of its step: the searches share no starting point
        relative = (np.arange(n) + 0.5 + k / len(bearings)) * (2 * math.pi / n)
        sweep = solver.sweep(target, relative=relative, continuation=not quick)
        res = solver.optimise(target, sweep=sweep)
        rows.append({"bearing": beta, "status": res.status.value, "tf": res.tf,
                     "alpha0_minus_bearing": res.alpha0_relative})
    return {"distance": d, "optima": rows}


def judge_davide_radial_symmetry(m: Measured) -> Claim:
    """Agree when the optima found independently at every bearing succeed and have the same tf
    and the same angle relative to the bearing (:data:`SYMMETRY_TF_TOL`,
    :data:`SYMMETRY_ANGLE_TOL`)."""
    rows = m["optima"]
    ok = all(r["status"] == "success" for r in rows)
    tf = np.array([r["tf"] for r in rows], dtype=float)
    rel = [r["alpha0_minus_bearing"] for r in rows]
    tf_spread = float((np.max(tf) - np.min(tf)) / np.mean(tf)) if ok else math.nan
    ang_spread = max(abs(_wrap_pi(a - rel[0])) for a in rel) if ok else math.nan
    agree: bool | None = (tf_spread <= SYMMETRY_TF_TOL and ang_spread <= SYMMETRY_ANGLE_TOL
                          ) if ok else None
    each = "; ".join(f"bearing {r['bearing']:.2f} rad: tf {r['tf']:.9f} s at α0 − β "
                     f"{r['alpha0_minus_bearing']:.6f} rad ({r['status']})" for r in rows)
    if agree is None:
        bad = [r for r in rows if r["status"] != "success"]
        verdict = (f"the optimum at bearing {bad[0]['bearing']:.2f} rad was not found (status "
                   f"{bad[0]['status']})")
    elif agree:
        verdict = "every search found the same optimum"
    else:
        verdict = (f"the searches found different optima (tf spread {tf_spread:.1e}, angle "
                   f"spread {ang_spread:.1e} rad)")
    return Claim(
        "radial symmetry of the optimal time (DAVIDE)",
        "optimal tf depends on the target distance only",
        f"{len(rows)} bearings at {m['distance']:.2f} m, each optimum found by its own global "
        f"search: {each}; relative tf spread {tf_spread:.1e}, angle spread {ang_spread:.1e} rad",
        agree,
        "at each bearing a sweep of fixed angles (grids shifted between bearings), local solves "
        "with alpha0 free and refinement, nothing shared between bearings; same optimum = tf "
        f"within {SYMMETRY_TF_TOL:.0e} (rel.) and α0 − β within {SYMMETRY_ANGLE_TOL:.0e} rad; "
        f"in this run {verdict}",
        dict(m),
    )


# ---------------------------------------------------------------------------- closed loop
#: The paper's Sec. IV-C timeline: control updates after the throw [s] and flight time [s].
PAPER_UPDATES = (0.249, 0.506, 0.794)
PAPER_FLIGHT = 9.6105 - 8.461


def measure_experiment_timeline(quick: bool = False) -> Measured:
    """The Sec. IV-C experiment: a target moving towards the base is reached (timeline)."""
    from castopt.sim.experiment import sec4c_experiment

    res = sec4c_experiment(controllers=("predictive",))["predictive"]
    s = res.summary
    t0 = float(s["t_throw"])
    return {"caught": bool(s["caught"]), "miss": float(s["miss"]),
            "catch_radius": float(s["catch_radius"]), "t_throw": t0,
            "updates_after_throw": [round(d.time - t0, 3) for d in res.decisions],
            "flight_time": float(s["flight_time"]), "throw": s["throw"]}


def judge_experiment_timeline(m: Measured) -> Claim:
    """Agree when the predictive (continuous) controller caught the moving target; the throw and
    update times are reported beside the paper's, not judged (their causes are not given)."""
    caught = bool(m["caught"])
    verdict = (f"the target was caught ({1e3 * m['miss']:.1f} mm within the "
               f"{1e3 * m['catch_radius']:.0f} mm radius)" if caught else
               f"the target was missed by {1e3 * m['miss']:.1f} mm (catch radius "
               f"{1e3 * m['catch_radius']:.0f} mm)")
    flight_ratio = m["flight_time"] / PAPER_FLIGHT
    return Claim(
        "experiment (Sec. IV-C): moving target reached",
        "target detected at 1.81 m, moving towards the base at up to 0.5 m/s, reached by the "
        "continuous controller; throw at 8.461 s, updates at +0.249, +0.506, +0.794 s, end at "
        "9.6105 s (flight 1.150 s)",
        f"predictive controller: caught: {caught} (miss {1e3 * m['miss']:.1f} mm, catch radius "
        f"{1e3 * m['catch_radius']:.0f} mm); throw at {m['t_throw']:.3f} s after the start of "
        f"the swing-up; control updates at +"
        f"{', +'.join(f'{u:.3f}' for u in m['updates_after_throw'])} s; flight "
        f"{m['flight_time']:.3f} s ({flight_ratio:.2f} times the paper's)",
        caught,
        "same target start and speed, measurements every 0.25 s with 20 ms delay and 4 mm "
        "noise; agree = caught. The throw time depends on the swing-up law and the flight time "
        "on the throw and tether parameters, which the paper does not give: they are reported, "
        f"not judged; in this run {verdict}",
        {**m, "paper_updates": list(PAPER_UPDATES), "paper_flight": PAPER_FLIGHT},
    )


def measure_continuous_more_reliable(quick: bool = False) -> Measured:
    """The continuous (piecewise-constant force) method is more reliable (Sec. IV-C)."""
    from castopt.sim.montecarlo import run_montecarlo

    trials = 24 if quick else 200
    result = run_montecarlo(trials, seed=5, controllers=("impulse", "predictive"),
                            progress=False, oracle=False)
    summ = result["summary"]
    return {"trials": trials, "wall_time": result["wall_time"],
            "impulse": summ["impulse"], "predictive": summ["predictive"]}


def judge_continuous_more_reliable(m: Measured) -> Claim:
    """Agree when the continuous controller's 95 % interval on moving targets lies above the
    impulse controller's; disagree when below; n/a when they overlap."""
    imp = m["impulse"]["groups"]["moving"]
    cont = m["predictive"]["groups"]["moving"]

    def txt(e: dict) -> str:
        return (f"{100 * e['rate']:.0f}% ({e['caught']}/{e['n']}) [{100 * e['ci95'][0]:.0f}, "
                f"{100 * e['ci95'][1]:.0f}]")

    separated = cont["ci95"][0] > imp["ci95"][1]
    worse = cont["ci95"][1] < imp["ci95"][0]
    agree: bool | None = True if separated else (False if worse else None)
    verdict = ("the continuous controller's lower bound is above the impulse controller's upper "
               "bound" if separated else "the impulse controller's lower bound is above the "
               "continuous controller's upper bound" if worse else "the intervals overlap (n/a)")
    return Claim(
        "continuous method more reliable",
        "empirically more reliable than impulse-based control (no statistics collected)",
        f"moving targets, {cont['n']} trials: continuous (predictive) {txt(cont)} vs impulse "
        f"{txt(imp)} (95% Wilson intervals); slack-tether events continuous "
        f"{m['predictive']['slack_events']['total']} vs impulse "
        f"{m['impulse']['slack_events']['total']}",
        agree,
        f"Monte Carlo ({m['trials']} trials) over target start, speed (up to 0.5 m/s) and "
        "direction, vision noise and +-5% model errors, both controllers on the same throws; in "
        f"this run {verdict}",
        dict(m),
    )


one_cable_bang_bang = ClaimCheck(measure_one_cable_bang_bang, judge_one_cable_bang_bang)
davide_throw_angle = ClaimCheck(measure_davide_throw_angle, judge_davide_throw_angle)
davide_radial_symmetry = ClaimCheck(measure_davide_radial_symmetry, judge_davide_radial_symmetry)
braking_time_earlier = ClaimCheck(measure_braking_time_earlier, judge_braking_time_earlier)
vision_accuracy = ClaimCheck(measure_vision_accuracy, judge_vision_accuracy)
experiment_timeline = ClaimCheck(measure_experiment_timeline, judge_experiment_timeline)
continuous_more_reliable = ClaimCheck(measure_continuous_more_reliable,
                                      judge_continuous_more_reliable)

CLAIMS = [one_cable_bang_bang, davide_throw_angle, davide_radial_symmetry, braking_time_earlier,
          vision_accuracy, experiment_timeline, continuous_more_reliable]
