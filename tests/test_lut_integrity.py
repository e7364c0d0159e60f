"""A complete table is sealed: item checksums and a seal over the whole file. Byte flips anywhere
and valid-looking edits are refused by ``LookupTable.load`` and ``lut check`` with a TableError
naming the item; version-1 tables are migrated by ``castopt lut seal``."""

from __future__ import annotations

import hashlib
import os
import random
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from castopt.cli import main as cli_main
from castopt.errors import TableError
from castopt.lut.build import build_table
from castopt.lut.integrity import CHECKSUM_ATTR, USERBLOCK_SIZE, read_items
from castopt.lut.schema import write_items
from castopt.lut.seal import seal_table
from castopt.lut.spec import load_spec
from castopt.lut.table import LookupTable, check_table

# 9 x 9 analytic grid in 9 batches: several chunks per dataset
SMALL = {"grid.x0.num": "9", "grid.v0.num": "9", "table.batch_size": "9"}


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def sealed(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("integrity") / "t.h5"
    build_table(load_spec("one_cable", SMALL), path, workers=0, progress=False)
    return path


@pytest.fixture
def table(sealed, tmp_path) -> Path:
    path = tmp_path / "t.h5"
    shutil.copy(sealed, path)
    return path


def regions(path: Path) -> dict[str, list[tuple[int, int]]]:
    """Byte ranges ``[start, stop)`` of dataset payloads and of HDF5 metadata in a file."""
    payload: list[tuple[int, int]] = []
    meta: list[tuple[int, int]] = [(USERBLOCK_SIZE, USERBLOCK_SIZE + 48)]  # superblock
    with h5py.File(path, "r") as f:
        objs = [f]
        f.visititems(lambda name, obj: objs.append(obj))
        for obj in objs:
            addr = USERBLOCK_SIZE + h5py.h5o.get_info(obj.id).addr  # relative to the base
            meta.append((addr, addr + 64))  # object header: messages, attributes
            if isinstance(obj, h5py.Dataset):
                if obj.chunks is None:
                    start = obj.id.get_offset()
                    payload.append((start, start + obj.id.get_storage_size()))
                else:
                    for i in range(obj.id.get_num_chunks()):
                        info = obj.id.get_chunk_info(i)
                        payload.append((info.byte_offset, info.byte_offset + info.size))
    return {"payload": payload, "metadata": meta}


def flip(path: Path, offset: int, rng: random.Random) -> None:
    raw = bytearray(path.read_bytes())
    raw[offset] ^= 1 << rng.randrange(8)
    path.write_bytes(bytes(raw))


def test_random_byte_flips_are_all_refused(sealed, tmp_path):
    seed = int.from_bytes(os.urandom(4), "little")
    rng = random.Random(seed)
    size = sealed.stat().st_size
    where = regions(sealed)
    assert len(where["payload"]) > 10 and len(where["metadata"]) > 10
    offsets: list[tuple[str, int]] = []
    for kind, count in (("payload", 12), ("metadata", 12)):
        for _ in range(count):
            a, b = rng.choice(where[kind])
            offsets.append((kind, rng.randrange(a, b)))
    offsets += [("user block", rng.randrange(USERBLOCK_SIZE)) for _ in range(3)]
    offsets += [("anywhere", rng.randrange(size)) for _ in range(8)]
    for kind, offset in offsets:
        bad = tmp_path / "flipped.h5"
        shutil.copy(sealed, bad)
        flip(bad, offset, rng)
        where_ = f"seed {seed}: flip in {kind} at byte {offset}"
        for allow in (False, True):
            try:
                LookupTable.load(bad, allow_incomplete=allow)
            except TableError as exc:
                assert "flipped.h5: " in str(exc), where_
            else:
                raise AssertionError(f"{where_}: the table loaded")
        report = check_table(bad)
        assert not report["ok"], where_
        assert cli_main(["lut", "check", str(bad)]) == 1, where_
    assert len(offsets) >= 20
    # a flip in the superblock signature: h5py cannot even open the file
    bad = tmp_path / "flipped.h5"
    shutil.copy(sealed, bad)
    flip(bad, USERBLOCK_SIZE + 1, rng)
    with pytest.raises(OSError):
        h5py.File(bad, "r")
    with pytest.raises(TableError, match="not an HDF5 file|damaged"):
        LookupTable.load(bad)


def _edit(path: Path, fn) -> None:
    with h5py.File(path, "r+") as f:
        fn(f)


def _add_to(name: str, index: int, delta: float):
    def fn(f):
        f[name][index] = f[name][index] + delta
    return fn


def _set_attr(obj: str, key: str, value):
    def fn(f):
        f[obj].attrs[key] = value
    return fn


def _del_attr(obj: str, key: str):
    def fn(f):
        del f[obj].attrs[key]
    return fn


EDITS = [
    (_add_to("points/tf", 41, 0.5), "dataset /points/tf does not match its checksum"),
    (_add_to("points/x", 41, 0.5), "dataset /points/x does not match"),
    (_set_attr("/", "adapter_target_xt", 5.0), "root attribute adapter_target_xt does not match"),
    (_set_attr("/", "n_failed", 0), "root attribute n_failed does not match"),
    (_add_to("axes/x0", 0, -0.25), "dataset /axes/x0 does not match"),  # still increasing
    (_add_to("points/status", 3, 1), "dataset /points/status does not match"),
    (_add_to("batches/done", 0, -1.0), "dataset /batches/done does not match"),
    (_set_attr("points/tf", "interpolate", np.int8(0)),
     "attribute interpolate of /points/tf does not match"),
    (_set_attr("points/tf", "unit", "ms"), "attribute unit of /points/tf does not match"),
    (_del_attr("/", "description"), "root attribute description is missing"),
    (lambda f: f["points"].create_dataset("extra", data=np.zeros(81)),
     "dataset /points/extra was added after the table was sealed"),
    (_set_attr("/", "complete", np.int8(0)), "root attribute complete does not match"),
    (_del_attr("/", CHECKSUM_ATTR), "no item checksums"),
]


@pytest.mark.parametrize("edit,words", EDITS)
def test_valid_looking_edits_are_refused_naming_the_item(table, edit, words):
    _edit(table, edit)
    with pytest.raises(TableError, match=rf"t\.h5: {words}"):
        LookupTable.load(table, allow_incomplete=True)
    report = check_table(table)
    assert not report["ok"] and any(words in p for p in report["problems"]), report["problems"]


def test_an_edit_that_keeps_every_item_checksum_is_found_by_the_file_seal(table):
    raw = bytearray(table.read_bytes())
    raw[USERBLOCK_SIZE - 1] ^= 0x01  # the seal's NUL padding
    table.write_bytes(bytes(raw))
    with pytest.raises(TableError, match="differ from its seal"):
        LookupTable.load(table)


def _reseal(path: Path, change) -> None:
    """Change items, then write and seal them as a build would (checksums match)."""
    f = h5py.File(path, "r")
    items = read_items(f, path, layout=True)
    f.close()
    change(items)
    path.unlink()
    write_items(path, items)


def test_a_non_increasing_axis_is_refused_even_when_sealed(table):
    def reverse(items):
        items["/axes/x0"].data = items["/axes/x0"].data[::-1].copy()

    _reseal(table, reverse)
    with pytest.raises(TableError, match=r"axis x0 is not a strictly increasing"):
        LookupTable.load(table)
    report = check_table(table)
    assert any("/axes/x0" in p for p in report["problems"])
    assert not any("checksum" in p for p in report["problems"])  # only the axis is wrong


def test_sealing_is_deterministic_and_loads_fast_enough(sealed, tmp_path):
    import time

    again = tmp_path / "again.h5"
    f = h5py.File(sealed, "r")
    items = read_items(f, sealed, layout=True)
    f.close()
    write_items(again, items)
    assert sha(again) == sha(sealed)  # the same items give the same bytes
    t0 = time.perf_counter()
    for _ in range(5):
        LookupTable.load(sealed)
    assert (time.perf_counter() - t0) / 5 < 0.5


def make_v1(src: Path, dst: Path) -> None:
    """A schema-version-1 file of the same table: no user block, no checksums (as v1 wrote)."""
    f = h5py.File(src, "r")
    items = read_items(f, src, layout=True)
    f.close()
    with h5py.File(dst, "w", libver=("earliest", "v110")) as g:
        for path, item in items.items():
            obj = g if path == "/" else (g.create_group(path) if item.kind == "group" else
                                         g.create_dataset(path, data=item.data,
                                                          chunks=item.layout["chunks"],
                                                          compression=item.layout["compression"]))
            for name, value in item.attrs.items():
                if path == "/" and name == CHECKSUM_ATTR:
                    continue
                obj.attrs.create(name, np.int64(1) if name == "schema_version" else value,
                                 dtype=item.attr_dtypes[name])


def test_seal_migrates_a_version_1_table_without_recomputing_it(sealed, tmp_path, capsys):
    old = tmp_path / "old.h5"
    make_v1(sealed, old)
    with pytest.raises(TableError, match=r"schema version 1, .*castopt lut seal"):
        LookupTable.load(old)
    assert cli_main(["lut", "check", str(old)]) == 1
    capsys.readouterr()
    assert cli_main(["lut", "seal", str(old), "--json"]) == 0
    assert '"action": "sealed"' in capsys.readouterr().out
    spec = load_spec("one_cable", SMALL)
    new, ref = LookupTable.load(old, expect=spec), LookupTable.load(sealed)
    for name in ref.data:
        np.testing.assert_array_equal(new.data[name], ref.data[name], err_msg=name)
    assert new.attrs["created"] == ref.attrs["created"]  # provenance kept
    assert check_table(old)["ok"]
    again = seal_table(old)
    assert again["action"].startswith("none")


def test_seal_refuses_a_table_that_fails_a_check(sealed, tmp_path, capsys):
    old = tmp_path / "old.h5"
    make_v1(sealed, old)
    with h5py.File(old, "r+") as f:
        f["points/done"][5] = 0
    before = sha(old)
    assert cli_main(["lut", "seal", str(old)]) == 2
    assert "1 points not done" in capsys.readouterr().err
    assert sha(old) == before
    edited = tmp_path / "edited.h5"
    shutil.copy(sealed, edited)
    _edit(edited, _add_to("points/tf", 3, 1.0))
    before = sha(edited)
    with pytest.raises(TableError, match="never resealed.*dataset /points/tf"):
        seal_table(edited)
    assert sha(edited) == before


def test_an_unsealed_table_is_refused_with_the_way_to_seal_it():
    from castopt.lut.integrity import verify_items

    problems = verify_items({})
    assert len(problems) == 1 and "never sealed" in problems[0]
    assert "castopt lut seal" in problems[0]
