"""A table build never destroys what is at its output, and damaged inputs give clear errors.

Every test works on small analytic 1-cable tables in ``tmp_path`` (the committed tables are
never touched).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from castopt.errors import ParameterError, TableError
from castopt.lut.build import Executor, build_table, run_batch
from castopt.lut.journal import Journal
from castopt.lut.spec import load_spec
from castopt.lut.table import LookupTable, check_table

SMALL = {"grid.x0.num": "3", "grid.v0.num": "3", "table.batch_size": "3"}
OTHER = {"grid.x0.num": "4", "grid.v0.num": "3", "table.batch_size": "3"}


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """A complete table of SMALL (copied by every test that changes it)."""
    path = tmp_path_factory.mktemp("safety") / "small.h5"
    build_table(load_spec("one_cable", SMALL), path, workers=0, progress=False)
    return path


@pytest.fixture
def table(built, tmp_path) -> Path:
    path = tmp_path / "t.h5"
    path.write_bytes(built.read_bytes())
    return path


class FailAfterOne(Executor):
    """Solves the first batch, then fails (a crash in the middle of a build)."""

    label = "fails after one batch"

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc

    def run(self, spec_json, batch_ids):
        yield run_batch(spec_json, batch_ids[0])
        raise self.exc


# ------------------------------------------------------------------ item 1: resume is safe
def test_resume_onto_a_table_of_another_digest_is_refused_untouched(table):
    before = sha(table)
    with pytest.raises(TableError, match=r"cannot resume .*t\.h5.*grid\.x0: 3 values"):
        build_table(load_spec("one_cable", OTHER), table, workers=0, resume=True,
                    progress=False)
    assert sha(table) == before
    assert not Journal(table).dir.exists()
    # the same digest: a no-op that solves nothing
    rep = build_table(load_spec("one_cable", SMALL), table, workers=0, resume=True,
                      progress=False)
    assert rep.solved_points == 0 and rep.complete and sha(table) == before


@pytest.mark.parametrize("resume,force", [(True, False), (False, False), (False, True)])
def test_a_file_that_is_not_a_table_is_never_overwritten(tmp_path, resume, force):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    with pytest.raises(TableError, match=r"notes\.txt: not an HDF5 file"):
        build_table(load_spec("one_cable", SMALL), notes, workers=0, resume=resume,
                    force=force, progress=False)
    assert notes.read_text() == "my notes\n"
    assert not Journal(notes).dir.exists()


def test_resume_with_a_journal_of_another_digest_names_the_difference(table):
    spec_other = load_spec("one_cable", OTHER)
    Journal(table).start({"digest": spec_other.digest(), "spec": spec_other.to_json(),
                          "problem_canonical": spec_other.problem_file.canonical()})
    before = sha(table)
    with pytest.raises(TableError, match=r"cannot resume.*grid\.x0"):
        build_table(load_spec("one_cable", SMALL), table, workers=0, resume=True,
                    progress=False)
    assert sha(table) == before


# ------------------------------------------------------------------ item 2: failures are safe
@pytest.mark.parametrize("kwargs,field", [
    ({"workers": -1, "force": True}, "--workers"),
    ({"workers": -1, "resume": True}, "--workers"),
    ({"workers": 1.5, "force": True}, "--workers"),
    ({"dask_local": 0, "force": True}, "--dask-local"),
    ({"dask_scheduler": "notaurl", "force": True}, "--dask-scheduler"),
    ({"dask_scheduler": "tcp://host:99999", "force": True}, "--dask-scheduler"),
    ({"dask_scheduler": "tcp://h:1", "dask_local": 2, "force": True}, "--dask-scheduler"),
])
def test_bad_executor_options_are_refused_before_the_table_is_touched(table, kwargs, field):
    before = sha(table)
    with pytest.raises(ParameterError) as err:
        build_table(load_spec("one_cable", OTHER), table, progress=False, **kwargs)
    assert err.value.field == field
    assert sha(table) == before
    assert not Journal(table).dir.exists()


@pytest.mark.parametrize("exc", [RuntimeError("worker died"), KeyboardInterrupt()])
def test_a_failed_forced_rebuild_keeps_the_old_table_and_resumes(table, exc):
    before = sha(table)
    other = load_spec("one_cable", OTHER)
    with pytest.raises(type(exc)):
        build_table(other, table, executor=FailAfterOne(exc), force=True, progress=False)
    # the old table is intact and still loads; the new build is in the journal
    assert sha(table) == before
    LookupTable.load(table, expect=load_spec("one_cable", SMALL))
    journal = Journal(table)
    assert len(journal.batches()) == 1
    # a plain build is refused, --resume finishes the forced build and replaces the table
    with pytest.raises(TableError, match="interrupted build"):
        build_table(other, table, workers=0, progress=False)
    rep = build_table(other, table, workers=0, resume=True, progress=False)
    assert rep.reused_points == 3 and rep.solved_points == other.n_points - 3
    assert not journal.dir.exists()
    t = LookupTable.load(table, expect=other)
    assert t.n_points == other.n_points and check_table(table)["ok"]


def test_a_failed_first_build_leaves_no_table(tmp_path):
    out = tmp_path / "new.h5"
    with pytest.raises(RuntimeError):
        build_table(load_spec("one_cable", SMALL), out, executor=FailAfterOne(RuntimeError()),
                    progress=False)
    assert not out.exists()
    with pytest.raises(TableError):
        LookupTable.load(out)
    rep = build_table(load_spec("one_cable", SMALL), out, workers=0, resume=True,
                      progress=False)
    assert rep.complete and rep.reused_points == 3


# ------------------------------------------------------------------ item 3: output paths
def test_bad_output_paths_are_refused_before_any_work(tmp_path):
    spec = load_spec("one_cable", SMALL)
    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = [("", "empty"), (str(tmp_path), "is a directory"),
             (str(afile / "t.h5"), "is not a directory"),
             ("/sys/castopt-test.h5", "cannot create files")]
    for out, words in cases:
        with pytest.raises(ParameterError, match=words) as err:
            build_table(spec, out, workers=0, progress=False)
        assert err.value.field == "--out"
    assert afile.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


# ------------------------------------------------------------------ item 4: damaged files
@pytest.mark.parametrize("text", ["{bad", "[1, 2]", "\udcff"])
def test_a_damaged_journal_is_a_table_error_naming_meta_json(table, text):
    journal = Journal(table)
    journal.dir.mkdir()
    journal.meta_path.write_bytes(text.encode("utf-8", "surrogateescape"))
    before = sha(table)
    with pytest.raises(TableError, match=r"meta\.json: damaged build journal"):
        build_table(load_spec("one_cable", SMALL), table, workers=0, resume=True,
                    progress=False)
    assert sha(table) == before
    # --force starts over from scratch and succeeds
    rep = build_table(load_spec("one_cable", SMALL), table, workers=0, force=True,
                      progress=False)
    assert rep.complete and not journal.dir.exists()


def _set_attr(path: Path, key: str, value) -> None:
    with h5py.File(path, "r+") as f:
        f.attrs[key] = value


def _replace_status(path: Path, status: np.ndarray) -> None:
    with h5py.File(path, "r+") as f:
        del f["points/status"]
        f["points"].create_dataset("status", data=status.astype("i1"))


@pytest.mark.parametrize("damage,words", [
    (lambda p: _set_attr(p, "status_names", "[[["), "status_names"),
    (lambda p: _set_attr(p, "status_names", "[1, 2]"), "status_names"),
    (lambda p: _set_attr(p, "complete", "yes"), "complete"),
    (lambda p: _set_attr(p, "complete", 7), "complete"),
    (lambda p: _set_attr(p, "resumed_by", "xx"), "resumed_by"),
    (lambda p: _set_attr(p, "n_done", "many"), "n_done"),
    (lambda p: _set_attr(p, "grid_shape", "3x3"), "grid_shape"),
    (lambda p: _set_attr(p, "schema_version", "one"), "schema version"),
    (lambda p: _replace_status(p, np.zeros(4)), "points/status has 4 rows"),
    (lambda p: _replace_status(p, np.full(9, 120)), "points/status has 9 codes outside"),
    (lambda p: _replace_status(p, np.full(9, -1)), "points/status has 9 codes outside"),
])
def test_a_damaged_table_is_a_table_error_naming_the_item(table, damage, words):
    damage(table)
    for allow in (False, True):
        with pytest.raises(TableError, match=rf"t\.h5: .*{words}"):
            LookupTable.load(table, allow_incomplete=allow)
    report = check_table(table)
    assert not report["ok"] and any(words in p for p in report["problems"])
    # a resume onto it is refused or rebuilds; it never crashes with another exception
    try:
        build_table(load_spec("one_cable", SMALL), table, workers=0, resume=True,
                    progress=False)
    except TableError as exc:
        assert "t.h5" in str(exc)


# ------------------------------------------------------------------ items 5, 6: spec input
@pytest.mark.parametrize("key,value,words", [
    ("grid.x0.values", "[a,b]", "list of numbers"),
    ("grid.x0.num", "1.5", "integer"),
    ("grid.x0.num", "0", "out of range"),
    ("table.batch_size", "2.7", "integer"),
    ("table.batch_size", "true", "integer"),
])
def test_spec_overrides_of_the_wrong_type_name_the_key(key, value, words):
    with pytest.raises(ParameterError, match=words) as err:
        load_spec("one_cable", {**SMALL, key: value})
    assert err.value.field == key


def test_an_integral_float_is_an_integer():
    spec = load_spec("one_cable", {**SMALL, "grid.x0.num": "3.0", "table.batch_size": "3e0"})
    assert spec.grid_shape == (3, 3) and spec.batch_size == 3


GOOD_SPEC = """
[table]
adapter = "one_cable"
problem = "one_cable"
[grid.x0]
start = -1.0
stop = 1.0
num = 3
[grid.v0]
values = [-1.0, 0.0, 1.0]
"""


@pytest.mark.parametrize("extra,field", [
    ("table = 3\n[grid.x0]\nvalues = [0.0, 1.0]\n", "table"),
    ('problem_overrides = "x"\n', "problem_overrides"),
    ("options = [1, 2]\n", "options"),
    ('grid = 3\n[table]\nadapter = "one_cable"\nproblem = "one_cable"\n', "grid"),
])
def test_spec_sections_of_the_wrong_type_name_the_file_and_key(tmp_path, extra, field):
    path = tmp_path / "s.toml"
    path.write_text(extra + (GOOD_SPEC if field not in ("table", "grid") else ""))
    with pytest.raises(ParameterError, match=r"s\.toml") as err:
        load_spec(path)
    assert err.value.field == field


def test_spec_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes(GOOD_SPEC.encode() + b"\xff")
    with pytest.raises(ParameterError, match="not UTF-8") as err:
        load_spec(path)
    assert err.value.field == str(path)
    path.write_text(GOOD_SPEC)
    assert load_spec(path).grid_shape == (3, 3)
