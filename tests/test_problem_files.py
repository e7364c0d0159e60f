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
        (GOOD.replace("m = 2.0", "m = -1.0"), "model.m", "(0.0, 1000.0]"),
        (GOOD.replace("m = 2.0", "m = 0.0"), "model.m", "out of range"),
        (GOOD.replace("u_max = 3.0", "u_max = 0.0"), "model.u_max", "(0.0, 10000.0]"),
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


# Every range is finite -----------------------------------------------------------------------

def _all_schemas():
    from castopt.figures.fig14 import SCHEMA as FIG14
    from castopt.lut.adapters import ADAPTERS, adapter_class
    from castopt.problems import SCHEMAS, schema_for

    out = {kind: schema_for(kind).sections for kind in SCHEMAS}
    out["fig14"] = FIG14.sections
    for name in ADAPTERS:
        out[f"adapter {name}"] = {"options": adapter_class(name).OPTIONS}
    return out


def test_every_numeric_field_has_a_finite_range():
    numeric = 0
    for kind, sections in _all_schemas().items():
        for section, fields in sections.items():
            for name, spec in fields.items():
                if spec.kind not in ("float", "int", "vector"):
                    continue
                numeric += 1
                where = f"{kind}: {section}.{name}"
                assert spec.lower is not None and math.isfinite(spec.lower), where
                assert spec.upper is not None and math.isfinite(spec.upper), where
                assert spec.lower <= spec.upper, where
                if not spec.required:  # the default lies inside its own range
                    spec.check(where, spec.default)
    assert numeric > 100  # every schema was walked


@pytest.mark.parametrize(("key", "value"), [
    ("solver.horizon", "1e6"), ("solver.kernel_dt", "1e-9"), ("solver.n_scan", "5000"),
    ("solver.max_iter", "100000"), ("model.u_max", "1e300"), ("throw.y_base", "1e9"),
])
def test_planar_steering_work_bounds(key, value):
    pf = load_problem_file("planar_steering")
    with pytest.raises(ParameterError, match="out of range") as info:
        pf.with_overrides({key: value})
    assert info.value.field == key


@pytest.mark.parametrize(("key", "value"), [
    ("sim.t_max", "1e6"), ("sim.dt", "1e-9"), ("swing.kp2", "1e300"), ("task.target_x", "1e9"),
])
def test_planar_manipulator_work_bounds(key, value):
    pf = load_problem_file("planar_manipulator")
    with pytest.raises(ParameterError, match="out of range") as info:
        pf.with_overrides({key: value})
    assert info.value.field == key


def test_simulation_recorder_is_bounded_at_the_extremes():
    """t_max / dt rows of 105 bytes (t, 6 states, 5 inputs, phase, brake): at most 100 MB."""
    from castopt.models.planar_manipulator import SCHEMA

    sim = SCHEMA.sections["sim"]
    rows = sim["t_max"].upper / sim["dt"].lower + 1
    row_bytes = 8 + 6 * 8 + 5 * 8 + 8 + 1
    assert rows * row_bytes < 100e6
    assert sim["t_max"].default * 3 <= sim["t_max"].upper  # room for slow swings


def test_steering_kernel_work_is_bounded_at_the_extremes():
    """horizon / kernel_dt RK4 steps per flight, n_scan flights per kernel scan."""
    from castopt.models.planar_steering import SCHEMA

    s = SCHEMA.sections["solver"]
    steps = s["horizon"].upper / s["kernel_dt"].lower
    assert steps <= 1e5 and steps * s["n_scan"].upper <= 1.01e8


def test_planar_steering_at_the_largest_horizon_matches_the_default():
    """The flight lands long before the bound, so the largest horizon changes nothing."""
    from castopt.models.planar_steering import SCHEMA, PlanarSteering

    pf = load_problem_file("planar_steering")
    top = pf.with_overrides({"solver.horizon": repr(SCHEMA.sections["solver"]["horizon"].upper)})
    a = PlanarSteering.from_file(pf).solve((1.8, 0.0), form="constant")
    b = PlanarSteering.from_file(top).solve((1.8, 0.0), form="constant")
    assert a.success and b.success
    assert b.as_dict()["tf_s"] == pytest.approx(a.as_dict()["tf_s"], rel=1e-6)


# Values of a typed file are typed ------------------------------------------------------------

@pytest.mark.parametrize(("old", "new", "field", "expected"), [
    ("u_max = 3.0", 'u_max = "2.0"', "model.u_max", "expected a number"),
    ("x0 = 1.0", 'x0 = "1"', "defaults.x0", "expected a number"),
    ("xt = 0.5", 'xt = 0.5\n[solver]\nN = "30"', "solver.N", "expected an integer"),
])
def test_quoted_number_in_a_problem_file_is_refused(tmp_path, old, new, field, expected):
    path = write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ParameterError) as info:
        load_problem_file(path)
    msg = str(info.value)
    assert info.value.field == field and expected in msg and str(path) in msg
    assert "without quotes" in msg


def test_quoted_vector_and_bool_in_problem_files_are_refused(tmp_path):
    text = (PROBLEMS_DIR / "planar_steering.toml").read_text()
    path = tmp_path / "ps.toml"
    path.write_text(text.replace("q = [0.6, 0.0, 0.495]", 'q = "0.6, 0.0, 0.495"'))
    with pytest.raises(ParameterError, match=r"a list of 3 numbers in .*ps\.toml") as info:
        load_problem_file(path)
    assert info.value.field == "throw.q"
    path.write_text(text.replace("q = [0.6, 0.0, 0.495]", 'q = [0.6, "0.0", 0.495]'))
    with pytest.raises(ParameterError, match="string '0.0'") as info:
        load_problem_file(path)
    assert info.value.field == "throw.q[1]"


def test_set_text_is_still_converted():
    pf = load_problem_file("planar_steering")
    other = pf.with_overrides(parse_overrides(["u_max=1.5", "q=[0.5, 0, 0.495]",
                                               "solver.N=30"]))
    assert other.values["model"]["u_max"] == 1.5 and other.values["solver"]["N"] == 30
    assert other.values["throw"]["q"] == [0.5, 0.0, 0.495]


@pytest.mark.parametrize(("old", "new", "field"), [
    ("batch_size = 21", 'batch_size = "21"', "table.batch_size"),
    ("start = -2.0", 'start = "-2.0"', "grid.x0.start"),
    ("samples = 41", 'samples = "41"', "options.samples"),
    ("[options]", '[problem_overrides]\n"model.u_max" = "2.0"\n\n[options]', "model.u_max"),
])
def test_quoted_number_in_a_build_spec_is_refused(tmp_path, old, new, field):
    from castopt.lut.spec import SPEC_DIR, load_spec

    text = (SPEC_DIR / "one_cable.toml").read_text()
    assert old in text
    path = tmp_path / "spec.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ParameterError) as info:
        load_spec(path)
    assert info.value.field == field and "without quotes" in str(info.value)
    path.write_text(text)
    assert load_spec(path).batch_size == 21  # the unquoted file loads


def test_a_grid_of_too_many_points_is_refused(tmp_path):
    from castopt.lut.spec import MAX_POINTS, SPEC_DIR, load_spec

    text = (SPEC_DIR / "one_cable.toml").read_text().replace("num = 21", "num = 100000")
    path = tmp_path / "spec.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=f"at most {MAX_POINTS}") as info:
        load_spec(path)
    assert info.value.field == "grid"


def test_a_directory_is_neither_a_problem_file_nor_a_spec(tmp_path):
    from castopt.lut.spec import SPEC_DIR, load_spec

    with pytest.raises(ParameterError, match="is a directory"):
        load_problem_file(PROBLEMS_DIR)
    with pytest.raises(ParameterError, match="is a directory.*one_cable.toml") as info:
        load_spec(SPEC_DIR)
    assert info.value.field == "SPEC"
    with pytest.raises(ParameterError, match="is a directory"):
        load_spec(tmp_path)


def test_a_non_finite_grid_end_is_named_and_a_folder_is_not_a_table(tmp_path):
    from castopt.errors import ParameterError, TableError
    from castopt.lut.schema import read_bytes
    from castopt.lut.spec import load_spec

    for key in ("start", "stop"):
        with pytest.raises(ParameterError) as info:
            load_spec("davide", {f"grid.distance.{key}": "nan"})
        assert info.value.field == f"grid.distance.{key}" and "finite" in str(info.value)
    with pytest.raises(TableError, match="is a folder"):
        read_bytes(tmp_path)
