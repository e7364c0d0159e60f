"""Build specs: which problem, which grid, which options a table is built from (``lut/*.toml``).

A spec file::

    [table]
    adapter = "one_cable"        # table problem adapter (castopt.lut.adapters.ADAPTERS)
    problem = "one_cable"        # problem file under problems/ (or a path)
    batch_size = 16              # grid points per batch (warm starts run within a batch)
    description = "…"

    [grid.x0]                    # one table per axis, in grid order
    start = -2.0
    stop = 2.0
    num = 21                     # or: values = [ … ]
    unit = "m"

    [options]                    # adapter-specific, validated by the adapter
    method = "analytic"

    [problem_overrides]          # optional: values replacing those of the problem file
    "model.u_max" = 2.0

``--set`` keys starting with ``table.``, ``grid.`` or ``options.`` change the spec; any other key
overrides the problem file. The :meth:`BuildSpec.digest` covers the resolved problem definition
(with its solver section), the adapter and its version, the options, the grid and the batch size
— everything that determines the table's contents.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from castopt.errors import ParameterError
from castopt.lut.schema import DEFINITION_VERSION, Axis

if TYPE_CHECKING:  # pragma: no cover
    from castopt.lut.adapters import TableAdapter
    from castopt.problems import ProblemFile

SPEC_DIR = Path(__file__).resolve().parent.parent.parent / "lut"
_SPEC_PREFIXES = ("table.", "grid.", "options.")
#: Most grid points of one table. The shipped tables have at most 3675; every point is solved and
#: stored (up to ~30 kB each for DAVIDE's trajectories), so a million points is already a
#: multi-hour build and a multi-GB file -- a larger grid is a typo, not a table.
MAX_POINTS = 1_000_000


@dataclass(frozen=True)
class BuildSpec:
    """A validated build spec.

    Attributes
    ----------
    name
        Spec name (file stem).
    adapter
        Table problem adapter name.
    problem
        Problem file name or path.
    batch_size
        Grid points per batch.
    axes
        Grid axes in order.
    options
        Adapter options (validated, defaults filled in).
    problem_overrides
        ``{key: value}`` applied to the problem file.
    description, source
        Free text, and where the spec came from.
    """

    name: str
    adapter: str
    problem: str
    batch_size: int
    axes: tuple[Axis, ...]
    options: dict[str, Any] = field(default_factory=dict)
    problem_overrides: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    source: str = "<dict>"

    # ------------------------------------------------------------------ derived
    @cached_property
    def problem_file(self) -> ProblemFile:
        """The resolved problem file (overrides applied)."""
        from castopt.problems import load_problem_file

        return load_problem_file(self.problem, self.problem_overrides or None)

    @cached_property
    def table_adapter(self) -> TableAdapter:
        """The adapter instance for this spec."""
        from castopt.lut.adapters import make_adapter

        return make_adapter(self)

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Number of values per axis."""
        return tuple(len(a.values) for a in self.axes)

    @property
    def n_points(self) -> int:
        """Number of grid points."""
        return int(np.prod(self.grid_shape))

    def canonical(self) -> str:
        """Canonical JSON of everything that determines the table's contents."""
        ad = self.table_adapter
        return canonical_from_parts(self.adapter, ad.version, self.problem_file.canonical(),
                                    ad.options, self.batch_size,
                                    [(a.name, a.values) for a in self.axes])

    def digest(self) -> str:
        """SHA-256 (hex) of :meth:`canonical`."""
        return hashlib.sha256(self.canonical().encode()).hexdigest()

    # ------------------------------------------------------------------ plain data
    def to_json(self) -> str:
        """The spec as JSON text (what is shipped to workers and stored in the table)."""
        return json.dumps({
            "name": self.name, "adapter": self.adapter, "problem": self.problem,
            "batch_size": self.batch_size,
            "axes": [{"name": a.name, "values": list(a.values), "unit": a.unit, "doc": a.doc}
                     for a in self.axes],
            "options": self.options, "problem_overrides": self.problem_overrides,
            "description": self.description, "source": self.source,
        }, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> BuildSpec:
        """Inverse of :meth:`to_json`."""
        d = json.loads(text)
        axes = tuple(Axis(a["name"], tuple(a["values"]), a.get("unit", ""), a.get("doc", ""))
                     for a in d["axes"])
        return cls(d["name"], d["adapter"], d["problem"], int(d["batch_size"]), axes,
                   dict(d["options"]), dict(d["problem_overrides"]), d.get("description", ""),
                   d.get("source", "<json>"))


def canonical_from_parts(adapter: str, adapter_version: int, problem_canonical: str,
                         options: dict[str, Any], batch_size: int,
                         axes: list[tuple[str, Any]]) -> str:
    """The canonical text a table digest is computed from (also used by ``lut check``).

    Its key ``schema_version`` is the version of this definition
    (:data:`castopt.lut.schema.DEFINITION_VERSION`), not of the file layout.
    """
    return json.dumps({
        "schema_version": DEFINITION_VERSION,
        "adapter": adapter,
        "adapter_version": int(adapter_version),
        "problem": json.loads(problem_canonical),
        "options": options,
        "batch_size": int(batch_size),
        "axes": [{"name": n, "values": [float(v) for v in vals]} for n, vals in axes],
    }, sort_keys=True)


def _axis(name: str, raw: Any, source: str) -> Axis:
    where = f"grid.{name}"
    if not isinstance(raw, dict):
        raise ParameterError(where, f"expected a table with start/stop/num or values in {source}")
    unknown = sorted(set(raw) - {"start", "stop", "num", "values", "unit", "doc"})
    if unknown:
        raise ParameterError(f"{where}.{unknown[0]}", "unknown key; known: start, stop, num, "
                             "values, unit, doc")
    if "values" in raw:
        if any(k in raw for k in ("start", "stop", "num")):
            raise ParameterError(where, "give either values or start/stop/num, not both")
        if not isinstance(raw["values"], list) or not all(_is_number(v) for v in raw["values"]):
            raise ParameterError(f"{where}.values", f"expected a list of numbers in {source}, "
                                 f"got {raw['values']!r}{_quoted_hint(raw['values'])}")
        values = np.asarray([float(v) for v in raw["values"]], dtype=float)
    else:
        missing = [k for k in ("start", "stop", "num") if k not in raw]
        if missing:
            raise ParameterError(f"{where}.{missing[0]}", "missing; an axis needs start, stop "
                                 "and num (or values)")
        for key in ("start", "stop"):
            if not _is_number(raw[key]):
                raise ParameterError(f"{where}.{key}", f"expected a number in {source}, got "
                                     f"{raw[key]!r}{_quoted_hint(raw[key])}")
        start, stop = float(raw["start"]), float(raw["stop"])
        for key, value in (("start", start), ("stop", stop)):
            if not math.isfinite(value):
                raise ParameterError(f"{where}.{key}", f"expected a finite number in {source}, "
                                     f"got {value}")
        num = _int(f"{where}.num", raw["num"], 1, 100000)
        if num < 1 or num > 100000:
            raise ParameterError(f"{where}.num", f"{num} is out of range, expected [1, 100000]")
        if num > 1 and not stop > start:
            raise ParameterError(f"{where}.stop", f"must be > start ({start}), got {stop}")
        values = np.linspace(start, stop, num)
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ParameterError(f"{where}.values", "expected a non-empty list of finite numbers")
    if values.size > 1 and not np.all(np.diff(values) > 0):
        raise ParameterError(f"{where}.values", "must be strictly increasing")
    return Axis(name, tuple(float(v) for v in values), str(raw.get("unit", "")),
                str(raw.get("doc", "")))


def _set_path(raw: dict[str, Any], key: str, value: str) -> None:
    parts = key.split(".")
    node = raw
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ParameterError(key, "cannot set a key inside a value")
    leaf = parts[-1]
    old = node.get(leaf)
    if isinstance(old, list) or (isinstance(value, str) and value.startswith("[")):
        try:
            node[leaf] = [float(v) for v in value.strip("[]").split(",") if v.strip()]
        except ValueError:
            raise ParameterError(key, f"expected a list of numbers like [0, 0.5, 1], got "
                                 f"{value!r}") from None
        return
    node[leaf] = _parse_scalar(value)


def _is_number(value: Any) -> bool:
    """A TOML number (int or float; text and booleans are not numbers)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def _quoted_hint(value: Any) -> str:
    """`` (write it without quotes)`` when ``value`` is text (or a list holding text)."""
    items = value if isinstance(value, list) else [value]
    return " (write it without quotes)" if any(isinstance(v, str) for v in items) else ""


def _int(key: str, value: Any, lower: int, upper: int) -> int:
    """``value`` as an integer in [lower, upper]; a non-integral number or text is an error."""
    expected = f"expected an integer in [{lower}, {upper}]"
    if isinstance(value, bool | str):
        raise ParameterError(key, f"{expected}, got {value!r}{_quoted_hint(value)}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(key, f"{expected}, got {value!r}") from None
    if not number.is_integer():
        raise ParameterError(key, f"{expected}, got {value!r} (not an integer)")
    if not lower <= number <= upper:
        raise ParameterError(key, f"{value!r} is out of range, {expected}")
    return int(number)


_SECTIONS = ("table", "grid", "options", "problem_overrides")


def _check_sections(raw: dict[str, Any], source: str) -> None:
    for key in _SECTIONS:
        if key in raw and not isinstance(raw[key], dict):
            raise ParameterError(key, f"expected a table ([{key}]) in {source}, got "
                                 f"{raw[key]!r}")


def _parse_scalar(value: str) -> Any:
    if not isinstance(value, str):
        return value
    low = value.lower()
    if low in ("true", "false"):
        return low == "true"
    for typ in (int, float):
        try:
            return typ(value)
        except ValueError:
            pass
    return value


def parse_spec(raw: dict[str, Any], name: str, source: str,
               overrides: dict[str, str] | None = None) -> BuildSpec:
    """Validate a parsed spec mapping, applying ``--set`` overrides.

    Raises
    ------
    ParameterError
        Unknown section or key, missing adapter/problem, bad grid, bad option.
    """
    import copy

    raw = copy.deepcopy(raw)
    if not isinstance(raw, dict):
        raise ParameterError(source, "expected a TOML table of sections")
    _check_sections(raw, source)
    problem_over = dict(raw.get("problem_overrides", {}))
    file_over = dict(problem_over)  # typed TOML values; the --set ones below are text
    for key, value in (overrides or {}).items():
        if key.startswith(_SPEC_PREFIXES):
            _set_path(raw, key, value)
        else:
            problem_over[key] = value
    unknown = sorted(set(raw) - {"table", "grid", "options", "problem_overrides"})
    if unknown:
        raise ParameterError(unknown[0], f"unknown section in {source}; expected table, grid, "
                             "options, problem_overrides")
    _check_sections(raw, source)
    table = raw.get("table", {})
    bad = sorted(set(table) - {"adapter", "problem", "batch_size", "description"})
    if bad:
        raise ParameterError(f"table.{bad[0]}", "unknown key; known: adapter, problem, "
                             "batch_size, description")
    for key in ("adapter", "problem"):
        if not isinstance(table.get(key), str):
            raise ParameterError(f"table.{key}", f"missing in {source} (a name)")
    batch_size = _int("table.batch_size", table.get("batch_size", 16), 1, 100000)
    grid = raw.get("grid", {})
    if not grid:
        raise ParameterError("grid", f"missing in {source}: at least one axis [grid.NAME]")
    axes = tuple(_axis(k, v, source) for k, v in grid.items())
    n_points = int(np.prod([len(a.values) for a in axes]))
    if n_points > MAX_POINTS:
        raise ParameterError("grid", f"{n_points} grid points in {source}; at most {MAX_POINTS} "
                             "(" + " x ".join(str(len(a.values)) for a in axes) + ")")
    _check_typed_values(table, raw.get("options", {}), file_over, source)
    spec = BuildSpec(name, table["adapter"], table["problem"], batch_size, axes,
                     dict(raw.get("options", {})), problem_over,
                     str(table.get("description", "")), source)
    # validate eagerly: adapter options, axes and the problem file
    ad = spec.table_adapter
    return BuildSpec(spec.name, spec.adapter, spec.problem, spec.batch_size, spec.axes,
                     dict(ad.options), spec.problem_overrides, spec.description, spec.source)


def _check_typed_values(table: dict[str, Any], options: dict[str, Any],
                        file_overrides: dict[str, Any], source: str) -> None:
    """Refuse text where the adapter's option or the problem field expects a number or a list.

    ``--set`` values reach here already converted (``options.*``) or are checked as text by the
    problem file (``problem_overrides``); what remains as text came from the spec file quoted.
    """
    from castopt.lut.adapters import adapter_class
    from castopt.problems import load_problem_file

    fields = adapter_class(table["adapter"]).OPTIONS
    for key, value in options.items():
        if key in fields:
            fields[key].check_typed(f"options.{key}", value, source)
    if file_overrides:
        load_problem_file(table["problem"]).with_overrides(
            file_overrides, typed=True, source=f"{source} [problem_overrides]")


def spec_path(name_or_path: str | Path) -> Path:
    """Resolve a spec name (``"one_cable"``, under ``lut/``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.is_dir():
        inside = sorted(p.name for p in path.glob("*.toml"))
        hint = f" (its build specs: {', '.join(inside)})" if inside else ""
        raise ParameterError("SPEC", f"{path} is a directory, not a build spec file; give a "
                             f"TOML file or a name under lut/{hint}")
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ParameterError("SPEC", f"no such build spec: {path}")
        return path
    candidate = SPEC_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        known = sorted(p.stem for p in SPEC_DIR.glob("*.toml"))
        raise ParameterError("SPEC", f"unknown build spec {name_or_path!r}; known: {known}")
    return candidate


def load_spec(name_or_path: str | Path, overrides: dict[str, str] | None = None) -> BuildSpec:
    """Read and validate a build spec file (``--set`` overrides applied)."""
    from castopt.problems import read_toml

    path = spec_path(name_or_path)
    raw = read_toml(path)
    return parse_spec(raw, path.stem, str(path), overrides)
