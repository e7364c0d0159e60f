"""Integrity of a complete table: a checksum of every item and a seal over the whole file.

A table is *sealed* in one pass when its build completes (or by ``castopt lut seal`` for a
table of schema version 1):

* **Item checksums** — root attribute ``checksums``, JSON ``{"algorithm": "sha256", "items":
  {key: hex}}`` with one SHA-256 per group, dataset and attribute of the file (the ``checksums``
  attribute itself aside). Keys: ``/points/tf`` (a dataset: dtype, shape and every value),
  ``/axes`` (a group: its existence), ``/points/tf@unit`` (an attribute of an object) and
  ``/@adapter_m`` (a root attribute). A changed value, an added or a missing item is found and
  named.
* **File seal** — the 512-byte HDF5 user block (ignored by HDF5 readers such as ``h5dump``)
  holds ``castopt-lut seal 1`` and the SHA-256 of every byte after it, padded with NUL bytes.
  It covers what no item checksum sees: HDF5 structure (object headers, B-trees, heaps, chunk
  indexes) and unused space, so any change to any byte of the file is found.

:func:`verify` checks both against the bytes the table was parsed from (one read of the file:
a concurrent ``os.replace`` of the table cannot mix two versions).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from castopt.errors import TableError

#: Size of the HDF5 user block holding the file seal.
USERBLOCK_SIZE = 512
SEAL_MAGIC = b"castopt-lut seal 1\n"
#: Root attribute holding the item checksums.
CHECKSUM_ATTR = "checksums"
ALGORITHM = "sha256"


@dataclass
class Item:
    """One group or dataset of a table file, read into memory.

    Attributes
    ----------
    path
        HDF5 path (``"/"``, ``"/axes"``, ``"/points/tf"``).
    kind
        ``"group"`` or ``"dataset"``.
    attrs
        ``{name: value}`` as h5py returns them (text as ``str``, numbers as numpy).
    attr_dtypes
        ``{name: dtype}`` of the stored attributes (read with ``layout``; kept by
        :func:`castopt.lut.schema.write_items`).
    data
        The dataset's values (None for a group).
    layout
        Dataset creation properties (read with ``layout``): ``chunks``, ``compression``,
        ``compression_opts``, ``shuffle``, ``fillvalue``.
    """

    path: str
    kind: str
    attrs: dict[str, Any] = field(default_factory=dict)
    attr_dtypes: dict[str, Any] = field(default_factory=dict)
    data: np.ndarray | None = None
    layout: dict[str, Any] = field(default_factory=dict)


def label(key: str) -> str:
    """A checksum key as words: ``root attribute adapter_m``, ``dataset /points/tf`` …."""
    if "@" in key:
        path, name = key.split("@", 1)
        return f"root attribute {name}" if path == "/" else f"attribute {name} of {path}"
    return f"item {key}"


def _item_label(item: Item) -> str:
    return f"{item.kind} {item.path}" if item.path != "/" else "the root group"


def read_items(f: Any, p: Path, layout: bool = False) -> dict[str, Item]:
    """Every group and dataset of an open file with its attributes and values.

    Parameters
    ----------
    f, p
        The open file and its path (named in messages).
    layout
        Also read each dataset's creation properties (needed to copy the file, not to check it).

    Raises
    ------
    TableError
        An item cannot be read (damaged HDF5 structure or chunk); the message names it.
    """
    import h5py

    items: dict[str, Item] = {}

    def read(path: str, obj: Any) -> None:
        kind = "dataset" if isinstance(obj, h5py.Dataset) else "group"
        item = Item(path, kind)
        what = f"{kind} {path}" if path != "/" else "the root group"
        try:
            attrs = obj.attrs
            for name in attrs:
                what = label(f"{path}@{name}")
                item.attrs[name] = attrs[name]
                if layout:
                    item.attr_dtypes[name] = attrs.get_id(name).dtype
            if kind == "dataset":
                what = f"dataset {path}"
                item.data = obj[()]
                if layout:
                    item.layout = {"chunks": obj.chunks, "compression": obj.compression,
                                   "compression_opts": obj.compression_opts,
                                   "shuffle": obj.shuffle, "fillvalue": obj.fillvalue}
        except Exception as exc:  # noqa: BLE001 - any low-level failure means damage
            raise TableError(f"{p}: damaged table, {what} cannot be read "
                             f"({exc.__class__.__name__}: {exc})") from None
        items[path] = item

    read("/", f)
    try:
        f.visititems(lambda name, obj: read("/" + name, obj))
    except TableError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise TableError(f"{p}: damaged table, its groups cannot be listed "
                         f"({exc.__class__.__name__}: {exc})") from None
    return items


# ---------------------------------------------------------------------- checksums
def _array_bytes(value: Any) -> bytes:
    a = np.asarray(value)
    if a.dtype.kind in "OSU":
        raise TypeError(f"cannot checksum an array of dtype {a.dtype}")
    if a.dtype.byteorder == ">" or (a.dtype.byteorder == "=" and not np.little_endian):
        a = a.astype(a.dtype.newbyteorder("<"))
    a = np.ascontiguousarray(a)
    return a.dtype.str.encode() + b"\0" + repr(a.shape).encode() + b"\0" + a.tobytes()


def _attr_bytes(value: Any) -> bytes:
    if isinstance(value, bytes):
        return b"text\0" + value
    if isinstance(value, str):
        return b"text\0" + value.encode("utf-8", "surrogatepass")
    if isinstance(value, np.ndarray) and value.dtype.kind in "OSU":
        return b"texts\0" + json.dumps([v.decode() if isinstance(v, bytes) else str(v)
                                         for v in value.reshape(-1)]).encode()
    return b"array\0" + _array_bytes(value)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def item_checksums(items: dict[str, Item]) -> dict[str, str]:
    """``{key: sha256 hex}`` of every item and attribute (the ``checksums`` attribute aside)."""
    out: dict[str, str] = {}
    for path, item in items.items():
        if item.kind == "dataset":
            assert item.data is not None
            out[path] = _sha(b"dataset\0" + _array_bytes(item.data))
        else:
            out[path] = _sha(b"group\0")
        for name, value in item.attrs.items():
            if path == "/" and name == CHECKSUM_ATTR:
                continue
            out[f"{path}@{name}"] = _sha(b"attribute\0" + _attr_bytes(value))
    return dict(sorted(out.items()))


def checksum_record(items: dict[str, Item]) -> str:
    """The JSON text of the ``checksums`` root attribute of ``items``."""
    return json.dumps({"algorithm": ALGORITHM, "items": item_checksums(items)},
                      sort_keys=True)


def verify_items(items: dict[str, Item]) -> list[str]:
    """Problems (empty: none) of the item checksums; each names the item.

    A table without a ``checksums`` attribute gives one problem (an unsealed file).
    """
    root = items.get("/")
    raw = root.attrs.get(CHECKSUM_ATTR) if root is not None else None
    if raw is None:
        return ["no item checksums (root attribute checksums is missing): the table was "
                "never sealed (`castopt lut seal FILE` seals a table whose contents you trust)"]
    try:
        record = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
        stored = record["items"]
        ok = record.get("algorithm") == ALGORITHM and isinstance(stored, dict) and all(
            isinstance(k, str) and isinstance(v, str) for k, v in stored.items())
    except (ValueError, KeyError, TypeError, AttributeError):
        ok = False
    if not ok:
        shown = repr(raw) if len(repr(raw)) <= 60 else repr(raw)[:57] + "..."
        return [f"root attribute {CHECKSUM_ATTR} is damaged ({shown}), expected JSON "
                f'{{"algorithm": "{ALGORITHM}", "items": {{…}}}}']
    try:
        current = item_checksums(items)
    except TypeError as exc:
        return [f"an item cannot be checksummed ({exc})"]
    problems: list[str] = []
    for key in sorted(set(stored) | set(current)):
        what = _key_label(key, items)
        if key not in current:
            problems.append(f"{what} is missing: it was recorded when the table was sealed")
        elif key not in stored:
            problems.append(f"{what} was added after the table was sealed (not in its "
                            "checksums)")
        elif stored[key] != current[key]:
            problems.append(f"{what} does not match its checksum (sealed {stored[key][:12]}…, "
                            f"now {current[key][:12]}…): changed or damaged after the table was "
                            "sealed")
    return problems


def _key_label(key: str, items: dict[str, Item]) -> str:
    if "@" in key:
        return label(key)
    item = items.get(key)
    return _item_label(item) if item is not None else f"item {key}"


# ---------------------------------------------------------------------- file seal
def seal_block(payload: bytes) -> bytes:
    """The user block sealing ``payload`` (every byte of the file after the user block)."""
    text = SEAL_MAGIC + f"{ALGORITHM} {_sha(payload)}\n".encode()
    return text.ljust(USERBLOCK_SIZE, b"\0")


def verify_seal(data: bytes) -> str | None:
    """The problem with a file's seal (None: the bytes are exactly those sealed)."""
    if len(data) <= USERBLOCK_SIZE:
        return f"the file is {len(data)} bytes, too short to hold a seal"
    block = data[:USERBLOCK_SIZE]
    if not block.startswith(SEAL_MAGIC):
        return ("the file has no seal in its user block (first 512 bytes): it was written "
                "without one or its first bytes were changed")
    if block != seal_block(data[USERBLOCK_SIZE:]):
        return ("the file's bytes differ from its seal (SHA-256 of the bytes after the 512-byte "
                "user block): the HDF5 structure, unused space or the seal itself changed "
                "after the table was sealed")
    return None


def write_seal(path: str | Path) -> None:
    """Write the seal of a closed file into its user block and fsync it."""
    with open(path, "r+b") as fh:
        fh.seek(USERBLOCK_SIZE)
        payload = fh.read()
        fh.seek(0)
        fh.write(seal_block(payload))
        fh.flush()
        os.fsync(fh.fileno())


def verify(items: dict[str, Item], data: bytes) -> list[str]:
    """Every integrity problem of a parsed table and the bytes it was parsed from.

    Item checksums first (they name what changed), then the seal of the whole file.
    """
    problems = verify_items(items)
    if problems and problems[0].startswith("no item checksums"):
        return problems
    seal = verify_seal(data)
    if seal is not None:
        problems.append(seal)
    return problems
