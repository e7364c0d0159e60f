"""Table problem adapters: what a table of one problem holds and how its points are solved.

An adapter (a :class:`TableAdapter` subclass, registered in :data:`ADAPTERS`) knows

* the grid axes it expects and the per-point fields it stores (fixed shapes per table);
* how to make a :class:`BatchWorker` — built in the worker process, it builds its NLP(s) ONCE
  and then solves batches of grid points, warm-starting each point from the previous successful
  point of the same batch; it returns plain numpy arrays (no CasADi object ever crosses a process
  boundary);
* how a query in the problem's own coordinates maps to the grid and back (e.g. DAVIDE's
  rotation about the vertical axis).

Adapter modules must not import casadi at module level: :class:`~castopt.lut.table.LookupTable`
imports them for the query transforms only.
"""

from __future__ import annotations

import importlib
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from castopt.errors import CastoptError, ParameterError, SolveError
from castopt.lut.schema import STANDARD_FIELDS, STATUS_CODE, Axis, FieldSpec
from castopt.ocp.status import SolveStatus
from castopt.params import Field

if TYPE_CHECKING:  # pragma: no cover
    from castopt.lut.spec import BuildSpec
    from castopt.problems import ProblemFile

#: Adapter name -> "module:class".
ADAPTERS: dict[str, str] = {
    "one_cable": "castopt.lut.problems.one_cable:OneCableTable",
    "planar_steering": "castopt.lut.problems.planar_steering:PlanarSteeringTable",
    "davide": "castopt.lut.problems.davide:DavideTable",
    "planar_online": "castopt.lut.problems.planar_online:PlanarOnlineTable",
}


def adapter_class(name: str) -> type[TableAdapter]:
    """The adapter class registered under ``name``."""
    if name not in ADAPTERS:
        raise ParameterError("table.adapter", f"unknown adapter {name!r}; known: "
                             + ", ".join(ADAPTERS))
    module, attr = ADAPTERS[name].split(":")
    return getattr(importlib.import_module(module), attr)


def make_adapter(spec: BuildSpec) -> TableAdapter:
    """Instantiate the adapter of a spec (validates its options, axes and problem file)."""
    cls = adapter_class(spec.adapter)
    return cls(spec.options, spec.problem_file, spec.axes)


class TableAdapter(ABC):
    """Base class of a table problem adapter.

    Parameters
    ----------
    options
        Raw ``[options]`` of the spec (validated against :attr:`OPTIONS`).
    problem
        The resolved problem file.
    axes
        The spec's grid axes (their names must be :attr:`AXES`, in that order, or one of
        :attr:`ALT_AXES`).
    """

    #: Registered name.
    name: ClassVar[str] = ""
    #: Bumped whenever the adapter's results change for the same inputs (part of the digest).
    version: ClassVar[int] = 1
    #: Problem kind(s) the adapter accepts.
    problem_kinds: ClassVar[tuple[str, ...]] = ()
    #: Expected axis names, in order.
    AXES: ClassVar[tuple[str, ...]] = ()
    #: Other accepted axis layouts.
    ALT_AXES: ClassVar[tuple[tuple[str, ...], ...]] = ()
    #: Adapter options.
    OPTIONS: ClassVar[Mapping[str, Field]] = {}

    def __init__(self, options: Mapping[str, Any], problem: ProblemFile,
                 axes: tuple[Axis, ...]) -> None:
        if self.problem_kinds and problem.kind not in self.problem_kinds:
            raise ParameterError("table.problem", f"adapter {self.name} needs a problem of kind "
                                 f"{' or '.join(self.problem_kinds)}, got {problem.kind!r}")
        unknown = sorted(set(options) - set(self.OPTIONS))
        if unknown:
            raise ParameterError(f"options.{unknown[0]}", f"unknown option of adapter "
                                 f"{self.name}; known: " + ", ".join(self.OPTIONS))
        opts: dict[str, Any] = {}
        for key, spec in self.OPTIONS.items():
            if key in options:
                opts[key] = spec.check(f"options.{key}", options[key])
            elif spec.required:
                raise ParameterError(f"options.{key}", f"missing; expected {spec.range_text()}")
            else:
                opts[key] = spec.default
        self.options = opts
        self.problem = problem
        self.axes = tuple(axes)
        names = tuple(a.name for a in axes)
        allowed = (self.AXES, *self.ALT_AXES)
        if allowed != ((),) and names not in allowed:
            raise ParameterError("grid", f"adapter {self.name} expects the axes "
                                 + " or ".join(str(list(a)) for a in allowed)
                                 + f" (in this order), got {list(names)}")
        self.check_grid()

    # ------------------------------------------------------------------ description
    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the grid axes in order."""
        return tuple(a.name for a in self.axes)

    def check_grid(self) -> None:
        """Reject grid values outside the problem's domain (override; raise ParameterError)."""
        return None

    @abstractmethod
    def own_fields(self) -> tuple[FieldSpec, ...]:
        """The adapter's per-point fields (besides :data:`STANDARD_FIELDS`)."""

    def fields(self) -> tuple[FieldSpec, ...]:
        """Every per-point field of the table, standard ones first."""
        return STANDARD_FIELDS + self.own_fields()

    def attributes(self) -> dict[str, Any]:
        """Extra root attributes (plain values) describing the table's conventions."""
        return {}

    # ------------------------------------------------------------------ solving
    @abstractmethod
    def make_worker(self) -> BatchWorker:
        """A worker for this process (builds its NLPs once)."""

    # ------------------------------------------------------------------ queries
    @classmethod
    def to_grid(cls, query: np.ndarray, attrs: Mapping[str, Any]) -> tuple[np.ndarray, Any]:
        """Map a query in problem coordinates to a grid point (default: identity).

        ``attrs`` are the table's root attributes. Returns the grid point and a context handed
        to :meth:`from_grid`. Must not need casadi (it runs at query time).
        """
        return np.asarray(query, dtype=float), None

    @classmethod
    def from_grid(cls, entry: dict[str, np.ndarray], context: Any,
                  attrs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Map an interpolated entry back to problem coordinates (default: identity)."""
        return entry


class PointResult(dict):
    """One point's result: ``{"status": SolveStatus, field: value, …}`` plus a warm-start state."""

    warm: Any = None


class BatchWorker(ABC):
    """Solves batches of grid points in one process (its NLPs built once, in ``__init__``).

    Subclasses implement :meth:`solve_point`; :meth:`solve_batch` does the warm-start chaining,
    timing, error capture and the packing into arrays.
    """

    def __init__(self, adapter: TableAdapter) -> None:
        self.adapter = adapter
        self.fields = adapter.fields()

    @abstractmethod
    def solve_point(self, point: np.ndarray, warm: Any | None) -> PointResult:
        """Solve one grid point; ``warm`` is the ``.warm`` of an earlier result of the batch.

        Returns a :class:`PointResult` whose ``status`` is a :class:`SolveStatus`, holding any
        of the table's fields (missing ones are stored as their fill value) and, in ``.warm``,
        whatever the next point may warm-start from (plain Python/numpy, stays in this process).
        """

    def solve_batch(self, points: np.ndarray, indices: np.ndarray,
                    warm_start: bool = True) -> dict[str, np.ndarray]:
        """Solve the points of one batch in order, each warm-started from the last success.

        Parameters
        ----------
        points
            ``(k, d)`` grid coordinates.
        indices
            ``(k,)`` flat grid indices (recorded as warm-start sources).
        warm_start
            False: every point starts cold (used by the benchmark).

        Returns
        -------
        dict
            ``{"index": (k,), "status": (k,) int8, field: (k, *shape)}``.
        """
        k = len(points)
        out: dict[str, np.ndarray] = {"index": np.asarray(indices, dtype=np.int64),
                                      "status": np.zeros(k, dtype=np.int8)}
        for spec in self.fields:
            out[spec.name] = np.full((k, *spec.shape), spec.fill, dtype=spec.dtype)
        warm: Any = None
        warm_index = -1
        for r in range(k):
            t0 = time.perf_counter()
            try:
                res = self.solve_point(np.asarray(points[r], dtype=float),
                                       warm if warm_start else None)
            except ParameterError as exc:  # the point lies outside the problem's domain
                res = PointResult(status=SolveStatus.INVALID_PROBLEM, message=str(exc))
            except SolveError as exc:
                res = PointResult(status=SolveStatus(getattr(exc.status, "value",
                                                             SolveStatus.ERROR.value)))
            except (CastoptError, ArithmeticError, RuntimeError, ValueError) as exc:
                res = PointResult(status=SolveStatus.ERROR, message=repr(exc))
            elapsed = time.perf_counter() - t0
            status = res.get("status", SolveStatus.ERROR)
            out["status"][r] = STATUS_CODE[SolveStatus(status).value]
            for spec in self.fields:
                if spec.name in res and spec.name != "status":
                    value = np.asarray(res[spec.name], dtype=spec.dtype)
                    if value.shape != spec.shape:
                        raise ValueError(f"{self.adapter.name}: field {spec.name} has shape "
                                         f"{value.shape}, the table declares {spec.shape}")
                    out[spec.name][r] = value
            out["solve_time"][r] = elapsed
            out["warm_source"][r] = warm_index if (warm_start and warm is not None) else -1
            if SolveStatus(status).success and res.warm is not None:
                warm, warm_index = res.warm, int(indices[r])
        return out


def padded(values: Any, length: int) -> np.ndarray:
    """``values`` as a float array of ``length``, NaN-padded (raise if longer)."""
    v = np.asarray(list(values), dtype=float).reshape(-1)
    if v.size > length:
        raise SolveError(f"{v.size} values do not fit the table's {length} slots",
                         SolveStatus.ERROR)
    out = np.full(length, np.nan)
    out[:v.size] = v
    return out


def finite_or_nan(x: float) -> float:
    """``x`` if finite else NaN."""
    return float(x) if math.isfinite(x) else math.nan
