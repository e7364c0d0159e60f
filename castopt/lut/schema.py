"""The HDF5 layout of a lookup table (schema version 1), documented in ``docs/lut-format.md``.

One file holds one table::

    /                 attributes: filetype, schema_version, adapter, problem, problem_kind,
                      digest, problem_digest, problem_canonical, spec, castopt/casadi/numpy/h5py/
                      python versions, created, command, resumed_by, complete, counts, grid shape
    /axes/<name>      float64 (n_k,)            one per grid axis, in grid order (attr ``order``)
    /points/<field>   (n_points, *shape)        one row per grid point, flat C order over the axes
    /points/done      uint8 (n_points,)         1 once the point's row is written
    /points/status    int8 (n_points,)          index into the root attribute ``status_names``
    /batches/done     uint8 (n_batches,)        1 once the batch's rows are written

Every ``/points`` dataset is chunked along the point axis and gzip-compressed. ``complete`` is 0
from creation until the very last write of a build; a reader refuses a table whose ``complete``
is not 1 (see :mod:`castopt.lut.table`).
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
SCHEMA_VERSION = 1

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
    # format bounded to HDF5 1.10 so that the h5dump of common distributions reads it
    f = h5py.File(path, "w", libver=("earliest", "v110"))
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


def open_file(path: str | Path) -> Any:
    """Open a table read-only; any HDF5-level problem becomes a :class:`TableError`.

    Raises
    ------
    TableError
        Missing file, not HDF5, truncated or damaged, or not a castopt table.
    """
    import h5py

    p = Path(path)
    if not p.is_file():
        raise TableError(f"{p}: no such table file")
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        try:
            is_hdf5 = h5py.is_hdf5(p)
        except OSError:
            is_hdf5 = False
        what = "damaged or truncated HDF5 file" if is_hdf5 or _has_hdf5_magic(p) \
            else "not an HDF5 file"
        raise TableError(f"{p}: {what} ({exc.__class__.__name__}: {exc})") from None
    try:
        filetype = _attr_text(f.attrs.get("filetype"))
    except Exception as exc:  # noqa: BLE001 - any low-level read failure means damage
        f.close()
        raise TableError(f"{p}: damaged HDF5 file, cannot read its attributes ({exc})") from None
    if filetype != FILETYPE:
        f.close()
        raise TableError(f"{p}: not a castopt lookup table (root attribute filetype is "
                         f"{filetype!r}, expected {FILETYPE!r})")
    version = f.attrs.get("schema_version")
    try:
        ok = version is not None and int(version) == SCHEMA_VERSION
    except (TypeError, ValueError):
        ok = False
    if not ok:
        f.close()
        shown = version.item() if isinstance(version, np.generic) else version
        raise TableError(f"{p}: schema version {shown!r}, this castopt reads version "
                         f"{SCHEMA_VERSION}")
    return f


def _has_hdf5_magic(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def _attr_text(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, bytes):
        return value.decode()
    return str(value)


def attr_dict(f: Any) -> dict[str, Any]:
    """Root attributes as plain Python values (text decoded, arrays as lists)."""
    out: dict[str, Any] = {}
    for key, value in f.attrs.items():
        if isinstance(value, bytes):
            value = value.decode()
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        out[key] = value
    return out
