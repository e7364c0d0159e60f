"""The HDF5 layout of a lookup table (schema version 2), documented in ``docs/lut-format.md``.

One file holds one table::

    (user block)      512 bytes: the file seal of a complete table (castopt.lut.integrity)
    /                 attributes: filetype, schema_version, adapter, problem, problem_kind,
                      digest, problem_digest, problem_canonical, spec, castopt/casadi/numpy/h5py/
                      python versions, created, command, resumed_by, complete, counts, grid shape,
                      checksums (complete tables)
    /axes/<name>      float64 (n_k,)            one per grid axis, in grid order (attr ``order``)
    /points/<field>   (n_points, *shape)        one row per grid point, flat C order over the axes
    /points/done      uint8 (n_points,)         1 once the point's row is written
    /points/status    int8 (n_points,)          index into the root attribute ``status_names``
    /batches/done     uint8 (n_batches,)        1 once the batch's rows are written

Every ``/points`` dataset is chunked along the point axis and gzip-compressed. ``complete`` is 0
from creation until the very last write of a build; a reader refuses a table whose ``complete``
is not 1 (see :mod:`castopt.lut.table`). A complete table is written in one pass by
:func:`write_items` and sealed (item checksums and a seal over the whole file,
:mod:`castopt.lut.integrity`); a reader refuses a complete table whose seal or checksums do not
match. Version 1 (no user block, no checksums) is migrated by ``castopt lut seal``.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from castopt.errors import TableError
from castopt.ocp.status import SolveStatus

FILETYPE = "castopt-lut"
#: Version of the file layout (2: user-block seal and item checksums).
SCHEMA_VERSION = 2
#: Layouts ``castopt lut seal`` migrates (every check of their version passes first).
LEGACY_VERSIONS = (1,)
#: Version of the canonical build definition a table digest is computed from
#: (:func:`castopt.lut.spec.canonical_from_parts`). Independent of the file layout: a new
#: layout does not change what a table holds, so it keeps every digest.
DEFINITION_VERSION = 1
#: HDF5 format bounds: 1.10 objects (checksummed metadata, fixed-array chunk indexes), which
#: the ``h5dump`` of HDF5 1.10 and later reads.
LIBVER = ("v110", "v110")

#: Status code -> name; code ``i`` stored in ``/points/status`` means ``STATUS_NAMES[i]``.
STATUS_NAMES: tuple[str, ...] = tuple(s.value for s in SolveStatus)
STATUS_CODE: dict[str, int] = {name: i for i, name in enumerate(STATUS_NAMES)}
SUCCESS_CODE = STATUS_CODE[SolveStatus.SUCCESS.value]
NOT_SOLVED_CODE = STATUS_CODE[SolveStatus.NOT_SOLVED.value]

#: Fields whose values legitimately differ between two builds of the same table.
TIMING_FIELDS = ("solve_time",)

#: Root attributes every table carries.
REQUIRED_ATTRS = (
    "filetype", "schema_version", "adapter", "problem", "problem_kind", "digest",
    "problem_digest", "problem_canonical", "spec", "castopt_version", "casadi_version",
    "numpy_version", "h5py_version", "python_version", "created", "command", "resumed_by",
    "complete", "n_points", "n_done", "n_failed", "batch_size", "n_batches", "grid_shape",
    "status_names",
)


@dataclass(frozen=True)
class Axis:
    """One grid axis.

    Attributes
    ----------
    name
        Axis name (``"x0"``, ``"distance"``, …).
    values
        Strictly increasing grid values.
    unit, doc
        Unit and one sentence.
    """

    name: str
    values: tuple[float, ...]
    unit: str = ""
    doc: str = ""

    def array(self) -> np.ndarray:
        """The values as a float array."""
        return np.asarray(self.values, dtype=float)


@dataclass(frozen=True)
class FieldSpec:
    """One per-point dataset.

    Attributes
    ----------
    name
        Dataset name under ``/points``.
    shape
        Shape of one point's value (``()`` for a scalar).
    dtype
        numpy dtype string (``"f8"``, ``"i4"``, ``"i1"``).
    unit, doc
        Unit and one sentence.
    interpolate
        Whether :class:`~castopt.lut.table.LookupTable` queries interpolate this field.
    """

    name: str
    shape: tuple[int, ...] = ()
    dtype: str = "f8"
    unit: str = ""
    doc: str = ""
    interpolate: bool = True

    @property
    def fill(self) -> Any:
        """Value of a not-yet-solved point (NaN for floats, -1 for integers)."""
        return np.nan if np.dtype(self.dtype).kind == "f" else -1

    @property
    def size(self) -> int:
        """Number of scalars per point."""
        return int(np.prod(self.shape)) if self.shape else 1


#: Fields every table has (an adapter adds its own after these).
STANDARD_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("tf", (), "f8", "s", "final time of the solution"),
    FieldSpec("iterations", (), "i4", "", "IPOPT iterations spent on the point (all NLP solves)",
              interpolate=False),
    FieldSpec("solve_time", (), "f8", "s", "wall-clock seconds spent on the point",
              interpolate=False),
    FieldSpec("warm_source", (), "i8", "",
              "flat index of the point whose solution warm-started this one (-1: cold)",
              interpolate=False),
)


def versions() -> dict[str, str]:
    """Versions of castopt and of the libraries a table depends on."""
    import casadi
    import h5py

    import castopt

    return {
        "castopt_version": castopt.__version__,
        "casadi_version": casadi.__version__,
        "numpy_version": np.__version__,
        "h5py_version": h5py.__version__,
        "python_version": platform.python_version(),
    }


def create(
    path: str | Path,
    *,
    axes: Sequence[Axis],
    fields: Sequence[FieldSpec],
    attrs: Mapping[str, Any],
    batch_size: int,
    n_batches: int,
) -> Any:
    """Create a new, empty (``complete = 0``) table file and return the open ``h5py.File``.

    Parameters
    ----------
    path
        Where to write (an existing file is replaced).
    axes, fields
        Grid axes and per-point fields (standard fields included by the caller).
    attrs
        Root attributes (``filetype``, ``schema_version``, counts and ``complete`` are set here).
    batch_size, n_batches
        How the build splits the grid (recorded; chunks follow the batch size).
    """
    import h5py

    shape = tuple(len(a.values) for a in axes)
    n_points = int(np.prod(shape))
    f = h5py.File(path, "w", libver=LIBVER)
    root = f.attrs
    root["filetype"] = FILETYPE
    root["schema_version"] = SCHEMA_VERSION
    for key, value in attrs.items():
        root[key] = value
    root["complete"] = np.int8(0)
    root["n_points"] = n_points
    root["n_done"] = 0
    root["n_failed"] = 0
    root["batch_size"] = int(batch_size)
    root["n_batches"] = int(n_batches)
    root["grid_shape"] = np.asarray(shape, dtype=np.int64)
    root["status_names"] = json.dumps(STATUS_NAMES)
    g_axes = f.create_group("axes")
    g_axes.attrs["order"] = json.dumps([a.name for a in axes])
    for a in axes:
        ds = g_axes.create_dataset(a.name, data=a.array())
        ds.attrs["unit"] = a.unit
        ds.attrs["doc"] = a.doc
    pts = f.create_group("points")
    rows = max(1, min(int(batch_size), n_points))
    for spec in fields:
        ds = pts.create_dataset(
            spec.name, shape=(n_points, *spec.shape), dtype=spec.dtype,
            chunks=(rows, *spec.shape), compression="gzip", compression_opts=4, shuffle=True,
            fillvalue=spec.fill,
        )
        ds.attrs["unit"] = spec.unit
        ds.attrs["doc"] = spec.doc
        ds.attrs["interpolate"] = np.int8(spec.interpolate)
    pts.create_dataset("status", shape=(n_points,), dtype="i1", chunks=(rows,),
                       compression="gzip", fillvalue=NOT_SOLVED_CODE)
    pts["status"].attrs["doc"] = "solve status: index into the root attribute status_names"
    pts.create_dataset("done", shape=(n_points,), dtype="u1", chunks=(rows,),
                       compression="gzip", fillvalue=0)
    pts["done"].attrs["doc"] = "1 once the point's row is written"
    pts.attrs["fields"] = json.dumps([s.name for s in fields])
    b = f.create_group("batches")
    b.create_dataset("done", shape=(n_batches,), dtype="u1", fillvalue=0)
    f.flush()
    return f


def read_bytes(path: str | Path) -> bytes:
    """Every byte of a table file (one read: the integrity check and the parser see the same).

    Raises
    ------
    TableError
        Missing or unreadable file.
    """
    p = Path(path)
    if p.is_dir():
        raise TableError(f"{p}: is a folder, expected a table file (.h5)")
    if not p.is_file():
        raise TableError(f"{p}: no such table file")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise TableError(f"{p}: cannot read it ({exc.strerror or exc})") from None


def open_file(path: str | Path, data: bytes | None = None,
              versions: tuple[int, ...] = (SCHEMA_VERSION,)) -> Any:
    """Open a table read-only; any HDF5-level problem becomes a :class:`TableError`.

    Parameters
    ----------
    path
        The table (named in messages; read unless ``data`` is given).
    data
        The file's bytes, already read (:func:`read_bytes`): the file is parsed from them.
    versions
        Schema versions accepted (default: this castopt's).

    Raises
    ------
    TableError
        Missing file, not HDF5, truncated or damaged, not a castopt table, another schema
        version (version 1: the message says how to migrate it).
    """
    import io

    import h5py

    p = Path(path)
    if data is None:
        data = read_bytes(p)
    try:
        f = h5py.File(io.BytesIO(data), "r")
    except Exception as exc:  # noqa: BLE001 - any failure to open means damage
        what = "damaged or truncated HDF5 file" if has_hdf5_magic(data) else "not an HDF5 file"
        raise TableError(f"{p}: {what} ({exc.__class__.__name__}: {exc})") from None
    try:
        filetype = _attr_text(f.attrs.get("filetype"))
        version = f.attrs.get("schema_version")
    except Exception as exc:  # noqa: BLE001 - any low-level read failure means damage
        f.close()
        raise TableError(f"{p}: damaged HDF5 file, cannot read its attributes ({exc})") from None
    if filetype != FILETYPE:
        f.close()
        raise TableError(f"{p}: not a castopt lookup table (root attribute filetype is "
                         f"{filetype!r}, expected {FILETYPE!r})")
    try:
        number = int(version) if version is not None else None
    except (TypeError, ValueError):
        number = None
    if number is None or number not in versions:
        f.close()
        shown = version.item() if isinstance(version, np.generic) else version
        hint = ""
        if number in LEGACY_VERSIONS:
            hint = (f" (version {number} tables carry no checksums: `castopt lut seal {p}` "
                    "migrates a complete one that passes every check, or rebuild it with the "
                    "command in its root attribute command)")
        raise TableError(f"{p}: schema version {shown!r}, this castopt reads version "
                         f"{SCHEMA_VERSION}{hint}")
    return f


def schema_version(f: Any) -> int:
    """The schema version of a file opened by :func:`open_file`."""
    return int(f.attrs["schema_version"])


def write_items(path: str | Path, items: dict[str, Any]) -> None:
    """Write a complete table in one pass from :func:`castopt.lut.integrity.read_items` items,
    then seal it: item checksums (root attribute ``checksums``) and the user-block file seal.

    Every group, dataset (with its chunking, compression and fill value) and attribute (with its
    stored type) is copied; the root attribute ``schema_version`` is set to this castopt's. The
    checksums are computed from the written file read back, so they are what a reader sees.
    """
    import h5py

    from castopt.lut.integrity import (
        CHECKSUM_ATTR,
        USERBLOCK_SIZE,
        checksum_record,
        read_items,
        write_seal,
    )

    p = Path(path)
    with h5py.File(p, "w", libver=LIBVER, userblock_size=USERBLOCK_SIZE) as f:
        for item_path, item in items.items():
            if item_path == "/":
                obj = f
            elif item.kind == "group":
                obj = f.create_group(item_path)
            else:
                lay = item.layout
                chunked = lay.get("chunks") is not None
                obj = f.create_dataset(
                    item_path, data=item.data, chunks=lay.get("chunks"),
                    compression=lay.get("compression") if chunked else None,
                    compression_opts=lay.get("compression_opts") if chunked else None,
                    shuffle=bool(lay.get("shuffle")) if chunked else False,
                    fillvalue=lay.get("fillvalue"))
            for name, value in item.attrs.items():
                if item_path == "/" and name == CHECKSUM_ATTR:
                    continue
                if item_path == "/" and name == "schema_version":
                    value = np.int64(SCHEMA_VERSION)
                obj.attrs.create(name, value, dtype=item.attr_dtypes.get(name))
    with h5py.File(p, "r+") as f:
        f.attrs[CHECKSUM_ATTR] = checksum_record(read_items(f, p))
    write_seal(p)


def has_hdf5_magic(data: bytes) -> bool:
    """True when an HDF5 signature is at offset 0 or at a user-block boundary (512, 1024 …)."""
    sig = b"\x89HDF\r\n\x1a\n"
    offset = 0
    while offset + 8 <= len(data):
        if data[offset:offset + 8] == sig:
            return True
        offset = 512 if offset == 0 else 2 * offset
    return False


def _attr_text(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, bytes):
        return value.decode()
    return str(value)


def attr_dict(f: Any) -> dict[str, Any]:
    """Root attributes as plain Python values (text decoded, arrays as lists)."""
    return plain_values(f.attrs.items())


def plain_values(items: Any, errors: str = "strict") -> dict[str, Any]:
    """``(key, value)`` pairs of HDF5 attributes as plain Python values: text decoded (with
    ``errors``, as for ``bytes.decode``), arrays as lists, numpy scalars as Python numbers."""
    out: dict[str, Any] = {}
    for key, value in items:
        if isinstance(value, bytes):
            value = value.decode(errors=errors)
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        out[key] = value
    return out
