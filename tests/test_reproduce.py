"""castopt reproduce: 'completed' and the claim counts are separate; only a failed run exits 1."""

from __future__ import annotations

import importlib
import json

import pytest

from castopt.cli import main
from castopt.reproduce import claims as claims_module
from castopt.reproduce.claim import Claim

# the module (the package's ``run`` is the function of the same name)
run_module = importlib.import_module("castopt.reproduce.run")


def _agrees(quick: bool = False) -> Claim:
    """A claim that agrees."""
    return Claim("a", "paper a", "ours a", True, "measured")


def _disagrees(quick: bool = False) -> Claim:
    """A claim that does not agree."""
    return Claim("b", "paper b", "ours b", False, "measured")


def _not_comparable(quick: bool = False) -> Claim:
    """A claim that cannot be compared."""
    return Claim("c", "paper c", "ours c", None, "n/a")


def _fails(quick: bool = False) -> Claim:
    """A claim whose evaluation raises."""
    raise RuntimeError("boom")


@pytest.fixture
def no_figures(monkeypatch):
    monkeypatch.setattr(run_module, "_figure_names", lambda: [])


def test_a_disagreeing_claim_is_a_result_not_a_failed_run(tmp_path, no_figures, monkeypatch,
                                                          capsys):
    monkeypatch.setattr(claims_module, "CLAIMS", [_agrees, _disagrees, _not_comparable])
    report = run_module.run(tmp_path)
    assert report.completed
    assert report.claim_counts() == {"agree": 1, "disagree": 1, "not_comparable": 1,
                                     "not_evaluated": 0, "total": 3}
    text = (tmp_path / "REPORT.md").read_text()
    assert "Run completed: True. Claims: 1 agree, 1 do not, 1 not comparable" in text
    code = main(["reproduce", "--out", str(tmp_path / "cli"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["completed"] is True and "ok" not in out
    assert out["claims_count"]["disagree"] == 1


def test_a_claim_that_cannot_be_evaluated_fails_the_run(tmp_path, no_figures, monkeypatch,
                                                        capsys):
    monkeypatch.setattr(claims_module, "CLAIMS", [_agrees, _fails])
    report = run_module.run(tmp_path)
    assert not report.completed and report.claim_counts()["not_evaluated"] == 1
    code = main(["reproduce", "--out", str(tmp_path / "cli")])
    err = capsys.readouterr().err
    assert code == 1 and "claims not evaluated" in err


def _measures_nan(quick: bool = False) -> Claim:
    """A claim whose measurement holds non-finite numbers (a rate of an empty group)."""
    import math

    import numpy as np

    return Claim("n", "paper n", "ours n", True, "measured",
                 {"rate": math.nan, "spread": np.float64(math.inf), "ok": [1.0, math.nan]})


def test_summary_json_is_strict_json(tmp_path, no_figures, monkeypatch):
    monkeypatch.setattr(claims_module, "CLAIMS", [_measures_nan])
    run_module.run(tmp_path)

    def refuse(token: str) -> None:
        raise AssertionError(f"non-strict JSON token {token} in summary.json")

    doc = json.loads((tmp_path / "summary.json").read_text(), parse_constant=refuse)
    text = json.dumps(doc)
    assert '"rate": null' in text and '"spread": null' in text and "[1.0, null]" in text
