"""Closed loop: catch criterion, moving targets, camera delay/noise/dropout, agreement."""

import math

import numpy as np
import pytest

from castopt.models.planar_manipulator import PlanarManipulatorParams
from castopt.online.controllers import make_controller
from castopt.online.table import default_table
from castopt.problems import load_problem_file
from castopt.sim.closed_loop import Camera, ClosedLoop, TargetMotion, startup
from castopt.sim.montecarlo import run_trial, sample_trials, summarise, wilson_interval

VALUES = load_problem_file("planar_manipulator", {}).values
P = PlanarManipulatorParams.from_mapping(VALUES["model"]).as_array()
GRID = {"x0": (1.7, 1.9, 3), "tau": (0.0, 0.8, 9), "dx": (-0.5, 0.2, 8)}


@pytest.fixture(scope="module")
def table():
    return default_table(VALUES, GRID)


@pytest.fixture(scope="module")
def throw18():
    return startup(VALUES, (1.8, 0.0))


def _run(name, table, throw, motion, sigma=0.004, seed=3, dropout=0.0, radius=None):
    cam = Camera(motion, 0.0625, 0.02, sigma, seed=seed, dropout=dropout)
    ctrl = make_controller(name, P, 5e-4, VALUES, table=table)
    return ClosedLoop(VALUES, ctrl, motion, cam, catch_radius=radius).run(throw)


def test_static_target_caught_and_variational_equals_resolve(table, throw18):
    m = lambda: TargetMotion((1.8, 0.0), "static")  # noqa: E731
    imp = _run("impulse", table, throw18, m())
    var = _run("variational", table, throw18, m())
    res = _run("resolve", table, throw18, m())
    assert imp.summary["caught"] and var.summary["caught"]
    assert var.summary["slack_events"] == res.summary["slack_events"]
    tv = [d.tension for d in var.decisions]
    tr = [d.tension for d in res.decisions]
    assert len(tv) == len(tr) > 5
    # one budgeted Gauss-Newton step vs a converged IPOPT solve: equal to 1e-3 N, same landing
    np.testing.assert_allclose(tv, tr, atol=1e-3)
    assert abs(var.summary["miss"] - res.summary["miss"]) < 1e-3
    assert np.all(np.isfinite(var.log["f3"]))
    assert np.all((var.log["f3"] >= 0) & (var.log["f3"] <= VALUES["steering"]["u_max"]))


def test_moving_target_variational_beats_braking(table, throw18):
    # the braked swing passes where the target was at the brake; the target keeps moving
    m = lambda: TargetMotion((1.8, 0.0), "constant_velocity", speed=0.5)  # noqa: E731
    imp = _run("impulse", table, throw18, m())
    var = _run("variational", table, throw18, m())
    assert var.summary["miss"] < imp.summary["miss"]
    assert imp.summary["braked"] and not var.summary["braked"]
    # the target the impulse law saw last was before its brake
    assert imp.summary["t_brake"] < imp.summary["t_end"]


def test_catch_radius_is_the_criterion(table, throw18):
    r = _run("variational", table, throw18, TargetMotion((1.8, 0.0), "static"))
    miss = r.summary["miss"]
    lo = _run("variational", table, throw18, TargetMotion((1.8, 0.0), "static"),
              radius=0.999 * miss)
    hi = _run("variational", table, throw18, TargetMotion((1.8, 0.0), "static"),
              radius=1.001 * miss)
    assert not lo.summary["caught"] and hi.summary["caught"]


def test_camera_delay_and_noise():
    motion = TargetMotion((1.8, 0.0), "constant_velocity", speed=0.4)
    motion.begin(0.0)
    cam = Camera(motion, 0.0625, 0.03, 0.004, seed=5)
    errs = []
    for t in np.arange(0.0, 200.0, 0.0625):
        m = cam.measure(t + 0.031)
        assert m.stamp <= t + 0.031 - 0.03 + 1e-12
        assert t + 0.031 - m.stamp < 0.0625 + 0.03
        true = motion.position(m.stamp)
        errs.append([m.position[0] - true[0], m.position[1] - true[1]])
    s = np.std(np.array(errs), axis=0)
    np.testing.assert_allclose(s, 0.004, rtol=0.1)
    assert cam.next_frame(0.0) == pytest.approx(0.03)


def test_dropouts_are_held_and_never_reach_the_plant(table, throw18):
    r = _run("variational", table, throw18,
             TargetMotion((1.8, 0.0), "constant_velocity", speed=0.3), dropout=0.4, seed=11)
    assert r.summary["nan_holds"] > 0
    assert np.all(np.isfinite(r.log["f3"]))
    assert any(d.status == "measurement_nan_hold" for d in r.decisions)


def test_target_motions():
    for kind in ("static", "constant_velocity", "random_walk", "step"):
        m = TargetMotion((1.8, 0.0), kind, speed=0.5, seed=2)
        assert m.position(10.0) == (1.8, 0.0)  # nothing moves before the throw
        m.begin(1.0)
        p = [m.position(1.0 + s)[0] for s in np.linspace(0, 1.0, 201)]
        v = np.abs(np.diff(p)) / (1.0 / 200)
        if kind in ("constant_velocity", "random_walk"):
            assert np.max(v) <= 0.5 + 1e-9
        if kind == "constant_velocity":
            assert p[-1] == pytest.approx(1.3)
        if kind == "step":
            assert p[-1] == pytest.approx(1.6) and p[0] == 1.8
    with pytest.raises(Exception, match="speed"):
        TargetMotion((1.8, 0.0), "constant_velocity", speed=0.7)


def test_wilson_interval():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(3.8415 / (10 + 3.8415), rel=1e-4)
    lo, hi = wilson_interval(50, 100)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)


def test_montecarlo_trial_rows_and_summary(table):
    trials = sample_trials(2, seed=4)
    rows = [r for t in trials for r in run_trial(t, ("impulse", "variational"), VALUES, table)]
    assert len(rows) == 4
    s = summarise(rows, ("impulse", "variational"))
    for name in ("impulse", "variational"):
        assert s[name]["all"]["n"] == 2
        assert 0.0 <= s[name]["all"]["ci95"][0] <= s[name]["all"]["ci95"][1] <= 1.0
    # both controllers saw the same scenario (common random numbers)
    assert rows[0]["x0"] == rows[1]["x0"] and rows[0]["sigma"] == rows[1]["sigma"]
    assert all(math.isfinite(r["miss"]) for r in rows)
