"""The paper's claims, each checked by a function returning a :class:`Claim`.

Each function computes its numbers now, through the library; none contains a result. Add a
claim by writing a function and listing it in :data:`CLAIMS`.
"""

from __future__ import annotations

import math

import numpy as np

from castopt.reproduce.run import Claim


def one_cable_bang_bang(quick: bool = False) -> Claim:
    """Bang-bang optimal controls of the 1-cable case (Sec. III-A)."""
    from castopt.analytic.one_cable import solve_time_optimal
    from castopt.models.one_cable import OneCable
    from castopt.problems import load_problem_file

    model = OneCable.from_file(load_problem_file("one_cable"))
    rng = np.random.default_rng(2024)
    n = 6 if quick else 40
    n_bang, worst, n_ok = 0, 0.0, 0
    sequences = set()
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
        sequences.add(numeric.arc_sequence() == exact.arc_sequence())
    agree = n_ok == n and n_bang == n and sequences == {True} and worst < 1e-8
    return Claim(
        "bang-bang optimal controls (1 cable)",
        "optimal controls are bang-bang, u in {0, u_max}",
        f"{n_bang}/{n} numerical optima bang-bang; tf = analytic to {worst:.1e} (rel.); "
        f"arc sequences identical: {sequences == {True}}",
        agree,
        "multiple shooting on phases split at x = 0, then switching-time refinement, against "
        "the closed-form Pontryagin solution on random initial states",
        {"states": n, "successes": n_ok, "bang_bang": n_bang, "max_rel_tf_error": worst},
    )


def braking_time_earlier(quick: bool = False) -> Claim:
    """The braking time moves earlier when the target comes closer (Sec. II-B-1, IV-C)."""
    from castopt.analytic.ballistic import solve_braking
    from castopt.models.planar_steering import load

    steering = load()
    state, H, g = steering.xi0, steering.H, steering.model.g
    xs = np.linspace(2.0, 1.5, 6 if quick else 26)
    tbs = []
    for x in xs:
        sol = solve_braking(state, H, (float(x), 0.0), g=g)
        tbs.append(sol.t_b if sol.reachable else math.nan)
    tbs_a = np.array(tbs)
    monotone = bool(np.all(np.isfinite(tbs_a)) and np.all(np.diff(tbs_a) < 0))
    return Claim(
        "braking time earlier for a closer target",
        "t_b(t1) < t_b(t0) when the target moves closer to the base",
        f"t_b from {tbs_a[0]:.4f} s (target at {xs[0]:.2f} m) to {tbs_a[-1]:.4f} s (at "
        f"{xs[-1]:.2f} m), strictly decreasing: {monotone}",
        monotone,
        "explicit root of the braking quartic (ERRATA B2) along the ballistic arc of the default "
        "throw, for ground targets moving towards the base",
        {"target_x": xs.tolist(), "t_b": tbs_a.tolist()},
    )


def vision_accuracy(quick: bool = False) -> Claim:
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
    rms = float(np.sqrt(np.mean(err**2)))
    return Claim(
        "vision accuracy",
        "4 mm after calibration, camera about 3 m in front of the plane",
        f"RMS {rms:.2f} mm, p99 {np.percentile(err, 99):.2f} mm over {len(err)} targets "
        f"({lost} not found)",
        rms <= 4.0 and lost == 0,
        "synthetic 640x480 frames, noise sigma 2 grey levels, homography from the red markers, "
        "sub-pixel contour centroids; ours is better because the frames are synthetic (a "
        "perfect plane, no motion blur, a known camera)",
        {"rms_mm": rms, "p99_mm": float(np.percentile(err, 99)), "targets": len(err),
         "lost": lost},
    )


CLAIMS = [one_cable_bang_bang, braking_time_earlier, vision_accuracy]
