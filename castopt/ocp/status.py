"""One definition of a solve's outcome, shared by solutions, table entries and online steps."""

from __future__ import annotations

from enum import StrEnum
from typing import Any


class SolveStatus(StrEnum):
    """Outcome of a solve.

    Only :attr:`SUCCESS` counts as success. :attr:`ACCEPTABLE` (IPOPT stopped at its "acceptable"
    tolerances) is reported as such and is *not* a success.
    """

    SUCCESS = "success"
    ACCEPTABLE = "acceptable"
    INFEASIBLE = "infeasible"
    UNREACHABLE = "unreachable"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"
    NUMERICAL_ERROR = "numerical_error"
    DIVERGING = "diverging"
    NOT_BANG_BANG = "not_bang_bang"
    INVALID_PROBLEM = "invalid_problem"
    NOT_SOLVED = "not_solved"
    ERROR = "error"

    @property
    def success(self) -> bool:
        """True only for :attr:`SUCCESS`."""
        return self is SolveStatus.SUCCESS

    @classmethod
    def from_casadi_stats(cls, stats: dict[str, Any]) -> SolveStatus:
        """Map CasADi's ``solver.stats()`` of an IPOPT solve to a status.

        Parameters
        ----------
        stats
            The dict returned by ``nlpsol.stats()``; ``return_status`` is IPOPT's own word.
        """
        raw = str(stats.get("return_status", ""))
        mapped = _IPOPT.get(raw)
        if mapped is not None:
            return mapped
        if stats.get("success", False):
            return cls.SUCCESS
        return cls.ERROR


_IPOPT: dict[str, SolveStatus] = {
    "Solve_Succeeded": SolveStatus.SUCCESS,
    "Solved_To_Acceptable_Level": SolveStatus.ACCEPTABLE,
    "Feasible_Point_Found": SolveStatus.ACCEPTABLE,
    "Infeasible_Problem_Detected": SolveStatus.INFEASIBLE,
    "Search_Direction_Becomes_Too_Small": SolveStatus.NUMERICAL_ERROR,
    "Diverging_Iterates": SolveStatus.DIVERGING,
    "User_Requested_Stop": SolveStatus.ERROR,
    "Maximum_Iterations_Exceeded": SolveStatus.ITERATION_LIMIT,
    "Maximum_CpuTime_Exceeded": SolveStatus.TIME_LIMIT,
    "Maximum_WallTime_Exceeded": SolveStatus.TIME_LIMIT,
    "Restoration_Failed": SolveStatus.NUMERICAL_ERROR,
    "Error_In_Step_Computation": SolveStatus.NUMERICAL_ERROR,
    "Invalid_Number_Detected": SolveStatus.NUMERICAL_ERROR,
    "Not_Enough_Degrees_Of_Freedom": SolveStatus.INVALID_PROBLEM,
    "Invalid_Problem_Definition": SolveStatus.INVALID_PROBLEM,
    "Invalid_Option": SolveStatus.INVALID_PROBLEM,
    "Unrecoverable_Exception": SolveStatus.ERROR,
    "NonIpopt_Exception_Thrown": SolveStatus.ERROR,
    "Insufficient_Memory": SolveStatus.ERROR,
    "Internal_Error": SolveStatus.ERROR,
}
