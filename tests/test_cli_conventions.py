"""Conventions every ``castopt`` command keeps (see :mod:`castopt.cli`).

``--json``/``--set`` work before and after the sub-command; ``--set`` is refused where nothing
reads it; bad input exits 2 and a failed computation 1, each with a one-line reason on stderr;
wrong-kind problem files, unwritable outputs and out-of-range options are clear errors naming
the option, never tracebacks; JSON output is strict (no NaN/Infinity).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from castopt import cli
from castopt.cli import _to_jsonable, main
from castopt.errors import ParameterError

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "lut" / "one_cable.h5"


def _strict(text: str) -> object:
    """Parse JSON refusing the NaN/Infinity extensions."""

    def refuse(token: str) -> None:
        raise AssertionError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def run(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    cap = capsys.readouterr()
    if code != 0:  # every failure says why, on one line, and never as a traceback
        lines = [ln for ln in cap.err.splitlines() if ln.strip() and not ln.startswith("... ")]
        assert lines, f"exit {code} with empty stderr for {argv}"
        assert "Traceback" not in cap.err
    if "--json" in argv and cap.out.strip():
        _strict(cap.out)
    return code, cap.out, cap.err


@pytest.fixture
def afile(tmp_path):
    p = tmp_path / "afile"
    p.write_text("x\n")
    return p


@pytest.fixture
def rodir(tmp_path):
    """A folder nothing can be written to (immutable for root, read-only otherwise)."""
    d = tmp_path / "rodir"
    d.mkdir()
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i", str(d)], check=True)
    else:
        d.chmod(0o500)
    try:
        (d / "probe").write_text("")
    except OSError:
        pass
    else:  # pragma: no cover - the fixture itself failed
        raise AssertionError(f"could not make {d} unwritable")
    yield d
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", str(d)], check=True)
    else:
        d.chmod(0o700)


# 1. --json / --set at the group level -------------------------------------------------------

def test_group_level_json_is_honoured(capsys):
    code, after, _ = run(capsys, ["solve", "one_cable", "--method", "analytic", "--json"])
    assert code == 0
    code, before, _ = run(capsys, ["solve", "--json", "one_cable", "--method", "analytic"])
    assert code == 0
    a, b = _strict(after), _strict(before)
    assert a["tf"] == b["tf"] and a["status"] == "success"
    code, out, _ = run(capsys, ["lut", "--json", "info", str(TABLE)])
    assert code == 0 and _strict(out)["problem"] == "one_cable"


def test_group_level_set_is_applied_and_merged(capsys):
    base = _strict(run(capsys, ["solve", "one_cable", "--method", "analytic", "--json"])[1])
    code, out, _ = run(capsys, ["solve", "--set", "u_max=3", "one_cable", "--method", "analytic",
                                "--set", "m=2", "--json"])
    assert code == 0
    res = _strict(out)
    assert res["u_max"] == 3.0 and res["m"] == 2.0  # both positions, merged
    assert res["tf"] != base["tf"]
    # the group-level --set reaches the problem file: an out-of-range dt is refused by name
    code, _, err = run(capsys, ["simulate", "--set", "sim.dt=0", "planar", "--json"])
    assert code == 2 and "sim.dt" in err


# 2. --set where no problem file is read; malformed --set --------------------------------------

@pytest.mark.parametrize("argv", [["lut", "info", str(TABLE)], ["lut", "check", str(TABLE)],
                                  ["reproduce"], ["lut", "--set", "a=1", "info", str(TABLE)]])
def test_set_is_refused_where_nothing_reads_it(capsys, argv, monkeypatch):
    import castopt.reproduce

    monkeypatch.setattr(castopt.reproduce, "run", _must_not_run)
    extra = [] if "--set" in argv else ["--set", "a=1"]
    code, out, err = run(capsys, [*argv, *extra])
    assert code == 2 and "--set" in err and out == ""


@pytest.mark.parametrize("argv", [["solve", "one_cable", "--method", "analytic"],
                                  ["lut", "info", str(TABLE)], ["reproduce"],
                                  ["figures", "fig7", "--quick"], ["montecarlo", "--trials", "1"],
                                  ["simulate", "planar"]])
def test_malformed_set_is_always_bad_input(capsys, argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, [*argv, "--set", "foo"])
    assert code == 2 and "KEY=VALUE" in err


# 3. exit codes: bad input 2, failed computation 1 ---------------------------------------------

def test_table_input_errors_exit_2(capsys, tmp_path, afile):
    assert run(capsys, ["lut", "info", str(tmp_path / "nonexistent.h5")])[0] == 2
    assert run(capsys, ["lut", "info", str(afile)])[0] == 2  # not HDF5
    cut = tmp_path / "cut.h5"
    cut.write_bytes(TABLE.read_bytes()[:4000])
    assert run(capsys, ["lut", "info", str(cut)])[0] == 2  # damaged
    assert run(capsys, ["lut", "check", str(tmp_path / "nonexistent.h5")])[0] == 2
    assert run(capsys, ["lut", "check", str(tmp_path)])[0] == 2  # a folder, not a file
    # a damaged file is what `lut check` is for: a finding, exit 1, with the reason
    code, _, err = run(capsys, ["lut", "check", str(cut)])
    assert code == 1 and str(cut) in err


def test_refusing_to_overwrite_a_table_exits_2(capsys, tmp_path):
    out = tmp_path / "one_cable.h5"
    shutil.copy(TABLE, out)
    before = out.read_bytes()
    code, _, err = run(capsys, ["lut", "build", "one_cable", "--out", str(out), "--quiet"])
    assert code == 2 and "--force" in err
    assert out.read_bytes() == before


# 4. a failure says so on stderr ---------------------------------------------------------------

def test_infeasible_solve_exits_1_with_a_reason(capsys):
    code, out, err = run(capsys, ["solve", "davide_3d", "--throw-angle", "0.3", "--json"])
    res = _strict(out)
    assert code == 1 and res["status"] != "success"
    assert res["status"] in err and len(err.strip().splitlines()) == 1


def test_unreachable_target_exits_1_with_one_reason(capsys):
    code, out, err = run(capsys, ["solve", "planar_steering", "--target", "50", "--json"])
    assert code == 1 and _strict(out)["status"] == "unreachable"
    assert len(err.strip().splitlines()) == 1 and "closest reachable point" in err


# 5. wrong-kind problem files, unwritable outputs, the safety net ------------------------------

@pytest.mark.parametrize("argv, expected", [
    (["solve", "one_cable", "--problem", "planar_steering"], "one_cable"),
    (["solve", "planar_steering", "--problem", "one_cable"], "planar_steering"),
    (["solve", "planar_steering", "--problem", "planar_manipulator"], "planar_steering"),
    (["solve", "davide_3d", "--problem", "one_cable", "--throw-angle", "0.3"], "davide_3d"),
    (["simulate", "planar", "--problem", "one_cable"], "planar_manipulator"),
    (["solve", "one_cable", "--problem", "davide_3d", "--set", "u_max=3"], "one_cable"),
])
def test_wrong_kind_problem_file_is_named(capsys, argv, expected):
    code, _, err = run(capsys, argv)
    assert code == 2 and "--problem" in err and f"expects kind {expected!r}" in err


def _must_not_run(*_args, **_kwargs):
    raise AssertionError("the computation started although its output cannot be written")


@pytest.mark.parametrize("argv", [["figures", "fig7", "--quick"], ["simulate", "planar"],
                                  ["montecarlo", "--trials", "2", "--workers", "1"],
                                  ["reproduce", "--quick"]])
@pytest.mark.parametrize("where", ["afile", "rodir", "rodir/sub", ""])
def test_unwritable_output_is_refused_before_computing(capsys, argv, where, request,
                                                       monkeypatch):
    import castopt.figures.fig7
    import castopt.reproduce
    import castopt.sim.closed_loop
    import castopt.sim.montecarlo

    for mod, name in ((castopt.figures.fig7, "make"), (castopt.reproduce, "run"),
                      (castopt.sim.montecarlo, "run_montecarlo"),
                      (castopt.sim.closed_loop.ClosedLoop, "run")):
        monkeypatch.setattr(mod, name, _must_not_run)
    if where:
        head, *rest = where.split("/")
        where = str(Path(request.getfixturevalue(head), *rest))
    code, _, err = run(capsys, [*argv, "--out", where])
    assert code == 2 and "--out" in err
    if where:
        assert where in err


def test_out_of_range_montecarlo_options(capsys):
    for argv, option in ((["--seed", "-1"], "--seed"), (["--workers", "-1"], "--workers"),
                         (["--workers", "0"], "--workers"), (["--trials", "0"], "--trials")):
        code, _, err = run(capsys, ["montecarlo", *argv])
        assert code == 2 and err.startswith(f"castopt: error: {option}:")


def test_library_montecarlo_validates_before_working(monkeypatch):
    import castopt.problems

    monkeypatch.setattr(castopt.problems, "load_problem_file", _must_not_run)
    from castopt.sim.montecarlo import run_montecarlo

    for kwargs, field in (({"seed": -1}, "seed"), ({"workers": -1}, "workers"),
                          ({"trials": 0}, "trials"), ({"controllers": ("nope",)}, "controllers")):
        args = {"trials": 2, **kwargs}
        with pytest.raises(ParameterError) as info:
            run_montecarlo(**args, progress=False)
        assert info.value.field == field


def test_safety_net_oserror_and_internal_error(capsys, monkeypatch):
    import castopt.commands.lut as lut_cmd

    def oserror(_args):
        raise PermissionError(13, "Permission denied", "/some/where.h5")

    monkeypatch.setattr(lut_cmd, "run_info", oserror)
    code, _, err = run(capsys, ["lut", "info", str(TABLE)])
    assert code == 2 and "/some/where.h5" in err and "Permission denied" in err

    def boom(_args):
        raise KeyError("x0")

    monkeypatch.setattr(lut_cmd, "run_info", boom)
    monkeypatch.delenv("CASTOPT_DEBUG", raising=False)
    code, _, err = run(capsys, ["lut", "info", str(TABLE)])
    assert code == 1 and err.strip() == "castopt: internal error: KeyError: 'x0'"
    monkeypatch.setenv("CASTOPT_DEBUG", "1")
    assert main(["lut", "info", str(TABLE)]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_ctrl_c_ends_with_one_line_and_exit_130(capsys, monkeypatch):
    import castopt.commands.lut as lut_cmd

    def interrupted(_args):
        raise KeyboardInterrupt

    monkeypatch.setattr(lut_cmd, "run_info", interrupted)
    try:
        code, out, err = run(capsys, ["lut", "info", str(TABLE)])
    except KeyboardInterrupt:  # escaping main would also end the test session
        pytest.fail("KeyboardInterrupt escaped main()")
    assert code == 130 and out == "" and err == "castopt: interrupted (Ctrl-C)\n"


# 6. out-of-range simulate options; the catch radius applies on every path ---------------------

@pytest.mark.parametrize("argv, option", [
    (["--noise", "nan"], "--noise"), (["--noise", "-1"], "--noise"),
    (["--delay", "-5"], "--delay"), (["--speed", "99"], "--speed"),
    (["--speed", "nan"], "--speed"),
    (["--catch-radius", "-1"], "--catch-radius"), (["--catch-radius", "nan"], "--catch-radius"),
    (["--catch-radius", "0"], "--catch-radius"), (["--target", "inf"], "--target"),
    (["--controller", "resolve", "--noise", "nan"], "--noise"),
    (["--controller", "resolve", "--delay", "nan"], "--delay"),
    # options that do not apply, or absurd values, on the impulse (default) path too
    (["--noise", "1e6"], "--noise"), (["--delay", "1e9"], "--delay"),
    (["--speed", "0.3"], "--speed"), (["--direction", "away"], "--direction"),
    (["--target-motion", "step", "--speed", "0.3"], "--speed"),
    (["--vision", "--noise", "0.002"], "--noise"),
])
def test_out_of_range_simulate_options(capsys, argv, option, monkeypatch):
    import castopt.sim.closed_loop

    monkeypatch.setattr(castopt.sim.closed_loop.ClosedLoop, "run", _must_not_run)
    code, _, err = run(capsys, ["simulate", "planar", *argv])
    assert code == 2 and err.startswith(f"castopt: error: {option}:")


def test_catch_radius_is_applied_on_the_impulse_path(capsys):
    code, out, _ = run(capsys, ["simulate", "planar", "--json"])
    default = _strict(out)
    assert code == 0 and default["caught"] == (default["miss"] <= default["catch_radius"])
    tiny = default["miss"] / 10
    code, out, _ = run(capsys, ["simulate", "planar", "--catch-radius", repr(tiny), "--json"])
    res = _strict(out)
    assert code == 0 and res["catch_radius"] == pytest.approx(tiny)
    assert res["miss"] == pytest.approx(default["miss"]) and res["caught"] is False


def test_camera_and_motion_name_their_field():
    from castopt.sim.closed_loop import ClosedLoop
    from castopt.sim.target import Camera, TargetMotion

    motion = TargetMotion((1.7, 0.0))
    for kwargs, field in (({"sigma": math.nan}, "camera.sigma"), ({"delay": -1}, "camera.delay"),
                          ({"period": 0}, "camera.period"), ({"dropout": 2}, "camera.dropout"),
                          ({"delay": math.inf}, "camera.delay")):
        with pytest.raises(ParameterError) as info:
            Camera(motion, **kwargs)
        assert info.value.field == field
    with pytest.raises(ParameterError):
        TargetMotion((1.7, 0.0), "constant_velocity", speed=math.nan)
    from castopt.problems import load_problem_file

    values = load_problem_file("planar_manipulator").values
    for radius in (math.inf, math.nan, -1.0):
        with pytest.raises(ParameterError) as info:
            ClosedLoop(values, None, motion, catch_radius=radius)
        assert info.value.field == "catch_radius"


# 7. strict JSON -------------------------------------------------------------------------------

def test_to_jsonable_maps_non_finite_to_null():
    raw = {"a": np.float64("nan"), "b": float("inf"), "c": [np.float32("-inf"), 1.5],
           "d": np.array([np.nan, 2.0]), "e": (np.int64(3), -math.inf)}
    out = _to_jsonable(raw)
    assert out == {"a": None, "b": None, "c": [None, 1.5], "d": [None, 2.0], "e": [3, None]}
    json.dumps(out, allow_nan=False)


def test_json_output_is_strict_even_for_non_finite_results(capsys, monkeypatch):
    import castopt.commands.lut as lut_cmd

    monkeypatch.setattr(lut_cmd, "run_info",
                        lambda _a: {"x": float("nan"), "y": np.float64("inf"), "ok": 1})
    code, out, _ = run(capsys, ["lut", "info", str(TABLE), "--json"])
    assert code == 0 and _strict(out) == {"x": None, "y": None, "ok": 1}


def test_every_command_module_is_registered():
    parser = cli.build_parser()
    names = set(parser._subparsers._group_actions[0].choices)
    assert set(cli.COMMANDS) <= names


# 8. numeric options take negative numbers; their range check names them ----------------------

FLOAT_OPTIONS = [
    (["solve", "one_cable"], "--x0"), (["solve", "one_cable"], "--v0"),
    (["solve", "one_cable"], "--xt"), (["solve", "planar_steering"], "--target"),
    (["solve", "davide_3d"], "--throw-angle"),
    (["simulate", "planar"], "--target"), (["simulate", "planar"], "--target-y"),
    (["simulate", "planar"], "--speed"), (["simulate", "planar"], "--noise"),
    (["simulate", "planar"], "--delay"), (["simulate", "planar"], "--catch-radius"),
]


@pytest.fixture
def nothing_runs(monkeypatch):
    """Every computation behind the commands of FLOAT_OPTIONS fails the test if it starts."""
    import castopt.models.davide_ocp
    import castopt.models.one_cable
    import castopt.models.planar_steering
    import castopt.sim.closed_loop

    monkeypatch.setattr(castopt.sim.closed_loop.ClosedLoop, "run", _must_not_run)
    monkeypatch.setattr(castopt.models.one_cable.OneCable, "numeric", _must_not_run)
    monkeypatch.setattr(castopt.models.planar_steering.PlanarSteering, "solve", _must_not_run)
    monkeypatch.setattr(castopt.models.davide_ocp.DavideMinTime, "optimise", _must_not_run)
    monkeypatch.setattr(castopt.models.davide_ocp.DavideMinTime, "solve_at", _must_not_run)


@pytest.mark.parametrize("command, option", FLOAT_OPTIONS)
@pytest.mark.parametrize("token", ["-inf", "-nan", "-Infinity"])
def test_negative_non_finite_tokens_reach_the_range_check(capsys, nothing_runs, command, option,
                                                          token):
    code, _, err = run(capsys, [*command, option, token])
    assert code == 2
    assert err.startswith(f"castopt: error: {option}: expected a finite number"), err


@pytest.mark.parametrize("argv, option", [
    (["solve", "one_cable", "--x0", "-1e9"], "--x0"),
    (["solve", "planar_steering", "--target", "-1e9"], "--target"),
    (["solve", "planar_steering", "--target", "1.8,-1e9"], "--target"),
    (["solve", "davide_3d", "--target", "1", "-1e9", "0"], "--target"),
    (["solve", "davide_3d", "--target", "-inf", "0", "0"], "--target"),
    (["solve", "davide_3d", "--throw-angle", "-1e2"], "--throw-angle"),
    (["simulate", "planar", "--noise", "-1e-3"], "--noise"),
    (["simulate", "planar", "--delay", "-.5"], "--delay"),
    (["lut", "build", "one_cable", "--out", "x.h5", "--workers", "-1"], "--workers"),
])
def test_negative_out_of_range_numbers_are_named(capsys, nothing_runs, argv, option, tmp_path,
                                                 monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, argv)
    assert code == 2 and err.startswith(f"castopt: error: {option}: ")
    assert "out of range" in err or "finite" in err


def test_negative_numbers_are_values_for_every_parser():
    """Every (sub-)command parser reads ``-1e-3`` and ``-inf`` as values, not as options."""
    parser = cli.build_parser()
    seen = 0
    todo = [parser]
    while todo:
        p = todo.pop()
        seen += 1
        for token in ("-1", "-.5", "-1e-3", "-inf", "-NaN", "-1,0"):
            assert p._negative_number_matcher.match(token), (p.prog, token)
        for token in ("--json", "-h", "--target"):
            assert not p._negative_number_matcher.match(token), (p.prog, token)
        for action in p._actions:
            if isinstance(action, __import__("argparse")._SubParsersAction):
                todo.extend(action.choices.values())
    assert seen >= 12  # castopt, its groups and every leaf command


def test_negative_targets_are_solved_where_they_make_sense(capsys):
    """A negative value is a value: a one-cable start on the negative side solves."""
    code, out, _ = run(capsys, ["solve", "one_cable", "--method", "analytic", "--x0", "-1e0",
                                "--v0", "-0.5", "--xt", "-.5", "--json"])
    res = _strict(out)
    assert code == 0 and res["status"] == "success"
    assert (res["x0"], res["v0"], res["xt"]) == (-1.0, -0.5, -0.5)


# 9. a closed output pipe ends the command quietly ---------------------------------------------

def _run_into_closed_pipe(argv: list[str], stream: str = "stdout") -> subprocess.CompletedProcess:
    """Run the CLI with ``stream`` writing into a pipe whose reader has already gone."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("CASTOPT_DEBUG", None)
    other = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    other[stream] = write_end
    try:
        return subprocess.run([sys.executable, "-m", "castopt.cli", *argv], cwd=ROOT, env=env,
                              timeout=120, text=True, **other)
    finally:
        os.close(write_end)


@pytest.mark.parametrize("argv", [["solve", "one_cable", "--method", "analytic"],
                                  ["lut", "info", str(TABLE), "--json"]])
def test_closed_stdout_exits_141_without_a_traceback(argv):
    proc = _run_into_closed_pipe(argv)
    assert proc.returncode == cli.EXIT_BROKEN_PIPE == 141
    assert proc.stderr == ""  # no traceback, no "Exception ignored", no error line


def test_closed_pipe_keeps_a_failure_code():
    """A command that failed keeps its exit code when its stderr reader is gone."""
    proc = _run_into_closed_pipe(["solve", "one_cable", "--x0", "nan"], stream="stderr")
    assert proc.returncode == 2 and proc.stdout == ""


def test_closed_pipe_during_the_command_exits_141(monkeypatch, capsys):
    """Output the command writes itself (progress lines) into a closed pipe: quiet 141."""
    import castopt.commands.lut as lut_cmd

    def progress(_args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(lut_cmd, "run_info", progress)
    monkeypatch.setattr(cli, "_reader_gone", lambda stream: stream is sys.stdout)
    monkeypatch.setattr(cli, "_to_devnull", lambda stream: None)
    assert main(["lut", "info", str(TABLE)]) == 141
    assert capsys.readouterr().err == ""
    # a broken pipe that is none of the standard streams (a worker's socket) stays an error
    monkeypatch.setattr(cli, "_reader_gone", lambda stream: False)
    assert main(["lut", "info", str(TABLE)]) == 2
    assert "Broken pipe" in capsys.readouterr().err


def test_reader_gone_detects_a_closed_pipe_only():
    read_end, write_end = os.pipe()
    with open(write_end, "w", closefd=True) as stream:
        assert not cli._reader_gone(stream)  # the reader is still there
        os.close(read_end)
        assert cli._reader_gone(stream)
    with open(os.devnull, "w") as null:
        assert not cli._reader_gone(null)


# 10. lut build: a missing --out folder, a directory as SPEC; a quoted number -------------------

def test_lut_build_refuses_a_missing_out_folder(capsys, tmp_path, monkeypatch):
    import castopt.lut.build

    monkeypatch.setattr(castopt.lut.build, "build_table", _must_not_run)
    folder = tmp_path / "missing" / "sub"
    code, _, err = run(capsys, ["lut", "build", "one_cable", "--out", str(folder / "x.h5")])
    assert code == 2 and err.startswith("castopt: error: --out: ")
    assert str(folder) in err and "does not exist" in err
    assert not (tmp_path / "missing").exists()  # nothing was created


@pytest.mark.parametrize("spec", ["lut", "lut/", str(ROOT / "lut")])
def test_lut_build_names_a_directory_spec(capsys, spec, tmp_path, monkeypatch):
    import castopt.lut.build

    monkeypatch.setattr(castopt.lut.build, "build_table", _must_not_run)
    monkeypatch.chdir(ROOT)
    code, _, err = run(capsys, ["lut", "build", spec, "--out", str(tmp_path / "x.h5")])
    assert code == 2 and "is a directory" in err and "no such build spec" not in err


def test_quoted_number_in_a_problem_file_exits_2_naming_file_and_key(capsys, tmp_path):
    text = (ROOT / "problems" / "planar_steering.toml").read_text()
    path = tmp_path / "quoted.toml"
    path.write_text(text.replace("u_max = 2.0 ", 'u_max = "2.0" ', 1))
    assert 'u_max = "2.0"' in path.read_text()
    code, _, err = run(capsys, ["solve", "planar_steering", "--problem", str(path)])
    assert code == 2 and "model.u_max" in err and str(path) in err
    assert "expected a number" in err


# 11. a failed solve says why; what cannot be reached is refused before solving ------------------

def _davide_solution(status, tf=1.25, alpha0=2.2, arcs=(), iterations=300, message=""):
    from castopt.models.davide import CONTROL_NAMES, STATE_NAMES
    from castopt.ocp.solution import Solution

    return Solution(problem="davide_3d", status=status, return_status="", tf=tf,
                    t=np.linspace(0.0, tf, 3), x=np.zeros((3, 6)), u=np.zeros((2, 3)),
                    phase_of_interval=np.zeros(2, dtype=int), phase_durations=np.array([tf]),
                    statics={"alpha0": alpha0}, parameters={"target": np.zeros(3)}, cost=tf,
                    iterations=iterations, wall_time=0.0, max_violation=0.0,
                    state_names=STATE_NAMES, control_names=CONTROL_NAMES, arcs=arcs,
                    message=message)


@pytest.fixture(scope="module")
def davide():
    from castopt.models.davide_ocp import DavideMinTime
    from castopt.problems import load_problem_file

    return DavideMinTime.from_file(load_problem_file("davide_3d"))


def test_davide_reach_check_never_refuses_a_solved_target(davide):
    """Every point of lut/davide.h5 was solved in its tf: with tf_max = that tf it passes."""
    from castopt.lut.table import LookupTable

    table = LookupTable.load(ROOT / "lut" / "davide.h5")
    distance, height = (np.asarray(a.values) for a in table.axes)
    checked = 0
    for i, d in enumerate(distance):
        for j, h in enumerate(height):
            p = table.point((i, j))
            assert p["status"] == "success"
            target = np.array([d, 0.0, h])
            assert davide.out_of_reach(target, None, float(p["tf"])) == ""
            assert davide.out_of_reach(target, float(p["alpha0"]), float(p["tf"])) == ""
            checked += 1
    assert checked == 200
    # the targets of the problem file and one next to the platform (its grid solve converged
    # at tf = 1.264 s, see the slow test below)
    from castopt.problems import load_problem_file

    targets = load_problem_file("davide_3d").values["targets"]
    for t in (targets["default"], targets["p2p_no_gravity"], targets["p2p_gravity"]):
        assert davide.out_of_reach(np.array(t)) == ""
    assert davide.out_of_reach(np.array([0.2, 0.0, 0.1]), None, 1.264) == ""


def test_davide_reach_check_refuses_what_the_bound_excludes(davide):
    tf_stop = davide.geom.r * abs(davide.geom.omega0) / davide.max_acceleration()
    assert "stopping the throw speed" in davide.out_of_reach(np.array([1.5, 0, 0]), None,
                                                             0.9 * tf_stop)
    far = davide.out_of_reach(np.array([6.0, 0.0, 0.0]), None, 0.3)
    assert "5.5 m from the throw circle" in far and "moves at most" in far


@pytest.mark.parametrize("argv, words", [
    (["--set", "solver.tf_max=0.05"], "stopping the throw speed"),
    (["--set", "solver.tf_max=0.3", "--target", "6", "0", "0"], "moves at most"),
    (["--set", "solver.tf_max=0.3", "--target", "6", "0", "0", "--throw-angle", "5.4"],
     "from the throw position"),
])
def test_davide_out_of_reach_exits_1_without_solving(capsys, monkeypatch, argv, words):
    import castopt.models.davide_ocp as mod

    for name in ("sweep", "solve_fixed", "solve_free", "refine"):
        monkeypatch.setattr(mod.DavideMinTime, name, _must_not_run)
    code, out, err = run(capsys, ["solve", "davide_3d", *argv, "--json"])
    assert code == 1 and _strict(out)["status"] == "unreachable"
    assert "status unreachable" in err and words in err


def test_davide_refinement_failure_names_status_and_cause(davide, monkeypatch):
    """The [0.2, 0, 0.1] failure: grid optimum fine, refinement at its iteration limit with an
    arc of zero length and no message. The result must say which stage, status and why."""
    from castopt.models.davide_ocp import SweepResult
    from castopt.ocp import SolveStatus
    from castopt.ocp.solution import ControlArc

    grid = _davide_solution(SolveStatus.SUCCESS, tf=1.264, alpha0=2.2253, iterations=57)
    arcs = (ControlArc((0.0, 10.0, 10.0), 0, 0.0, 1.1164),
            ControlArc((10.0, 10.0, 0.0), 0, 1.1164, 1.1164),
            ControlArc((10.0, 10.0, 10.0), 0, 1.1164, 1.2535))
    refined = _davide_solution(SolveStatus.ITERATION_LIMIT, tf=1.2535, arcs=arcs)
    sweep = SweepResult(np.array([2.2253]), np.array([2.2253]), np.array([1.264]),
                        [SolveStatus.SUCCESS], [grid])
    monkeypatch.setattr(davide, "solve_free", lambda target, start: start)
    monkeypatch.setattr(davide, "refine", lambda g, fix_alpha0=None: (refined, math.inf))
    res = davide.optimise(np.array([0.2, 0.0, 0.1]), sweep=sweep)
    assert res.status is SolveStatus.ITERATION_LIMIT and res.tf == pytest.approx(1.264)
    assert "refinement ended with status iteration_limit" in res.message
    assert "arc 2 of 3" in res.message and "shrank to zero length" in res.message
    # without a vanished arc the iteration limit itself is the cause
    refined.arcs = (arcs[0], ControlArc((10.0, 10.0, 10.0), 0, 1.1164, 1.2535))
    res = davide.optimise(np.array([0.2, 0.0, 0.1]), sweep=sweep)
    assert "did not converge within its 300 iterations" in res.message


def test_davide_sweep_failure_names_the_statuses(davide):
    from castopt.models.davide_ocp import SweepResult
    from castopt.ocp import SolveStatus

    statuses = [SolveStatus.ITERATION_LIMIT] * 3 + [SolveStatus.INFEASIBLE]
    sweep = SweepResult(np.arange(4.0), np.arange(4.0), np.full(4, np.nan), statuses,
                        [None] * 4)
    res = davide.optimise(np.array([1.5, 0.0, 0.0]), sweep=sweep)
    assert res.status is SolveStatus.ITERATION_LIMIT  # the solves' status, not "infeasible"
    assert "no angle of the 4-angle sweep converged (3 iteration_limit)" in res.message
    assert "solver.tf_max" in res.message and "solver.max_iter" in res.message


def test_davide_cli_gives_a_bare_failure_its_likely_cause(capsys, monkeypatch):
    import castopt.models.davide_ocp as mod
    from castopt.ocp import SolveStatus

    bare = mod.DavideResult(SolveStatus.ITERATION_LIMIT, math.nan, 0.0, 0.0, None, None,
                            math.inf)
    monkeypatch.setattr(mod.DavideMinTime, "optimise", lambda self, target: bare)
    code, _, err = run(capsys, ["solve", "davide_3d", "--no-table"])
    assert code == 1 and "status iteration_limit at target [1.5, 0.0, 0.0]" in err
    assert "likely cause: IPOPT used all of solver.max_iter" in err


def test_davide_cli_seeds_the_global_optimum_from_the_table(capsys):
    code, out, _ = run(capsys, ["solve", "davide_3d", "--target", "1.1", "0.9", "0.1",
                                "--json"])
    res = _strict(out)
    assert code == 0 and res["status"] == "success"
    assert res["global_method"] == "table" and res["table_seeds"]
    assert 0 < res["solve_time_s"] < 30


def test_davide_cli_outside_the_table_says_it_runs_the_full_search(capsys, monkeypatch):
    import castopt.models.davide_ocp as mod
    from castopt.ocp import SolveStatus

    bare = mod.DavideResult(SolveStatus.ITERATION_LIMIT, math.nan, 0.0, 0.0, None, None,
                            math.inf)
    monkeypatch.setattr(mod.DavideMinTime, "optimise", lambda self, target: bare)
    code, out, _ = run(capsys, ["solve", "davide_3d", "--target", "2.6", "0", "0", "--json"])
    res = _strict(out)
    assert code == 1 and res["global_method"] == "global_search"
    assert "outside the table's domain" in res["global_method_note"]


def test_davide_cli_refuses_an_unreadable_table(capsys, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not a table")
    code, _, err = run(capsys, ["solve", "davide_3d", "--table", str(bad)])
    assert code == 2 and "bad.h5" in err


@pytest.mark.slow
def test_davide_target_next_to_the_platform_fails_with_its_reason(capsys):
    """Full run of the reported case (about a minute): the grid converges at every angle of the
    sweep, the refinement does not; the reason names the stage, the status and the cause."""
    code, out, err = run(capsys, ["solve", "davide_3d", "--target", "0.2", "0", "0.1", "--json"])
    res = _strict(out)
    assert code == 1 and res["grid_status"] == "success" and res["message"]
    assert "refinement ended with status" in err and res["status"] in err


def test_one_cable_beyond_tf_max_is_refused_before_solving(capsys, monkeypatch):
    import castopt.models.one_cable as mod

    monkeypatch.setattr(mod.OneCable, "numeric", _must_not_run)
    code, out, err = run(capsys, ["solve", "one_cable", "--x0", "-1000", "--json"])
    res = _strict(out)
    assert code == 1 and res["status"] == "unreachable" and res["tf"] > 100.0
    assert "beyond solver.tf_max = 100.0 s" in err


def test_planar_steering_nlp_failure_has_a_likely_cause(capsys):
    code, out, err = run(capsys, ["solve", "planar_steering", "--set", "solver.max_iter=3",
                                  "--json"])
    assert code == 1 and _strict(out)["status"] == "iteration_limit"
    assert "status iteration_limit for target (1.8, 0.0) m" in err
    assert "likely cause: IPOPT used all of solver.max_iter" in err


# 12. work bounds of the problem files, from the command line -----------------------------------

@pytest.mark.parametrize("argv, key", [
    (["solve", "planar_steering", "--target", "1.8", "--set", "solver.horizon=1e6"],
     "solver.horizon"),
    (["solve", "planar_steering", "--target", "1.8", "--set", "solver.horizon=1e6", "--form",
      "constant"], "solver.horizon"),
    (["simulate", "planar", "--set", "sim.t_max=1e6"], "sim.t_max"),
    (["simulate", "planar", "--set", "sim.dt=1e-9"], "sim.dt"),
])
def test_unbounded_work_is_refused_before_it_starts(capsys, nothing_runs, argv, key):
    code, _, err = run(capsys, argv)
    assert code == 2 and err.startswith(f"castopt: error: {key}: ") and "out of range" in err


def test_version(capsys):
    import castopt

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"castopt {castopt.__version__}"
