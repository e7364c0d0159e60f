"""Exception types shared by the whole package."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from castopt.ocp.solution import Solution


class CastoptError(Exception):
    """Base class of every error castopt raises on purpose."""


class ParameterError(CastoptError, ValueError):
    """A parameter (problem file, CLI argument or API argument) is missing or out of range.

    Parameters
    ----------
    field
        Name of the offending field, as the user wrote it (e.g. ``"parameters.u_max"``).
    message
        What is wrong and what range is expected.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")


class SolveError(CastoptError, RuntimeError):
    """A solver did not return a successful solution.

    Attributes
    ----------
    status
        The :class:`castopt.ocp.status.SolveStatus` of the failed solve.
    solution
        The (failed) solution, for inspection.
    """

    def __init__(self, message: str, status: Any, solution: Solution | None = None) -> None:
        self.status = status
        self.solution = solution
        super().__init__(f"{message} (status: {getattr(status, 'value', status)})")


class TableError(CastoptError):
    """A lookup-table file is missing, foreign, truncated, incomplete or does not match."""
