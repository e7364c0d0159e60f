"""The DAVIDE 3D closed loop: casts, the catch criterion, the Monte Carlo and the commands."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from castopt.cli import main
from castopt.errors import ParameterError
from castopt.models.davide_ocp import DavideMinTime
from castopt.online.contract import DecisionStatus
from castopt.online.davide_controller import make_controller
from castopt.online.davide_plan import TableSeed
from castopt.problems import load_problem_file
from castopt.sim.davide_loop import DavideLoop, DavideScenario
from castopt.sim.davide_montecarlo import run_trial, sample_scenarios, summarise
from castopt.vision.stereo import StereoRig, default_cameras

S = DecisionStatus
CAMERAS = default_cameras()
IDEAL = StereoRig(truth=CAMERAS, calibrated=CAMERAS)  # no calibration run in the tests
BEARING = 2.0
TARGET = (1.5 * math.cos(BEARING), 1.5 * math.sin(BEARING), 0.1)


@pytest.fixture(scope="module")
def seed() -> TableSeed:
    return TableSeed(DavideMinTime.from_file(load_problem_file("davide_3d")))


def _cast(table_seed, name="closed_loop", **scenario):
    sc = DavideScenario(TARGET, **scenario)
    return DavideLoop(make_controller(name, table_seed), sc, rig=IDEAL.rotated(BEARING)).run()


def test_a_static_target_without_errors_is_caught_on_time(seed):
    r = _cast(seed, noise_m=0.0)
    s = r.summary
    assert s["caught"] and s["miss"] < 1e-3 and s["ended"] == "arrival"
    assert abs(s["arrival_time"] / s["nominal_tf"] - 1.0) < 0.02
    assert s["tensions_finite"] and s["tensions_in_bounds"]
    assert s["decisions"] == len([d for d in r.decisions if d.time >= 0.0]) >= 15
    assert s["statuses"].get("solved+predicted", 0) >= 12
    # the catch criterion: the closest distance where the relative speed is <= 0.5 m/s
    log = r.log
    ok = log["relative_speed"] <= 0.5
    assert s["miss"] == pytest.approx(float(np.min(log["distance"][ok])), abs=0.0)


def test_closed_loop_corrects_what_the_open_loop_misses(seed):
    """Wind, model error and a moving target: the nominal flown open loop misses by
    centimetres, the closed loop catches (same scenario, same frames)."""
    world = {"velocity": (0.25, -0.3, 0.05), "noise_m": 0.004, "mass_error": 0.04,
             "attach_error": np.full((3, 3), 0.04), "wind": (0.35, -0.25), "seed": 3}
    closed = _cast(seed, "closed_loop", **world).summary
    opened = _cast(seed, "open_loop", **world).summary
    assert closed["throw"]["alpha0"] == opened["throw"]["alpha0"]  # the same throw
    assert closed["caught"] and closed["miss"] < 0.01
    assert not opened["caught"] and opened["miss"] > 0.05
    # the model estimate found the wind (horizontal, about the true force)
    f = np.asarray(closed["force_estimate"])
    assert np.hypot(*(f[:2] - np.array(world["wind"]))) < 0.2


def test_lost_frames_keep_the_plan_with_a_status_and_the_cast_goes_on(seed):
    r = _cast(seed, noise_m=0.003, dropout=0.5, seed=11)
    s = r.summary
    lost = [d for d in r.decisions if d.status == S.TARGET_LOST]
    assert lost and s["lost"] >= len(lost) and s["measurements"]["not_ok"] > 0
    assert s["tensions_finite"] and s["tensions_in_bounds"]
    for d in lost:  # the plan held: the same arrival as the decision before
        i = r.decisions.index(d)
        assert d.arrival == r.decisions[i - 1].arrival


@pytest.mark.parametrize("world", [
    {"noise_m": 0.0},
    {"velocity": (0.25, -0.3, 0.05), "noise_m": 0.004, "mass_error": 0.04, "wind": (0.3, 0.1),
     "seed": 3},
    {"velocity": (-0.2, 0.1, 0.0), "noise_m": 0.003, "dropout": 0.5, "seed": 11},
])
def test_a_cast_with_frames_measured_in_batches_is_the_cast_frame_by_frame(seed, world):
    sc = DavideScenario(TARGET, **world)
    rig = IDEAL.rotated(BEARING)
    one, many = (DavideLoop(make_controller("closed_loop", seed), sc, rig=rig,
                            frame_batch=b).run() for b in (1, 32))
    assert many.summary["decisions"] == one.summary["decisions"] >= 10
    for key in ("caught", "statuses", "measurements", "holds", "lost", "ended"):
        assert many.summary[key] == one.summary[key], key
    # the measurements agree to ~1e-15 m; the controller's iterations carry that to ~1e-11 m
    # and ~1e-9 s
    assert many.summary["miss"] == pytest.approx(one.summary["miss"], rel=0.0, abs=1e-9)
    assert many.summary["arrival_time"] == pytest.approx(one.summary["arrival_time"], rel=0.0,
                                                         abs=1e-7)
    assert many.summary["throw"]["alpha0"] == pytest.approx(one.summary["throw"]["alpha0"],
                                                            rel=1e-12)
    np.testing.assert_array_equal(many.log["measurement_status"],
                                  one.log["measurement_status"])
    np.testing.assert_allclose(many.log["measurements"], one.log["measurements"], rtol=0.0,
                               atol=1e-12)
    assert [d.status for d in many.decisions] == [d.status for d in one.decisions]
    if world.get("dropout"):
        assert one.summary["measurements"]["not_ok"] > 0


def test_scenario_checks_its_fields():
    with pytest.raises(ParameterError, match="target"):
        DavideScenario((0.0, 0.0, 0.2))
    with pytest.raises(ParameterError, match="noise_m"):
        DavideScenario(TARGET, noise_m=-1.0)
    with pytest.raises(ParameterError, match="wind"):
        DavideScenario(TARGET, wind=(math.nan, 0.0))


def test_montecarlo_scenarios_follow_the_issue_distribution():
    sc = sample_scenarios(400, seed=5)
    d = np.array([math.hypot(*s["target"][:2]) for s in sc])
    z = np.array([s["target"][2] for s in sc])
    v = np.array([np.linalg.norm(s["velocity"]) for s in sc])
    wind = np.array([math.hypot(*s["wind"]) for s in sc])
    assert 1.2 <= d.min() and d.max() <= 1.8 and -0.3 <= z.min() and z.max() <= 0.3
    assert v.max() <= 0.5 and v.mean() == pytest.approx(0.25, abs=0.03)
    assert 0.4 < np.mean(wind > 0) < 0.6 and wind.max() <= 0.5
    assert all(2e-3 <= s["noise_m"] <= 6e-3 for s in sc)
    assert all(abs(s["mass_error"]) <= 0.05 and np.abs(s["attach_error"]).max() <= 0.05
               for s in sc)
    assert sample_scenarios(3, seed=5) == sc[:3]
    assert all(s["velocity"] == [0.0, 0.0, 0.0] for s in sample_scenarios(5, static=True))


def test_a_trial_flies_every_controller_and_the_summary_counts_catches(seed, monkeypatch):
    import castopt.sim.davide_loop as loop

    monkeypatch.setattr(loop, "default_rig", lambda bearing: IDEAL.rotated(bearing))
    trial = sample_scenarios(1, seed=2)[0]
    rows = run_trial(trial, ("closed_loop", "open_loop"), seed=seed, reference=False)
    assert [r["controller"] for r in rows] == ["closed_loop", "open_loop"]
    assert all(r["thrown"] and r["tensions_ok"] for r in rows)
    summ = summarise(rows + [{**rows[0], "caught": False, "trial": 1}], ("closed_loop",))
    e = summ["closed_loop"]
    assert e["groups"]["all"]["n"] == 2
    assert e["groups"]["all"]["caught"] == int(rows[0]["caught"])
    lo, hi = e["ci95"]
    assert 0.0 <= lo <= e["success"] <= hi <= 1.0


# ---------------------------------------------------------------------- commands
@pytest.fixture
def ideal_rig(monkeypatch):
    import castopt.sim.davide_loop as loop

    monkeypatch.setattr(loop, "default_rig", lambda bearing: IDEAL.rotated(bearing))


def test_simulate_davide_prints_the_catch(capsys, ideal_rig, tmp_path):
    code = main(["simulate", "davide", "--target", *map(str, TARGET), "--target-velocity",
                 "0.2", "-0.3", "0", "--wind", "0.3", "0.1", "--json", "-q",
                 "--out", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("caught", "miss", "decisions", "real_time_factor"):
        assert key in out
    assert out["caught"] is True and out["miss"] < 0.05 and out["decisions"] >= 10
    assert (tmp_path / "davide_loop.npz").is_file() and (tmp_path / "davide_loop.png").is_file()
    side = json.loads((tmp_path / "davide_loop.json").read_text())
    assert side["command"].startswith("castopt simulate davide")


@pytest.mark.parametrize("argv, option", [
    (["--target", "0", "0", "0.1"], "target"),
    (["--target", "1.5", "0", "0", "--noise", "-1"], "--noise"),
    (["--target", "1.5", "0", "0", "--target-velocity", "3", "0", "0"], "--target-velocity"),
    (["--target", "1.5", "0", "0", "--pre-frames", "0"], "--pre-frames"),
])
def test_simulate_davide_bad_input_exits_2(capsys, argv, option):
    code = main(["simulate", "davide", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"castopt: error: {option}"), err


def test_montecarlo_davide_reports_success_and_wilson_intervals(capsys, ideal_rig):
    code = main(["montecarlo", "davide", "--trials", "2", "--workers", "1", "--controllers",
                 "closed_loop,open_loop", "--json", "-q"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["trials"] == 2
    for name in ("closed_loop", "open_loop"):
        lo, hi = out["ci95"][name]
        assert 0.0 <= lo <= out["success"][name] <= hi <= 1.0
    assert "| closed_loop |" in out["table"]


@pytest.mark.parametrize("argv, option", [
    (["--reference"], "--reference"), (["--controllers", "pid"], "--controllers"),
    (["--trials", "0"], "--trials"), (["--controllers", "open_loop,open_loop"], "--controllers"),
])
def test_montecarlo_davide_bad_input_exits_2(capsys, argv, option):
    code = main(["montecarlo", "davide", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"castopt: error: {option}"), err


@pytest.mark.slow
def test_closed_loop_catches_95_percent_of_the_issue_distribution(seed, ideal_rig):
    """Full-scale check (slow): 100 trials of issue 16's distribution (the ideal rig)."""
    rows = []
    for tr in sample_scenarios(100, seed=16):
        rows += run_trial(tr, ("closed_loop",), seed=seed, reference=False)
    e = summarise(rows, ("closed_loop",))["closed_loop"]
    assert e["success"] >= 0.95
