"""Typed, range-checked parameters for problem files, the CLI and the API.

A problem kind declares a :class:`Schema`: its sections and fields, each with a type, a unit, an
allowed range and (optionally) a default.  :meth:`Schema.validate` turns a raw mapping (from a TOML
file, with ``--set`` overrides applied) into plain Python values or raises
:class:`~castopt.errors.ParameterError` naming the field and the expected range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from castopt.errors import ParameterError

_REQUIRED = object()


@dataclass(frozen=True)
class Field:
    """One parameter.

    Parameters
    ----------
    kind
        ``"float"``, ``"int"``, ``"bool"``, ``"str"`` or ``"vector"`` (a list of floats).
    default
        Default value; a field without a default is required.
    lower, upper
        Allowed range (floats, ints and every element of a vector).
    lower_open, upper_open
        Whether the bound itself is excluded (``lower_open=True`` makes ``x > lower``).
    length
        Required length of a vector (``None``: any non-empty length).
    choices
        Allowed values of a ``"str"`` field.
    unit, doc
        Documentation: the unit (SI) and a sentence.
    """

    kind: str = "float"
    default: Any = _REQUIRED
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = False
    upper_open: bool = False
    length: int | None = None
    choices: tuple[str, ...] | None = None
    unit: str = ""
    doc: str = ""

    @property
    def required(self) -> bool:
        """True when the field has no default."""
        return self.default is _REQUIRED

    def range_text(self) -> str:
        """Human-readable allowed range, e.g. ``"(0, inf)"`` or ``"one of a, b"``."""
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "true or false"
        lo = "-inf" if self.lower is None else repr(self.lower)
        hi = "inf" if self.upper is None else repr(self.upper)
        left = "(" if (self.lower is None or self.lower_open) else "["
        right = ")" if (self.upper is None or self.upper_open) else "]"
        return f"{left}{lo}, {hi}{right}"

    def type_text(self) -> str:
        """What the field holds, for messages: ``"a number"``, ``"an integer"``, …"""
        if self.kind == "vector":
            count = "numbers" if self.length is None else f"{self.length} numbers"
            return f"a list of {count}"
        return {"float": "a number", "int": "an integer", "bool": "true or false",
                "str": "a string"}.get(self.kind, self.kind)

    def check(self, name: str, value: Any) -> Any:
        """Convert and range-check ``value``; raise :class:`ParameterError` naming ``name``.

        Text (a ``--set`` value) is converted to the field's kind; :meth:`check_typed` is the
        check for values read from a typed format such as TOML, where text is only a string.
        """
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
                return value.lower() in ("true", "1")
            raise ParameterError(name, f"expected true or false, got {value!r}")
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParameterError(name, f"expected a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ParameterError(name, f"got {value!r}, expected {self.range_text()}")
            return value
        if self.kind == "vector":
            if isinstance(value, str):
                value = [v for v in value.replace("[", "").replace("]", "").split(",") if v.strip()]
            if not isinstance(value, Sequence) or len(value) == 0:
                raise ParameterError(name, f"expected a non-empty list of numbers, got {value!r}")
            if self.length is not None and len(value) != self.length:
                raise ParameterError(
                    name, f"expected {self.length} numbers, got {len(value)}: {value!r}"
                )
            return [self._number(f"{name}[{i}]", v, float) for i, v in enumerate(value)]
        if self.kind == "int":
            return self._number(name, value, int)
        if self.kind == "float":
            return self._number(name, value, float)
        raise ParameterError(name, f"unknown field kind {self.kind!r}")  # pragma: no cover

    def check_typed(self, name: str, value: Any, source: str = "") -> Any:
        """:meth:`check` for a value of a typed file (TOML): a string is refused unless the field
        is a ``"str"`` one (``u_max = "2.0"`` is a quoted number, not a number)."""
        if isinstance(value, str) and self.kind != "str":
            where = f" in {source}" if source else ""
            raise ParameterError(name, f"expected {self.type_text()}{where}, got the string "
                                 f"{value!r} (write it without quotes)")
        if self.kind == "vector" and isinstance(value, Sequence) and not isinstance(value, str):
            for i, v in enumerate(value):
                if isinstance(v, str):
                    where = f" in {source}" if source else ""
                    raise ParameterError(f"{name}[{i}]", f"expected a number{where}, got the "
                                         f"string {v!r} (write it without quotes)")
        return self.check(name, value)

    def _number(self, name: str, value: Any, typ: type) -> Any:
        if isinstance(value, bool):
            raise ParameterError(name, f"expected a number in {self.range_text()}, got {value!r}")
        try:
            number = typ(value)
            if typ is int and isinstance(value, float) and not value.is_integer():
                raise ValueError
        except (TypeError, ValueError):
            raise ParameterError(
                name, f"expected {'an integer' if typ is int else 'a number'} in "
                f"{self.range_text()}, got {value!r}"
            ) from None
        if typ is float and not math.isfinite(number):
            raise ParameterError(name, f"expected a finite number in {self.range_text()}, got "
                                 f"{value!r}")
        bad_lo = self.lower is not None and (
            number <= self.lower if self.lower_open else number < self.lower
        )
        bad_hi = self.upper is not None and (
            number >= self.upper if self.upper_open else number > self.upper
        )
        if bad_lo or bad_hi:
            raise ParameterError(name, f"{number!r} is out of range, expected {self.range_text()}")
        return number


@dataclass(frozen=True)
class Schema:
    """The sections and fields of one problem kind.

    Parameters
    ----------
    kind
        Problem kind (``problem.kind`` in the file).
    sections
        ``{section: {field: Field}}``. Every section is optional in the file when all its fields
        have defaults.
    """

    kind: str
    sections: Mapping[str, Mapping[str, Field]] = field(default_factory=dict)

    def validate(self, raw: Mapping[str, Any], source: str = "<dict>",
                 typed: bool = False) -> dict[str, dict[str, Any]]:
        """Validate a raw ``{section: {field: value}}`` mapping.

        Unknown sections or keys, missing required fields, wrong types, non-finite numbers and
        out-of-range values raise :class:`ParameterError` with the dotted field name.

        Parameters
        ----------
        raw
            The mapping.
        source
            Where it came from, for the messages.
        typed
            The values come from a typed format (a TOML file): text is accepted only by string
            fields (:meth:`Field.check_typed`). Otherwise text is converted (``--set`` values).

        Returns
        -------
        dict
            ``{section: {field: value}}`` with defaults filled in.
        """
        out: dict[str, dict[str, Any]] = {}
        for section in raw:
            if section == "problem":
                continue
            if section not in self.sections:
                raise ParameterError(
                    section,
                    f"unknown section in {source}; expected one of "
                    + ", ".join(["problem", *self.sections]),
                )
            if not isinstance(raw[section], Mapping):
                raise ParameterError(section, f"expected a table of parameters in {source}")
        for section, fields in self.sections.items():
            given = dict(raw.get(section, {}))
            unknown = sorted(set(given) - set(fields))
            if unknown:
                raise ParameterError(
                    f"{section}.{unknown[0]}",
                    f"unknown key in {source}; known keys: " + ", ".join(fields),
                )
            values: dict[str, Any] = {}
            for name, spec in fields.items():
                dotted = f"{section}.{name}"
                if name in given:
                    values[name] = (spec.check_typed(dotted, given[name], source) if typed
                                    else spec.check(dotted, given[name]))
                elif spec.required:
                    raise ParameterError(
                        dotted, f"missing in {source}; expected {spec.range_text()} {spec.unit}"
                    )
                else:
                    values[name] = spec.default
            out[section] = values
        return out

    def resolve_key(self, key: str) -> tuple[str, str]:
        """Map a ``--set`` key (``section.field`` or an unambiguous bare ``field``) to a pair."""
        if "." in key:
            section, name = key.split(".", 1)
            if section not in self.sections or name not in self.sections[section]:
                raise ParameterError(key, "unknown parameter; known: " + ", ".join(self.keys()))
            return section, name
        hits = [(s, key) for s, fields in self.sections.items() if key in fields]
        if not hits:
            raise ParameterError(key, "unknown parameter; known: " + ", ".join(self.keys()))
        if len(hits) > 1:
            raise ParameterError(
                key, "ambiguous; write one of " + ", ".join(f"{s}.{n}" for s, n in hits)
            )
        return hits[0]

    def keys(self) -> list[str]:
        """All dotted parameter names."""
        return [f"{s}.{n}" for s, fields in self.sections.items() for n in fields]


def parse_overrides(items: Sequence[str] | None) -> dict[str, str]:
    """Parse ``["KEY=VALUE", ...]`` (the CLI's ``--set``) into a dict of strings."""
    out: dict[str, str] = {}
    for item in items or ():
        if "=" not in item:
            raise ParameterError("--set", f"expected KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ParameterError("--set", f"empty key in {item!r}")
        out[key] = value.strip()
    return out


def finite_vector(value: Any, size: int, field: str, what: str = "") -> np.ndarray:
    """``value`` as a flat float array of ``size`` finite numbers, else :class:`ParameterError`.

    Parameters
    ----------
    value
        Anything ``numpy.asarray`` turns into numbers.
    size
        Expected number of entries.
    field
        Name of the input in the error message.
    what
        What the entries are, for the message (e.g. ``"x, y"``).
    """
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        a = None
    label = f" ({what})" if what else ""
    if a is None or a.shape != (size,):
        raise ParameterError(field, f"expected {size} finite numbers{label}, got {value!r}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(field, f"must be finite (no NaN or inf){label}, got {a.tolist()}")
    return a
