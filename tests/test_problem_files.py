"""Problem files: loading, validation errors naming the field and range, overrides."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from castopt.errors import ParameterError
from castopt.models.one_cable import OneCable, check_instance
from castopt.params import parse_overrides
from castopt.problems import PROBLEMS_DIR, load_problem_file

GOOD = """
[problem]
kind = "one_cable"
[model]
m = 2.0
u_max = 3.0
[defaults]
x0 = 1.0
v0 = 0.0
xt = 0.5
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_every_shipped_problem_file_loads():
    files = sorted(PROBLEMS_DIR.glob("*.toml"))
    assert files, "no problem files shipped"
    for path in files:
        pf = load_problem_file(path)
        assert pf.kind
        assert len(pf.digest()) == 64


def test_defaults_filled_and_values_typed(tmp_path):
    pf = load_problem_file(write(tmp_path, GOOD))
    assert pf.values["model"] == {"m": 2.0, "u_max": 3.0}
    assert pf.values["solver"]["N"] == 30 and isinstance(pf.values["solver"]["N"], int)


def test_override_changes_value_and_digest(tmp_path):
    pf = load_problem_file(write(tmp_path, GOOD))
    other = pf.with_overrides(parse_overrides(["u_max=4", "solver.N=12"]))
    assert other.values["model"]["u_max"] == 4.0 and other.values["solver"]["N"] == 12
    assert other.digest() != pf.digest()
    assert pf.with_overrides({"u_max": "3.0"}).digest() == pf.digest()


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        (GOOD.replace("m = 2.0", "m = -1.0"), "model.m", "(0.0, inf)"),
        (GOOD.replace("m = 2.0", "m = 0.0"), "model.m", "out of range"),
        (GOOD.replace("u_max = 3.0", "u_max = 0.0"), "model.u_max", "(0.0, inf)"),
        (GOOD.replace("u_max = 3.0", "u_max = nan"), "model.u_max", "finite"),
        (GOOD.replace("u_max = 3.0", "u_max = inf"), "model.u_max", "finite"),
        (GOOD.replace("x0 = 1.0", "x0 = nan"), "defaults.x0", "finite"),
        (GOOD.replace("m = 2.0", "m = \"heavy\""), "model.m", "number"),
        (GOOD.replace("m = 2.0", "m = 2.0\nmass = 1.0"), "model.mass", "unknown key"),
        (GOOD + "\n[extra]\na = 1\n", "extra", "unknown section"),
        (GOOD.replace('kind = "one_cable"', 'kind = "two_cable"'), "problem.kind", "unknown kind"),
        (GOOD.replace('[problem]\nkind = "one_cable"', ""), "problem.kind", "missing"),
        (GOOD + "\n[solver]\nN = 2.5\n", "solver.N", "integer"),
        ("[problem\nkind=1", None, "not valid TOML"),
    ],
)
def test_bad_problem_files_name_the_field(tmp_path, text, field, words):
    with pytest.raises(ParameterError) as info:
        load_problem_file(write(tmp_path, text))
    if field is not None:
        assert info.value.field == field
    assert words in str(info.value)


def test_missing_required_field(tmp_path):
    from castopt.params import Field, Schema

    schema = Schema("demo", {"model": {"m": Field("float", unit="kg", lower=0.0)}})
    with pytest.raises(ParameterError) as info:
        schema.validate({"model": {}})
    assert info.value.field == "model.m" and "missing" in str(info.value)


def test_unknown_override_and_bad_set_syntax(tmp_path):
    pf = load_problem_file(write(tmp_path, GOOD))
    with pytest.raises(ParameterError, match="unknown parameter"):
        pf.with_overrides({"gravity": "9.81"})
    with pytest.raises(ParameterError, match="KEY=VALUE"):
        parse_overrides(["u_max"])
    with pytest.raises(ParameterError, match="model.u_max"):
        pf.with_overrides({"u_max": "-2"})


@pytest.mark.parametrize(
    ("x0", "v0", "xt", "field"),
    [(1.0, 0.0, 0.0, "xt"), (0.0, 0.0, 1.0, "x0, v0"), (math.nan, 0.0, 1.0, "x0"),
     (1.0, math.inf, 1.0, "v0"), (1.0, 0.0, -math.inf, "xt")],
)
def test_bad_one_cable_instances(x0, v0, xt, field):
    with pytest.raises(ParameterError) as info:
        check_instance(x0, v0, xt)
    assert info.value.field == field


@pytest.mark.parametrize(("kwargs", "field"), [({"m": 0.0}, "m"), ({"u_max": -1.0}, "u_max"),
                                                 ({"m": math.nan}, "m")])
def test_bad_one_cable_model(kwargs, field):
    with pytest.raises(ParameterError) as info:
        OneCable(**kwargs)
    assert info.value.field == field


def test_problem_file_that_is_not_utf8_or_names_a_list_kind(tmp_path):
    path = tmp_path / "p.toml"
    path.write_bytes(b"\xff\xfe[problem]\n")
    with pytest.raises(ParameterError, match="not UTF-8") as info:
        load_problem_file(path)
    assert info.value.field == str(path)
    for kind in ('["one_cable"]', "3", "{a = 1}"):
        p = write(tmp_path, GOOD.replace('"one_cable"', kind, 1))
        with pytest.raises(ParameterError, match=r"expected the name of a kind.*p\.toml") as info:
            load_problem_file(p)
        assert info.value.field == "problem.kind"


@pytest.mark.parametrize(("over", "limit"), [(5, 4), (17, 16), (1, 0)])
def test_max_crossings_beyond_the_crossings_limit_is_an_error(over, limit):
    with pytest.raises(ParameterError, match="crossings_limit") as info:
        OneCable(max_crossings=over, crossings_limit=limit)
    assert info.value.field == "solver.max_crossings"
    model = OneCable(max_crossings=limit, crossings_limit=limit)  # equal is allowed
    assert model.max_crossings == model.crossings_limit
