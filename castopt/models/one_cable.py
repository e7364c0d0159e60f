"""The prototypical 1-cable mechanism of Sec. III-A (Eq. 11, Problem 2).

A mass ``m`` on a line is pulled towards the origin by a cable of tension ``u in [0, u_max]``:
``m x'' = -sign(x) u``. Problem 2 asks for the minimum time from ``(x0, v0)`` to ``(x_t, 0)``,
``x_t != 0``.

``sign(x)`` is not smooth, so the numerical solution never smooths it: the motion is split into
*phases* at the crossings of ``x = 0``. On phase ``k`` the side ``sigma_k = ±1`` is fixed, the
dynamics are the smooth ``x'' = -sigma_k u / m``, the path constraint ``sigma_k x >= 0`` holds at
every node and every phase but the last ends on ``x = 0``. The side sequence alternates and is
fixed by the side of the start and of the target up to the number of crossings; the solver tries
every admissible number of crossings up to ``max_crossings``, each with its own NLP (built once and
reused for every initial state), refines each converged one to exact switching times and keeps
the fastest. This is exact where smoothing is not, and the crossings come out as phase
boundaries with their times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import casadi as ca
import numpy as np

from castopt.analytic.one_cable import check_instance
from castopt.errors import ParameterError, SolveError
from castopt.ocp import (
    IpoptOptions,
    MultipleShooting,
    OptimalControlProblem,
    Phase,
    Solution,
    SolveStatus,
    SwitchingTimeRefinement,
)
from castopt.params import Field, Schema

if TYPE_CHECKING:  # pragma: no cover
    from castopt.analytic.one_cable import Arc, OneCableSolution
    from castopt.problems import ProblemFile

# Every range is finite. Physical bounds cover any cable-driven mass (the paper gives unit values);
# numerical ones keep the NLP's size, and so the time and memory of one solve, bounded.
SCHEMA = Schema(
    kind="one_cable",
    sections={
        "model": {
            # up to a tonne: a suspended load, far beyond the paper's unit mass
            "m": Field("float", 1.0, lower=0.0, lower_open=True, upper=1e3, unit="kg",
                       doc="mass"),
            # 10 kN: a steel cable of a few millimetres; with m this spans any cable robot
            "u_max": Field("float", 1.0, lower=0.0, lower_open=True, upper=1e4, unit="N",
                           doc="largest cable tension"),
        },
        "defaults": {
            # 1 km (1 km/s): beyond any cable's length; the grids of lut/ use +-2
            "x0": Field("float", 1.0, lower=-1e3, upper=1e3, unit="m", doc="initial position"),
            "v0": Field("float", 0.0, lower=-1e3, upper=1e3, unit="m/s",
                        doc="initial velocity"),
            "xt": Field("float", 0.5, lower=-1e3, upper=1e3, unit="m",
                        doc="target position (non-zero)"),
        },
        "solver": {
            # the NLP has (N * substeps) RK4 steps per phase and up to crossings_limit + 1 phases
            "N": Field("int", 30, lower=4, upper=2000, doc="shooting intervals per phase"),
            "substeps": Field("int", 1, lower=1, upper=100, doc="RK4 steps per interval"),
            # ~3 hours: 100 times the default 100 s, far above the minimum time of any start in
            # the ranges above; it only bounds the search (the time grid is tf/N)
            "tf_max": Field("float", 100.0, lower=0.0, lower_open=True, upper=1e4, unit="s",
                            doc="upper bound of the final time"),
            # each crossing tried is one more NLP; optima with more than a few are rare (ERRATA C)
            "max_crossings": Field("int", 4, lower=0, upper=64,
                                   doc="crossings of x = 0 tried first (the search goes on past "
                                       "them while the fastest solution has the most crossings "
                                       "tried, or none converged)"),
            "crossings_limit": Field("int", 16, lower=0, upper=64,
                                     doc="most crossings of x = 0 ever tried"),
            # IPOPT: below 1e-14 is under double precision's noise, above 1e-2 is no optimum
            "tol": Field("float", 1e-9, lower=1e-14, upper=1e-2, doc="IPOPT tolerance"),
        },
    },
)


#: The NLPs meet the terminal state to IPOPT's constraint tolerance (1e-9 m and m/s). A least
#: time in which full tension moves the mass by less than 500 times that is not resolved: near
#: the target the least time jumps between a direct approach of a few tolerances and a loop round
#: the origin of seconds, on differences of the start at the tolerance (see
#: :attr:`OneCable.resolution`, :meth:`OneCable.unresolved_box`).
RESOLVED_DISTANCE = 5e-7


class Candidate(NamedTuple):
    """Outcome of one number of crossings of the numerical search.

    Attributes
    ----------
    status
        :class:`SolveStatus` value of the last stage run on it.
    tf
        Its final time.
    stage
        ``"refined"`` (switching-time refinement), ``"grid"`` (multiple shooting only: the grid
        failed, or the candidate could not win and was not refined) or ``"at_target"``.
    """

    status: str
    tf: float
    stage: str


def describe_candidates(candidates: dict[int, Candidate]) -> str:
    """``"1 crossing: refined numerical_error, tf 2.83; ..."``: each candidate's last stage."""
    return "; ".join(f"{n} crossing{'' if n == 1 else 's'}: {c.stage} {c.status}, tf {c.tf:.10g}"
                     for n, c in sorted(candidates.items()))


@dataclass(frozen=True)
class OneCableResult:
    """Numerical solution of Problem 2 (multiple shooting + switching-time refinement).

    Attributes
    ----------
    status
        :class:`SolveStatus` of the chosen refined solution.
    tf
        Minimum time.
    arcs
        Arcs ``(level, side, t_start, t_end)`` in the representation of
        :class:`castopt.analytic.one_cable.Arc`.
    switching_times, crossing_times
        Instants where ``u`` changes level, and where ``x`` passes through 0.
    grid, refined
        The multiple-shooting and the refined :class:`~castopt.ocp.Solution`.
    candidates
        ``{crossings: Candidate(status, tf, stage)}`` of every number of crossings tried:
        the refinement's status and tf where the candidate was refined (``stage ==
        "refined"``), the grid's otherwise (``"grid"``).
    message
        Why ``status`` is not success (empty otherwise).
    """

    status: SolveStatus
    tf: float
    arcs: tuple[Arc, ...]
    switching_times: tuple[float, ...]
    crossing_times: tuple[float, ...]
    grid: Solution
    refined: Solution
    candidates: dict[int, Candidate]
    message: str = ""

    @property
    def success(self) -> bool:
        """True only when the refined solution succeeded."""
        return self.status.success

    def arc_sequence(self) -> tuple[tuple[float, int], ...]:
        """``((level, side), ...)``, comparable with the analytic solution's."""
        return tuple((a.level, a.side) for a in self.arcs)


@dataclass
class OneCable:
    """The 1-cable problem with fixed ``m`` and ``u_max``.

    Parameters
    ----------
    m
        Mass [kg], > 0.
    u_max
        Largest tension [N], > 0.
    N, substeps, tf_max, max_crossings, crossings_limit, tol
        Solver settings (see ``problems/one_cable.toml``).
    refine_margin
        Candidates whose grid tf exceeds the best grid tf by more than this fraction are not
        refined.
    """

    m: float = 1.0
    u_max: float = 1.0
    N: int = 30
    substeps: int = 1
    tf_max: float = 100.0
    max_crossings: int = 4
    crossings_limit: int = 16
    tol: float = 1e-9
    refine_margin: float = 0.02
    _problems: dict[tuple[int, ...], OptimalControlProblem] = field(default_factory=dict,
                                                                     repr=False)
    _method: MultipleShooting | None = field(default=None, repr=False)
    _refinement: SwitchingTimeRefinement = field(
        default_factory=lambda: SwitchingTimeRefinement(segments=2, substeps=2), repr=False)

    def __post_init__(self) -> None:
        SCHEMA.sections["model"]["m"].check("m", self.m)
        SCHEMA.sections["model"]["u_max"].check("u_max", self.u_max)
        for key in ("N", "substeps", "tf_max", "max_crossings", "crossings_limit", "tol"):
            SCHEMA.sections["solver"][key].check(f"solver.{key}", getattr(self, key))
        if self.max_crossings > self.crossings_limit:
            raise ParameterError(
                "solver.max_crossings",
                f"{self.max_crossings} exceeds solver.crossings_limit = {self.crossings_limit}; "
                "expected solver.max_crossings <= solver.crossings_limit")

    @classmethod
    def from_file(cls, pf: ProblemFile) -> OneCable:
        """Build from a validated ``one_cable`` problem file."""
        if pf.kind != "one_cable":
            raise ParameterError("problem.kind", f"expected one_cable, got {pf.kind!r}")
        return cls(**pf.values["model"], **pf.values["solver"])

    # ---------------------------------------------------------------- analytic
    def analytic(self, x0: float, v0: float, xt: float) -> OneCableSolution:
        """The Pontryagin time-optimal solution (closed form)."""
        from castopt.analytic.one_cable import solve_time_optimal

        return solve_time_optimal(x0, v0, xt, m=self.m, u_max=self.u_max)

    # ---------------------------------------------------------------- numeric
    def problem(self, sides: tuple[int, ...]) -> OptimalControlProblem:
        """The multi-phase OCP for a side sequence (one phase per side; built once)."""
        if sides in self._problems:
            return self._problems[sides]
        x = ca.SX.sym("x", 2)
        u = ca.SX.sym("u", 1)
        s = ca.SX.sym("s", 0)
        p = ca.SX.sym("p", 3)  # x0, v0, xt
        phases = []
        for k, side in enumerate(sides):
            f = ca.Function(f"f{k}", [x, u, s, p], [ca.vertcat(x[1], -side * u / self.m)])
            path = ca.Function(f"h{k}", [x, u, s, p], [side * x[0]])
            end = ca.Function(f"e{k}", [x, s, p], [x[0]]) if k + 1 < len(sides) else None
            phases.append(Phase(f, path=path, end=end, name=f"side {side:+d}"))
        ocp = OptimalControlProblem(
            name="one_cable",
            states=("x", "v"),
            controls=("u",),
            phases=tuple(phases),
            x_bounds=(np.full(2, -np.inf), np.full(2, np.inf)),
            u_bounds=(np.zeros(1), np.full(1, self.u_max)),
            tf_bounds=(1e-6, self.tf_max),
            initial_state=ca.Function("x0", [s, p], [p[0:2]]),
            parameters={"x0": 1, "v0": 1, "xt": 1},
            terminal_constraint=ca.Function("term", [x, s, p], [ca.vertcat(x[0] - p[2], x[1])]),
            minimize_time=True,
        )
        self._problems[sides] = ocp
        return ocp

    @property
    def method(self) -> MultipleShooting:
        """The multiple-shooting transcription shared by every side sequence."""
        if self._method is None:
            self._method = MultipleShooting(
                N=self.N, integrator="rk4", substeps=self.substeps,
                ipopt=IpoptOptions(tol=self.tol, max_iter=3000))
        return self._method

    def side_sequences(self, x0: float, v0: float, xt: float, low: int = 0,
                       high: int | None = None) -> list[tuple[int, ...]]:
        """Admissible side sequences with ``low`` to ``high`` (default ``max_crossings``, at most
        ``crossings_limit``) crossings of ``x = 0``."""
        first = int(np.sign(x0)) if x0 != 0 else int(np.sign(v0))
        last = int(np.sign(xt))
        high = self.max_crossings if high is None else high
        out = []
        for crossings in range(low, min(high, self.crossings_limit) + 1):
            sides = tuple(first * (-1) ** k for k in range(crossings + 1))
            if sides[-1] == last:
                out.append(sides)
        return out

    @property
    def resolution(self) -> float:
        """Shortest least time [s] :meth:`numeric` resolves: ``sqrt(2 d / a)``, the time in
        which full tension (``a = u_max / m``) moves the mass by ``d = RESOLVED_DISTANCE``
        (5e-7 m, 500 times the NLPs' terminal tolerance); 1 ms for ``a = 1 m/s**2``."""
        return math.sqrt(2.0 * RESOLVED_DISTANCE * self.m / self.u_max)

    def unresolved_box(self) -> tuple[float, float]:
        """``(dx, dv) = (1.5 a R**2, a R)`` for :attr:`resolution` ``R``: any motion with
        ``|x''| <= a`` that stops at ``xt`` after ``t <= R`` starts with ``|v0| <= dv`` and
        ``|x0 - xt| <= dx`` (see :meth:`within_resolution`)."""
        a = self.u_max / self.m
        R = self.resolution
        return 1.5 * a * R * R, a * R

    def within_resolution(self, x0: float, v0: float, xt: float) -> bool:
        """Whether ``(x0, v0)`` is within the resolution of the target ``(xt, 0)``:
        ``s (xt - x0)`` in ``[0, dx]`` and ``s v0`` in ``[0, dv]`` with ``s = sign(xt)``
        (:meth:`unresolved_box`): a distance and a speed of at most 500 times the NLPs'
        tolerance (for ``a = 1``) and the least time either below :attr:`resolution` or set by
        them (a slow coast).

        Within ``dx`` of a target farther than ``dx`` from the origin the tension only brakes a
        motion away from the origin, so a start beyond the target, or moving towards the
        origin, cannot reach it at rest without a loop; for ``|xt| <= dx`` both signs count.
        Every start whose least time is below the resolution passes this test.
        """
        dx, dv = self.unresolved_box()
        s = 1.0 if xt > 0 else -1.0
        d, w = s * (xt - x0), s * v0
        if abs(xt) <= dx:
            return abs(d) <= dx and abs(w) <= dv
        return 0.0 <= d <= dx and 0.0 <= w <= dv

    def unresolved(self, x0: float, v0: float, xt: float) -> OneCableResult:
        """The result of a start within the resolution of the target: not solved.

        Status ``numerical_error``, ``tf = nan``, no arcs, the reason in ``message``; ``grid``
        and ``refined`` are one unsolved :class:`~castopt.ocp.Solution` (NaN times) carrying
        the same message.
        """
        if not self.within_resolution(x0, v0, xt):
            raise ParameterError("x0, v0", f"({x0}, {v0}) is not within the resolution of the "
                                           f"target xt = {xt}; solve it with numeric()")
        dx, dv = self.unresolved_box()
        message = (f"one_cable: the start x0={x0}, v0={v0} is within the resolution of the "
                   f"target xt={xt} (short of it by at most {dx:.3g} m, at rest or moving "
                   f"towards it at no more than {dv:.3g} m/s), which the numerical method does "
                   f"not resolve: every least time below {self.resolution:.3g} s (the time full "
                   f"tension needs to move the mass by {RESOLVED_DISTANCE:g} m) starts here, and "
                   "here the least time jumps between a direct approach and a loop round the "
                   "origin on differences of the start at the NLP's tolerance; nothing was "
                   "solved; the closed form (method analytic) resolves it")
        ocp = self.problem((1 if xt > 0 else -1,))
        sol = Solution(
            problem=ocp.name, status=SolveStatus.NUMERICAL_ERROR,
            return_status="below_resolution", tf=math.nan, t=np.full(2, math.nan),
            x=np.tile([x0, v0], (2, 1)).astype(float), u=np.full((1, 1), math.nan),
            phase_of_interval=np.zeros(1, dtype=int), phase_durations=np.full(1, math.nan),
            statics={}, parameters={k: np.asarray(v, dtype=float)
                                    for k, v in {"x0": x0, "v0": v0, "xt": xt}.items()},
            cost=math.nan, iterations=0, wall_time=0.0, max_violation=math.nan,
            state_names=ocp.states, control_names=ocp.controls, method="below_resolution",
            arcs=(), message=message)
        return OneCableResult(SolveStatus.NUMERICAL_ERROR, math.nan, (), (), (), sol, sol,
                              {}, message)

    def guess(self, sides: tuple[int, ...], x0: float, v0: float, xt: float) -> dict[str, Any]:
        """A rough initial guess: a path through the required crossings, mid tension.

        Without crossings, from a start moving towards the target on its side, the duration is
        a coast at ``v0`` over the distance twice, plus a brake from ``v0`` (within a factor of
        about two of the least time): short approaches start near their time scale.
        """
        a = self.u_max / self.m
        L = max(abs(x0), abs(xt), v0 * v0 / (2 * a), 1e-3)
        K = len(sides)
        Tk = 2.0 * math.sqrt(L / a)
        if K == 1 and v0 * (xt - x0) > 0.0 and x0 * xt > 0.0:
            T = min(Tk, max(2.0 * abs(xt - x0) / abs(v0) + abs(v0) / a, 1e-6))
            return {"phase_durations": np.array([T]),
                    "x": lambda tau: np.array([x0 + (xt - x0) * tau, v0 * (1.0 - tau)]),
                    "u": np.array([0.5 * self.u_max])}
        ws = []
        for k, side in enumerate(sides):
            if K == 1:
                ws.append(lambda tau: x0 + (xt - x0) * tau)
            elif k == 0:
                ws.append(lambda tau, s=side: x0 * (1 - tau) + s * 0.5 * L * math.sin(math.pi * tau)
                          * (x0 == 0))
            elif k == K - 1:
                ws.append(lambda tau: xt * math.sin(0.5 * math.pi * tau))
            else:
                ws.append(lambda tau, s=side: s * L * math.sin(math.pi * tau))
        n = self.N

        def x_of(tau: float) -> np.ndarray:
            k = min(int(tau * K), K - 1)
            local = tau * K - k
            xk = ws[k](local)
            dt = 1e-6
            xk2 = ws[k](min(local + dt, 1.0))
            xk1 = ws[k](max(local - dt, 0.0))
            v = (xk2 - xk1) / ((min(local + dt, 1.0) - max(local - dt, 0.0)) * Tk)
            return np.array([xk, v])

        del n
        return {"phase_durations": np.full(K, Tk), "x": x_of, "u": np.array([0.5 * self.u_max])}

    def _start_needle(self, sides: tuple[int, ...], grid: Any, refined: Any) -> Any:
        """``refined``, or a faster solution with a short arc of the other level at the start.

        An arc much shorter than a grid interval at the very start (e.g. 6 ms of tension before
        a 3.6 s coast, from (2.375, -0.652) to 0.6875 with m = 2, u_max = 0.7) is invisible to
        the grid, and a zero-length candidate sits on its bound in the refinement's discovery;
        started at 1e-3 of the first arc it grows when it lowers tf (the switching-time NLP of
        the structure with it contains the one without).
        """
        from castopt.ocp import SolveStatus
        from castopt.ocp.refine import ArcStructure

        arcs = refined.arcs
        if not arcs or arcs[0].duration <= 0.0:
            return refined
        first = np.array(arcs[0].levels, dtype=float)
        flip = np.where(first > 0.5 * self.u_max, 0.0, self.u_max)
        eps = 1e-3 * arcs[0].duration
        levels = np.vstack([flip, *[np.array(a.levels, dtype=float) for a in arcs]])
        phases = np.array([arcs[0].phase, *[a.phase for a in arcs]], dtype=int)
        durations = np.array([eps, arcs[0].duration - eps, *[a.duration for a in arcs[1:]]])
        st = ArcStructure(levels, phases, durations)
        alt = self._refinement.refine(self.problem(sides), grid, structure=st,
                                      raise_on_failure=False)
        if alt.status is SolveStatus.SUCCESS and alt.tf < refined.tf * (1 - 1e-12):
            return alt
        return refined

    def numeric(self, x0: float, v0: float, xt: float,
                raise_on_failure: bool = True) -> OneCableResult:
        """Minimum time by multiple shooting on phases split at ``x = 0``, then refinement.

        Every admissible number of crossings up to ``max_crossings`` is solved; each converged
        grid solution that can still win is refined to exact switching times; the fastest
        refined solution wins. While no refinement has succeeded, every other converged
        candidate is refined too (so that each candidate reports its refinement status). While
        the winner has the most crossings tried, the next admissible count is tried too, up to
        ``crossings_limit``: the number of crossings of the optimum is not bounded (it grows as
        the start nears the origin or the energy grows against the target distance). When
        nothing converged, one more count is tried. A winner still at the limit is reported as
        ``iteration_limit`` (a faster solution with more crossings may exist); a winner slower
        than the (feasible) grid solution of a candidate whose refinement failed gets that
        failure's status. A start at rest on the target has ``tf = 0`` and no arcs.

        A least time below :attr:`resolution` ``R`` is not resolved: a start within the
        resolution of the target (:meth:`within_resolution`; every start whose least time is
        below ``R`` is) is not solved; the result has status ``numerical_error``, ``tf = nan``
        and a message saying so (see :meth:`unresolved`; the closed form, :meth:`analytic`,
        resolves such starts).

        Raises
        ------
        SolveError
            When no candidate was refined successfully, or the least time is below the
            resolution (unless ``raise_on_failure`` is False; the result then has the failure's
            status and ``tf = nan``).
        """
        x0, v0, xt = check_instance(x0, v0, xt)
        if x0 == xt and v0 == 0.0:
            return self.at_target(x0, v0, xt)
        if self.within_resolution(x0, v0, xt):
            result = self.unresolved(x0, v0, xt)
            if raise_on_failure:
                raise SolveError(result.message, result.status, result.refined)
            return result
        params = {"x0": x0, "v0": v0, "xt": xt}
        best: tuple[float, Solution, Solution, tuple[int, ...]] | None = None
        candidates: dict[int, Candidate] = {}
        grids: list[tuple[Solution, tuple[int, ...]]] = []
        refined_counts: set[int] = set()
        failed: list[tuple[Solution, Solution, int]] = []  # (grid, refinement, crossings)
        last_grid: Solution | None = None
        # at least one admissible count (the parity of the crossings is fixed by the sides)
        batch = self.side_sequences(x0, v0, xt, 0, max(self.max_crossings, 1))
        top = -1
        extended = False
        while batch:
            for sides in batch:
                grid = self.method.transcribe(self.problem(sides)).solve(
                    params, self.guess(sides, x0, v0, xt), raise_on_failure=False)
                last_grid = grid
                candidates[len(sides) - 1] = Candidate(grid.status.value, grid.tf, "grid")
                if grid.success:
                    grids.append((grid, sides))
            top = len(batch[-1]) - 1
            # The grid tf is within about a percent of the refined one: once a refinement has
            # succeeded, refine only candidates that can still win (the others keep their grid
            # status and tf in `candidates`); until then, refine every converged one.
            best_grid = min((g.tf for g, _ in grids), default=math.inf)
            for grid, sides in sorted(grids, key=lambda gs: gs[0].tf):
                n = len(sides) - 1
                if n in refined_counts or \
                        (best is not None and grid.tf > best_grid * (1 + self.refine_margin)):
                    continue
                refined_counts.add(n)
                refined = self._refinement.refine(self.problem(sides), grid,
                                                  raise_on_failure=False)
                if refined.success:
                    refined = self._start_needle(sides, grid, refined)
                candidates[n] = Candidate(refined.status.value, refined.tf, "refined")
                if not refined.success:
                    failed.append((grid, refined, n))
                elif best is None or refined.tf < best[0] - 1e-12 * refined.tf:
                    best = (refined.tf, grid, refined, sides)
            if best is not None and len(best[3]) - 1 < top:
                break
            if best is None and extended:
                break  # nothing converged, and one more crossing did not help either
            extended = True
            batch = self.side_sequences(x0, v0, xt, top + 1, top + 2)
        where = f"x0={x0}, v0={v0}, xt={xt}"
        if best is None:
            failed.sort(key=lambda f: f[0].tf)
            status = failed[0][1].status if failed else (
                last_grid.status if last_grid is not None else SolveStatus.NOT_SOLVED)
            if status.success:  # pragma: no cover - a success would have been kept
                status = SolveStatus.NOT_SOLVED
            message = (f"one_cable: no candidate was refined successfully for {where}: "
                       f"{describe_candidates(candidates)}")
            last = failed[0][1] if failed else last_grid
            if raise_on_failure:
                raise SolveError(message, status, last)
            assert last is not None
            return OneCableResult(status, math.nan, (), (), (), failed[0][0] if failed else last,
                                  last, candidates, message)
        tf, grid, refined, sides = best
        status, message = refined.status, ""
        if len(sides) - 1 == top and top + 2 > self.crossings_limit:
            status = SolveStatus.ITERATION_LIMIT  # the search could not go past the winner
            message = (f"the fastest solution has {top} crossings, the most tried "
                       f"(solver.crossings_limit = {self.crossings_limit})")
        # a grid solution is feasible: a failed candidate faster on the grid proves the winner
        # is not the optimum
        beaten = [f for f in failed if f[0].tf < tf * (1 - 1e-9)]
        if beaten:
            g, r, n = min(beaten, key=lambda f: f[0].tf)
            status = r.status
            message = (f"the refinement of the {n}-crossing candidate failed ({r.status.value}) "
                       f"although its grid tf {g.tf:.10g} is below the best refined tf "
                       f"{tf:.10g}: {describe_candidates(candidates)}")
        arcs = self.arcs_of(refined, sides)
        switching = tuple(b.t_start for a, b in zip(arcs, arcs[1:], strict=False)
                          if a.level != b.level)
        crossings = tuple(float(np.sum(refined.phase_durations[:k + 1]))
                          for k in range(len(sides) - 1))
        return OneCableResult(status, tf, arcs, switching, crossings, grid, refined, candidates,
                              message)

    def at_target(self, x0: float, v0: float, xt: float) -> OneCableResult:
        """The solution of a start at rest on the target: ``tf = 0``, no arcs.

        ``grid`` and ``refined`` are one and the same :class:`~castopt.ocp.Solution` of the
        one-phase problem: two nodes at the start state ``t = [0, 0]``, one interval of zero
        length at ``u = 0``, no control arcs, status success.
        """
        if not (x0 == xt and v0 == 0.0):
            raise ParameterError("x0, v0", f"({x0}, {v0}) is not at rest on the target "
                                           f"xt = {xt}; expected x0 = xt and v0 = 0")
        sides = (1 if xt > 0 else -1,)
        ocp = self.problem(sides)
        sol = Solution(
            problem=ocp.name, status=SolveStatus.SUCCESS, return_status="at_target", tf=0.0,
            t=np.zeros(2), x=np.tile([x0, v0], (2, 1)).astype(float), u=np.zeros((1, 1)),
            phase_of_interval=np.zeros(1, dtype=int), phase_durations=np.zeros(1), statics={},
            parameters={k: np.asarray(v, dtype=float)
                        for k, v in {"x0": x0, "v0": v0, "xt": xt}.items()},
            cost=0.0, iterations=0, wall_time=0.0, max_violation=0.0,
            state_names=ocp.states, control_names=ocp.controls, method="at_target", arcs=(),
            message="already at rest on the target")
        return OneCableResult(SolveStatus.SUCCESS, 0.0, (), (), (), sol, sol,
                              {0: Candidate(SolveStatus.SUCCESS.value, 0.0, "at_target")})

    def arcs_of(self, refined: Solution, sides: tuple[int, ...]) -> tuple[Arc, ...]:
        """Convert refined control arcs to :class:`castopt.analytic.one_cable.Arc`."""
        from castopt.analytic.one_cable import Arc

        tiny = 1e-10 * max(refined.tf, 1e-300)
        out: list[Arc] = []
        for a in refined.arcs:
            if a.duration <= tiny:
                continue
            level = self.u_max if a.levels[0] > 0.5 * self.u_max else 0.0
            side = sides[a.phase]
            if out and out[-1].level == level and out[-1].side == side:
                out[-1] = Arc(level, side, out[-1].t_start, a.t_end)
            else:
                out.append(Arc(level, side, a.t_start, a.t_end))
        return tuple(out)
