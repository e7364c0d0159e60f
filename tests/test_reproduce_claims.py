"""castopt reproduce's claims: every verdict and every result sentence comes from the measured
numbers (judges fed synthetic measurements of both outcomes), the report holds only those, and a
small reproduction runs end to end."""

from __future__ import annotations

import ast
import copy
import importlib
import inspect
import json
import math
import re

import pytest

from castopt.cli import main
from castopt.reproduce import claims as cl
from castopt.reproduce.claim import Claim

run_module = importlib.import_module("castopt.reproduce.run")


def _group(caught: int, n: int, lo: float, hi: float) -> dict:
    return {"rate": caught / n, "caught": caught, "n": n, "ci95": [lo, hi]}


def _controller(moving: dict, slack: int = 0) -> dict:
    return {"groups": {"moving": moving}, "slack_events": {"total": slack}}


def _optimum(bearing: float, tf: float, rel: float, status: str = "success") -> dict:
    return {"bearing": bearing, "status": status, "tf": tf, "alpha0_minus_bearing": rel}


_THROW = {"omega0_printed_xi0": -6.283185307179586, "status": "success", "tf": 1.1429620516,
          "alpha0_minus_bearing": 3.9491822790, "defect": 7e-11,
          "paper_angle_status": "success", "paper_angle_tf": 1.1431343560,
          "omega0_castopt": 6.283185307179586, "castopt_status": "success",
          "castopt_tf": 1.1429620516, "castopt_alpha0_minus_bearing": 5.4755957560}

#: For every claim: a measurement that agrees, then (measurement, expected verdict) cases of the
#: other outcomes. Numbers are synthetic.
CASES: dict[str, tuple[dict, list[tuple[dict, bool | None]]]] = {
    "one_cable_bang_bang": (
        {"states": 6, "successes": 6, "bang_bang": 6, "same_arc_sequence": 6,
         "max_rel_tf_error": 3.1e-15},
        [({"states": 6, "successes": 6, "bang_bang": 5, "same_arc_sequence": 6,
           "max_rel_tf_error": 3.1e-15}, False),
         ({"states": 6, "successes": 5, "bang_bang": 5, "same_arc_sequence": 5,
           "max_rel_tf_error": 3.1e-15}, False),
         ({"states": 6, "successes": 6, "bang_bang": 6, "same_arc_sequence": 6,
           "max_rel_tf_error": 2.7e-4}, False)]),
    "davide_throw_angle": (
        _THROW,
        [({**_THROW, "alpha0_minus_bearing": 5.4755957560, "paper_angle_tf": 1.5225}, False),
         ({**_THROW, "alpha0_minus_bearing": 1.9728, "paper_angle_tf": 1.029576, "tf": 0.978719},
          False),
         ({**_THROW, "status": "iteration_limit"}, None)]),
    "davide_radial_symmetry": (
        {"distance": 1.5, "optima": [_optimum(0.0, 1.1429620515589594, 5.4755957559994615),
                                     _optimum(2.0, 1.142962051558921, 5.475595668718115)]},
        [({"distance": 1.5, "optima": [_optimum(0.0, 1.1429620515589594, 5.4755957559994615),
                                       _optimum(2.0, 1.5036419482328232, 2.6018703158)]},
          False),
         ({"distance": 1.5, "optima": [_optimum(0.0, 1.1429620515589594, 5.4755957559994615),
                                       _optimum(2.0, 1.1429620515589594, 5.4755957559994615
                                                + 0.01)]}, False),
         ({"distance": 1.5, "optima": [_optimum(0.0, 1.1429620515589594, 5.4755957559994615),
                                       _optimum(2.0, math.nan, 0.3, "infeasible")]}, None)]),
    "braking_time_earlier": (
        {"target_x": [2.0, 1.9, 1.8, 1.7], "t_b": [0.6215, 0.6031, 0.5853, 0.5679]},
        [({"target_x": [2.0, 1.9, 1.8, 1.7], "t_b": [0.6215, 0.6031, 0.6107, 0.5679]}, False),
         ({"target_x": [2.0, 1.9, 1.8, 1.7], "t_b": [0.6215, math.nan, 0.5853, 0.5679]},
          False)]),
    "vision_accuracy": (
        {"rms_mm": 0.1037, "p99_mm": 0.2113, "targets": 60, "lost": 0},
        [({"rms_mm": 5.4321, "p99_mm": 9.8765, "targets": 60, "lost": 0}, False),
         ({"rms_mm": 0.1037, "p99_mm": 0.2113, "targets": 57, "lost": 3}, False)]),
    "experiment_timeline": (
        {"caught": True, "miss": 0.0326, "catch_radius": 0.05, "t_throw": 4.595,
         "updates_after_throw": [0.0, 0.175, 0.425], "flight_time": 0.723, "throw": {}},
        [({"caught": False, "miss": 0.0871, "catch_radius": 0.05, "t_throw": 4.595,
           "updates_after_throw": [0.0, 0.175, 0.425], "flight_time": 0.723, "throw": {}},
          False)]),
    "continuous_more_reliable": (
        {"trials": 24, "wall_time": 3.0,
         "predictive": _controller(_group(22, 22, 0.851, 1.0)),
         "impulse": _controller(_group(14, 22, 0.43, 0.80), slack=3)},
        [({"trials": 24, "wall_time": 3.0,
           "predictive": _controller(_group(5, 22, 0.10, 0.43)),
           "impulse": _controller(_group(20, 22, 0.72, 0.97))}, False),
         ({"trials": 24, "wall_time": 3.0,
           "predictive": _controller(_group(16, 22, 0.52, 0.87)),
           "impulse": _controller(_group(14, 22, 0.43, 0.80))}, None)]),
}


def _check(name: str) -> cl.ClaimCheck:
    return next(c for c in cl.CLAIMS if c.__name__ == name)


def _verdict(claim: Claim) -> str:
    """The result sentence of a claim's explanation (after 'in this run')."""
    assert "in this run" in claim.explanation, claim.explanation
    return claim.explanation.split("in this run", 1)[1]


def test_every_claim_is_a_measure_and_a_judge_with_cases_here():
    assert [c.__name__ for c in cl.CLAIMS] == list(CASES)
    for check in cl.CLAIMS:
        assert isinstance(check, cl.ClaimCheck)
        assert check.__doc__ and check.measure.__name__ == f"measure_{check.__name__}"


def test_no_claim_writes_a_literal_verdict():
    """The ``agree`` argument of every Claim built in claims.py is an expression of the
    measurement, never the literal True, False or None."""
    tree = ast.parse(inspect.getsource(cl))
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Name) and n.func.id == "Claim"]
    assert len(calls) == len(cl.CLAIMS)
    for call in calls:
        agree = call.args[3] if len(call.args) > 3 else next(
            k.value for k in call.keywords if k.arg == "agree")
        assert not isinstance(agree, ast.Constant), ast.unparse(call)


@pytest.mark.parametrize("name", list(CASES))
def test_the_verdict_follows_the_measurement(name):
    judge = _check(name).judge
    good, others = CASES[name]
    before = copy.deepcopy(good)
    yes = judge(good)
    assert good == before  # the judge does not change the measurement
    assert yes.agree is True, yes
    for measured, expected in others:
        other = judge(measured)
        assert other.agree is expected, (measured, other)
        # the paper's side is a fixed quotation; everything about the result changes
        assert other.paper == yes.paper and other.name == yes.name
        assert other.ours != yes.ours
        assert _verdict(other) != _verdict(yes)
        assert _verdict(yes) not in other.explanation


def test_throw_angle_is_judged_under_the_paper_conventions():
    yes = cl.judge_davide_throw_angle(_THROW)
    # beta - alpha0 = 2 pi - 3.9492 = 2.3340 rad, 0.022 rad from 3 pi / 4
    assert "2.3340 rad (133.7 deg)" in yes.ours and "+0.015 %" in yes.ours
    assert "5.4756 rad" in yes.ours and "0.022 rad" in yes.explanation
    no = cl.judge_davide_throw_angle({**_THROW, "alpha0_minus_bearing": 5.4755957560})
    assert "rounds to 1π/4" in no.explanation  # 2 pi - 5.4756 = 0.8076 rad
    edge = 3 * math.pi / 4 + math.pi / 8
    assert cl.judge_davide_throw_angle({**_THROW, "alpha0_minus_bearing":
                                       2 * math.pi - edge + 1e-6}).agree is True
    assert cl.judge_davide_throw_angle({**_THROW, "alpha0_minus_bearing":
                                       2 * math.pi - edge - 1e-6}).agree is False


def test_symmetry_needs_the_same_tf_and_the_same_relative_angle():
    rows = CASES["davide_radial_symmetry"][0]["optima"]
    # angles on either side of 0 = 2 pi are the same angle
    wrapped = [_optimum(0.0, 1.0, 2 * math.pi - 1e-6), _optimum(1.0, 1.0, 1e-6)]
    assert cl.judge_davide_radial_symmetry({"distance": 1.0, "optima": wrapped}).agree is True
    claim = cl.judge_davide_radial_symmetry({"distance": 1.5, "optima": rows})
    assert "3.4e-14" in claim.ours and "8.7e-08 rad" in claim.ours


#: One measured number per claim, and how to change it.
BUMP = {
    "one_cable_bang_bang": lambda m: m.update(max_rel_tf_error=4.4e-12),
    "davide_throw_angle": lambda m: m.update(tf=1.2345678),
    "davide_radial_symmetry": lambda m: m["optima"][1].update(tf=1.1429620515),
    "braking_time_earlier": lambda m: m["t_b"].__setitem__(-1, 0.4321),
    "vision_accuracy": lambda m: m.update(rms_mm=0.2468),
    "experiment_timeline": lambda m: m.update(flight_time=0.8642),
    "continuous_more_reliable": lambda m: m["impulse"]["groups"]["moving"].update(caught=13,
                                                                                  rate=13 / 22),
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_numbers_shown_are_the_measured_ones(name):
    judge = _check(name).judge
    good = CASES[name][0]
    shown = judge(good).ours
    bumped = copy.deepcopy(good)
    BUMP[name](bumped)
    assert judge(bumped).ours != shown


def test_the_report_holds_only_the_judged_claims(tmp_path, monkeypatch):
    monkeypatch.setattr(run_module, "_figure_names", lambda: [])
    texts = {}
    for outcome, measured in (("agree", CASES["vision_accuracy"][0]),
                              ("disagree", CASES["vision_accuracy"][1][0][0])):
        check = cl.ClaimCheck(cl.measure_vision_accuracy, cl.judge_vision_accuracy)
        check.measure = lambda quick, m=measured: m
        monkeypatch.setattr(cl, "CLAIMS", [check])
        run_module.run(tmp_path / outcome, command="castopt reproduce (test)")
        texts[outcome] = (tmp_path / outcome / "REPORT.md").read_text()
    yes = cl.judge_vision_accuracy(CASES["vision_accuracy"][0])
    no = cl.judge_vision_accuracy(CASES["vision_accuracy"][1][0][0])
    assert _verdict(yes) in texts["agree"] and _verdict(yes) not in texts["disagree"]
    assert _verdict(no) in texts["disagree"] and _verdict(no) not in texts["agree"]
    assert "Claims: 1 agree, 0 do not" in texts["agree"]
    assert "Claims: 0 agree, 1 do not" in texts["disagree"]
    # apart from the claim row and the counts, the two reports are the same text
    strip = [re.sub(r"\| vision accuracy .*\|\n|Claims: .*\n|in \d+\.\d s", "", t)
             for t in texts.values()]
    assert strip[0] == strip[1]


def test_a_small_reproduction_end_to_end(tmp_path, monkeypatch, capsys):
    from castopt.analytic.ballistic import solve_braking
    from castopt.problems import load_model

    monkeypatch.setattr(run_module, "_figure_names", lambda: ["fig7"])
    monkeypatch.setattr(cl, "CLAIMS", [cl.braking_time_earlier])
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["completed"] and summary["claims_count"]["agree"] == 1
    assert summary["command"] == f"castopt reproduce --quick --out {out} --json"
    report = (out / "REPORT.md").read_text()
    steering = load_model("planar_steering")
    tb = solve_braking(steering.xi0, steering.H, (2.0, 0.0), g=steering.model.g).t_b
    assert f"t_b from {tb:.4f} s (target at 2.00 m)" in report
    assert f"`castopt reproduce --quick --out {out} --json`" in report
    side = json.loads((out / "fig7.json").read_text())
    assert side["command"] == "castopt figures fig7 --quick"
