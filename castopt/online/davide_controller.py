"""Controllers of the DAVIDE 3D closed loop: re-planned, open loop, re-solved by IPOPT.

Every controller has the same interface (:class:`DavideControllerBase`), called by
:class:`castopt.sim.davide_loop.DavideLoop`:

- before the throw, :meth:`~DavideControllerBase.observe` feeds the stereo measurements of the
  target to the constant-velocity Kalman filter (:class:`~castopt.online.davide_filter.
  TargetFilter3D`, updated at each frame's stamp) and :meth:`~DavideControllerBase.plan_throw`
  decides the throw: the aim is the filter's prediction at the arrival time, the nominal plan the
  grid optimum (throwing angle free) seeded by the DAVIDE table turned to the aim's bearing
  (:class:`~castopt.online.davide_plan.TableSeed`), the arrival time and the aim found by a fixed
  point (aim -> plan -> arrival -> aim). The platform is at the plan's angle at the throw;
- after the throw, :meth:`~DavideControllerBase.decide` runs once per new measurement with the
  measured end-effector state, and :meth:`~DavideControllerBase.commands` gives the tensions of
  the next control periods from the current plan (always finite and in ``[0, u_max]``).

The controllers differ in what a decision does:

:class:`ReplanController` (``closed_loop``)
    Updates the filter, re-aims (prediction at the plan's arrival; goal velocity = the predicted
    target velocity, so the catch is at a small relative speed) and corrects the part of the plan
    still ahead from the measured state: the minimum-deviation program of
    :func:`castopt.core.davide_replan.replan` (tensions and interval length, the arrival time
    free), warm-started from the plan itself, in the model with the disturbance force the
    controller has estimated so far (a constant force, from the difference between the measured
    state and the model's prediction over the last decision interval: it absorbs the wind and, in
    part, the mass and attachment errors). Within ``freeze_time`` of the arrival the plan is
    flown as it is (``frozen``).
:class:`OpenLoopController` (``open_loop``)
    The nominal of the throw decision, never updated.
:class:`ResolveController` (``resolve``)
    The reference: at each decision the full minimum-time NLP from the measured state to the
    goal, by CasADi/IPOPT (:class:`castopt.online.davide_resolve.ResolveNLP`), warm-started from
    its previous plan, with the same filter, aim and disturbance estimate.

A lost measurement (no position: target lost, ambiguous, occluded, inconsistent, bad frame), a
non-finite one, a non-finite state, or a failed correction keeps the last plan, with the status
saying so (:class:`~castopt.online.contract.DecisionStatus`: ``target_lost``,
``measurement_nan_hold``, ``state_nan_hold``, ``solve_failed_hold``).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np

from castopt.core import davide_plant as dp
from castopt.core.davide_replan import (
    RP_CONVERGED,
    RP_ITERATION_LIMIT,
    RP_QP_FAILED,
    RP_STALLED,
    interval_sensitivity,
    replan,
)
from castopt.errors import ParameterError
from castopt.online.contract import DecisionStatus, status_text
from castopt.online.davide_filter import TargetFilter3D
from castopt.online.davide_plan import Plan, TableSeed

S = DecisionStatus
#: Controllers by CLI name.
CONTROLLERS = ("closed_loop", "open_loop", "resolve")
_RP_WORDS = {0: "converged", 1: "iteration limit", 2: "quadratic program failed",
             3: "non-finite values", 4: "stalled (the goal is out of the plan's reach)"}


@dataclass(frozen=True)
class DavideDecision:
    """One decision of a DAVIDE controller.

    Attributes
    ----------
    time
        When it was taken [s] (the throw at 0; the throw decision before it).
    stamp
        Stamp of the measurement it used [s] (NaN: none).
    status
        :class:`~castopt.online.contract.DecisionStatus`.
    aim, velocity
        Goal position and velocity of the plan after the decision ``(3,)`` [m, m/s].
    arrival
        Planned arrival time after the decision [s].
    compute_s, compute_cpu_s
        Wall-clock and CPU seconds of the decision (filter, aim, plan): on a shared machine
        the wall clock also counts the time the process waited for a core.
    iterations
        Solver iterations (Gauss-Newton, SQP or IPOPT).
    defect
        End-state error of the plan in the controller's model [m, m/s].
    force
        Disturbance force estimate ``(3,)`` [N].
    detail
        The solver's word when it failed.
    """

    time: float
    stamp: float
    status: DecisionStatus
    aim: tuple[float, float, float]
    velocity: tuple[float, float, float]
    arrival: float
    compute_s: float
    iterations: int = 0
    defect: float = math.nan
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    detail: str = ""
    compute_cpu_s: float = math.nan

    @property
    def status_text(self) -> str:
        """The status in words."""
        return status_text(int(self.status))

    def as_dict(self) -> dict[str, Any]:
        """JSON-able record."""
        return {"t": self.time, "stamp": self.stamp, "status": self.status_text,
                "aim": list(self.aim), "velocity": list(self.velocity),
                "arrival": self.arrival, "compute_s": self.compute_s,
                "compute_cpu_s": self.compute_cpu_s,
                "iterations": self.iterations, "defect": self.defect,
                "force": list(self.force), "detail": self.detail}


def _clock() -> tuple[float, float]:
    return _time.perf_counter(), _time.thread_time()


def _since(t0: tuple[float, float]) -> tuple[float, float]:
    """Wall-clock and CPU (this thread's) seconds since ``t0 = _clock()``."""
    return _time.perf_counter() - t0[0], _time.thread_time() - t0[1]


def _check(name: str, value: float, lo: float, hi: float, unit: str) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
        raise ParameterError(f"controller.{name}", f"got {value!r}, expected a number in "
                             f"[{lo:g}, {hi:g}] {unit}".rstrip())
    return float(value)


def _position(meas: Any) -> np.ndarray | None:
    """The measured position ``(3,)`` or ``None`` when the measurement carries none."""
    if meas is None or not getattr(meas, "ok", True):
        return None
    pos = getattr(meas, "position", None)
    if pos is None:
        return None
    try:
        arr = np.asarray(pos, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return np.full(3, np.nan)
    return arr if arr.size == 3 else np.full(3, np.nan)


class DavideControllerBase:
    """Filter, throw decision, measurement bookkeeping and the plan's commands.

    Parameters
    ----------
    seed
        The table seed (problem, robot, grid and table).
    accel_psd, position_sigma, initial_speed_sigma
        The Kalman filter (:class:`~castopt.online.davide_filter.TargetFilter3D`).
    match_velocity
        Aim at the target's predicted velocity (True) or at rest (False).
    passes
        Fixed-point passes (aim, plan, arrival) per decision, >= 1.
    aim_tol
        A pass changes the aim by less than this [m]: the fixed point is reached.
    """

    name = "base"

    def __init__(self, seed: TableSeed, *, accel_psd: float = 1e-5,
                 position_sigma: float = 0.005, initial_speed_sigma: float = 0.3,
                 match_velocity: bool = True, passes: int = 2, aim_tol: float = 1e-3) -> None:
        if not isinstance(seed, TableSeed):
            raise ParameterError("seed", f"expected a TableSeed, got {type(seed).__name__}")
        self.seed = seed
        self.geom = seed.solver.geom
        self.u_max = float(self.geom.u_max)
        self.N = int(seed.solver.settings.N)
        self.filter = TargetFilter3D(accel_psd, position_sigma, initial_speed_sigma)
        self.match_velocity = bool(match_velocity)
        if not (isinstance(passes, int) and 1 <= passes <= 10):
            raise ParameterError("controller.passes", f"got {passes!r}, expected an integer in "
                                 "[1, 10]")
        self.passes = passes
        self.aim_tol = _check("aim_tol", aim_tol, 1e-9, 1.0, "m")
        self.plan: Plan | None = None
        self.nominal: Plan | None = None
        self.alpha0 = math.nan
        self.last_stamp = -math.inf
        self.status = S.WAITING
        self.history: list[DavideDecision] = []
        self.holds = 0
        self.lost = 0
        self.failures = 0
        self.force = np.zeros(3)
        self.throw_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ before the throw
    def _new(self, meas: Any) -> bool:
        if meas is None:
            return False
        stamp = getattr(meas, "stamp", math.nan)
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            return True
        return not math.isfinite(stamp) or stamp > self.last_stamp

    def _usable(self, meas: Any) -> tuple[np.ndarray | None, DecisionStatus]:
        """The fix of a new measurement, or ``None`` and why not."""
        try:
            stamp = float(getattr(meas, "stamp", math.nan))
        except (TypeError, ValueError):
            stamp = math.nan
        if math.isfinite(stamp):
            self.last_stamp = stamp
        pos = _position(meas)
        if pos is None:
            return None, S.TARGET_LOST
        if not (np.all(np.isfinite(pos)) and math.isfinite(stamp) and abs(stamp) < 1e9):
            return None, S.MEASUREMENT_NAN_HOLD
        if self.filter.t is not None and stamp < self.filter.t:
            return None, S.MEASUREMENT_NAN_HOLD
        return pos, S.NONE

    def observe(self, time: float, meas: Any) -> bool:
        """Feed a measurement before the throw; True when the filter used it."""
        if not self._new(meas):
            return False
        pos, why = self._usable(meas)
        if pos is None:
            self.lost += why == S.TARGET_LOST
            return False
        self.filter.update(float(meas.stamp), pos)
        return True

    def _goal_of(self, t_arrival: float) -> tuple[np.ndarray, np.ndarray]:
        pred = self.filter.predict(max(t_arrival, self.filter.t))
        vel = pred.velocity if self.match_velocity else np.zeros(3)
        return pred.position, vel

    def plan_throw(self, time: float) -> float:
        """Decide the throw at ``time`` (before it): the nominal plan and the throwing angle.

        Raises
        ------
        ParameterError
            When no measurement of the target has been used yet.
        """
        if not self.filter.initialised:
            raise ParameterError("measurements", "the target was not measured before the throw "
                                 "(every frame lost): no throw can be planned")
        t0 = _clock()
        aim, vel = self._goal_of(max(time, self.filter.t))
        T = self.seed.entry_tf(aim)
        T = T if math.isfinite(T) else 1.0
        sol, warm, info, iters = None, None, {}, 0
        for _ in range(self.passes + 1):
            aim, vel = self._goal_of(T)
            sol, info = self.seed.nominal(aim, vel, warm)
            if sol is None:
                break
            iters += sol.iterations
            shift = abs(sol.tf - T) * float(np.linalg.norm(vel))
            T = sol.tf
            warm = sol
            if shift <= self.aim_tol:
                break
        status = S.TABLE | S.PREDICTED
        if not info.get("inside_table", True):
            status |= S.OUTSIDE_TABLE
        detail = ""
        if sol is not None:  # (aim, vel): the goal the last pass solved for
            u, tf, alpha = sol.u, sol.tf, sol.alpha0
            status |= S.SOLVED
            defect = sol.defect
        else:
            # no solve converged: the nearest table entry, turned, is flown (the closed loop
            # corrects it); the status says so
            u, tf, alpha = self.seed.entry_plan(aim)
            status |= S.SOLVE_FAILED_HOLD
            self.failures += 1
            detail = f"no nominal converged from the table seeds ({info.get('seeds')})"
            defect = math.nan
        goal = np.r_[aim, vel]
        self.plan = Plan(0.0, tf / self.N, np.clip(u, 0.0, self.u_max), float(alpha), goal)
        self.nominal = self.plan
        self.alpha0 = float(alpha)
        self.status = status
        self.throw_info = {"aim": aim.tolist(), "velocity": vel.tolist(), "tf": tf,
                           "alpha0": self.alpha0, **info}
        self._record(time, self.filter.t, status, _since(t0), iters, defect,
                     detail)
        self._start(time)
        return self.alpha0

    def _start(self, time: float) -> None:
        """Hook: the throw is decided."""


    # ------------------------------------------------------------------ after the throw
    def decide(self, time: float, state: np.ndarray, meas: Any) -> DavideDecision | None:
        """One decision on a new measurement (``None`` when it is not new)."""
        if self.plan is None:
            raise ParameterError("controller", "plan_throw() first: no plan yet")
        if not self._new(meas):
            return None
        t0 = _clock()
        pos, why = self._usable(meas)
        x = np.asarray(state, dtype=float).reshape(-1)
        raw = getattr(meas, "stamp", None)
        stamp = float(raw) if _is_number(raw) else math.nan
        if x.size != 6 or not np.all(np.isfinite(x)) or not (math.isfinite(time)
                                                              and abs(time) < 1e9):
            self.holds += 1
            self.status = S.STATE_NAN_HOLD
            return self._record(time, stamp, self.status, _since(t0))
        if pos is None:
            self.holds += 1
            self.lost += why == S.TARGET_LOST
            self.status = why
            self._observe_state(time, x)
            return self._record(time, stamp, self.status, _since(t0))
        self.filter.update(float(meas.stamp), pos)
        status, iters, defect, detail = self._replan(time, x)
        self.status = status
        return self._record(time, stamp, status, _since(t0), iters, defect,
                            detail)

    def _observe_state(self, time: float, x: np.ndarray) -> None:
        """Hook: a measured state without a new plan (the disturbance estimate)."""

    def _replan(self, time: float, x: np.ndarray) -> tuple[DecisionStatus, int, float, str]:
        raise NotImplementedError

    def _record(self, time: float, stamp: float, status: DecisionStatus,
                compute: tuple[float, float], iterations: int = 0, defect: float = math.nan,
                detail: str = "") -> DavideDecision:
        p = self.plan
        goal = p.goal if p is not None else np.full(6, np.nan)
        rec = DavideDecision(float(time), float(stamp), status, tuple(map(float, goal[:3])),
                             tuple(map(float, goal[3:])),
                             p.arrival if p is not None else math.nan, compute[0],
                             int(iterations), float(defect), tuple(map(float, self.force)),
                             detail, compute[1])
        self.history.append(rec)
        return rec

    def commands(self, time: float, dt: float, n: int) -> np.ndarray:
        """Tensions ``(n, 3)`` for the ``n`` control periods of ``dt`` from ``time``: the
        current plan's averages (zero before a plan and after its arrival), finite and in
        ``[0, u_max]``."""
        if self.plan is None:
            out = np.zeros((n, 3))
        else:
            out = self.plan.commands(time, dt, n, self.u_max)
            out[~np.isfinite(out)] = 0.0
        self._issued(time, dt, out)
        return out

    def _issued(self, time: float, dt: float, u: np.ndarray) -> None:
        """Hook: the commands sent."""

    @property
    def status_text(self) -> str:
        """The current status in words."""
        return status_text(int(self.status))


def _is_number(v: Any) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return True


class OpenLoopController(DavideControllerBase):
    """The nominal of the throw decision, never updated (the baseline)."""

    name = "open_loop"

    def _replan(self, time: float, x: np.ndarray) -> tuple[DecisionStatus, int, float, str]:
        return S.NONE, 0, math.nan, "open loop: the nominal is kept"


class _Estimating(DavideControllerBase):
    """Re-planning controllers: the model estimate and the freeze near the arrival.

    The plans are made in the plant's model (:mod:`castopt.core.davide_plant`) with 13 of its
    parameters estimated from the measured states: the mass, a constant disturbance force (the
    wind) and the three attachment points. At each decision the state the model predicts over
    the last decision interval (from the state then, under the tensions sent) is compared with
    the measured one; the estimate is updated by a Gauss-Newton (extended Kalman) step on that
    residual, the sensitivities of the prediction to the parameters by forward differences of
    the same integration, the information accumulated over the intervals, starting from the
    nominal model with the prior standard deviations ``mass_prior``, ``force_prior`` and
    ``attach_prior``.

    Parameters
    ----------
    freeze_time
        No re-plan when the arrival is closer than this [s] (the plan is flown as it is).
    estimate
        Estimate the model (False: the nominal model throughout).
    mass_prior, force_prior, attach_prior
        Prior standard deviations: relative mass, force [N], attachment points [m].
    residual_sigma
        Standard deviations of the position and velocity residuals per interval [m, m/s].
    """

    #: Estimated entries of the plant's parameter vector: mass, force, attachment points.
    _THETA = np.array([dp.MASS, 12, 13, 14, *range(9)], dtype=np.int64)

    def __init__(self, seed: TableSeed, *, freeze_time: float = 0.3, estimate: bool = True,
                 mass_prior: float = 0.1, force_prior: float = 1.0, attach_prior: float = 0.03,
                 residual_sigma: tuple[float, float] = (1e-4, 1e-3), **kwargs: Any) -> None:
        super().__init__(seed, **kwargs)
        self.freeze_time = _check("freeze_time", freeze_time, 0.0, 10.0, "s")
        self.estimate = bool(estimate)
        mp = _check("mass_prior", mass_prior, 1e-6, 1.0, "")
        fp = _check("force_prior", force_prior, 1e-6, self.u_max, "N")
        ap = _check("attach_prior", attach_prior, 1e-6, 1.0, "m")
        sp = _check("residual_sigma[0]", residual_sigma[0], 1e-12, 1.0, "m")
        sv = _check("residual_sigma[1]", residual_sigma[1], 1e-12, 1.0, "m/s")
        self._prior_sd = np.array([mp * self.geom.m, fp, fp, fp, *([ap] * 9)])
        self._info = np.diag(1.0 / self._prior_sd ** 2)
        self._wres = np.r_[np.full(3, 1.0 / sp ** 2), np.full(3, 1.0 / sv ** 2)]
        self._x_prev: np.ndarray | None = None
        self._u_sent: list[np.ndarray] = []
        self._dt = math.nan
        self.params = np.empty(dp.PARAM_SIZE)
        self._nominal_params = self.params.copy()

    @property
    def model_mass(self) -> float:
        """The mass of the plans' model [kg]."""
        return float(self.params[dp.MASS])

    @property
    def model_attach(self) -> np.ndarray:
        """The attachment points of the plans' model ``(3, 3)`` (rows) [m]."""
        return self.params[dp.ATTACH].reshape(3, 3).copy()

    def _start(self, time: float) -> None:
        g = self.geom
        p = self.params
        p[dp.ATTACH] = self.plan.attach(g.b).reshape(-1)
        p[dp.MASS], p[dp.GRAVITY], p[dp.U_MAX] = g.m, g.g, g.u_max
        p[dp.FORCE] = 0.0
        self._nominal_params = p.copy()

    def _issued(self, time: float, dt: float, u: np.ndarray) -> None:
        if self._x_prev is not None:
            self._u_sent.append(u)
            self._dt = dt

    def _observe_state(self, time: float, x: np.ndarray) -> None:
        """Update the model estimate with the last decision interval."""
        if self.estimate and self._x_prev is not None and self._u_sent:
            u = np.concatenate(self._u_sent)
            dt = self._dt
            p = self.params
            pred, A = interval_sensitivity(self._x_prev, u, dt, p, self._THETA, 1e-6,
                                           max(1, round(0.005 / dt)))
            r = x - pred
            if np.all(np.isfinite(A)) and np.all(np.isfinite(r)):
                WA = A * self._wres[:, None]
                self._info = self._info + A.T @ WA
                step = np.linalg.solve(self._info, WA.T @ r)
                theta = p[self._THETA] + step
                nom = self._nominal_params[self._THETA]
                lim = 4.0 * self._prior_sd
                theta = np.clip(theta, nom - lim, nom + lim)
                new = p.copy()
                new[self._THETA] = theta
                if new[dp.MASS] > 0.0 and np.all(np.isfinite(new)):
                    self.params = new
                    self.force = new[dp.FORCE].copy()
        self._x_prev = x.copy()
        self._u_sent = []

    def _replan(self, time: float, x: np.ndarray) -> tuple[DecisionStatus, int, float, str]:
        self._observe_state(time, x)
        assert self.plan is not None
        if self.plan.remaining(time) <= self.freeze_time:
            return S.FROZEN | S.PREDICTED, 0, math.nan, ""
        return self._correct(time, x)

    def _correct(self, time: float, x: np.ndarray) -> tuple[DecisionStatus, int, float, str]:
        raise NotImplementedError


class ReplanController(_Estimating):
    """The closed loop: the plan corrected at every measurement (minimum deviation).

    Parameters
    ----------
    seed, freeze_time, estimate, mass_prior, force_prior, attach_prior, residual_sigma
        As for the base classes.
    tf_weight
        Weight of the arrival-time change against the tension changes in the deviation
        ``sum_k d_k |du_k|^2 + tf_weight dT^2`` [N^2 s / s^2] (``d_k``: interval durations).
    penalty
        Penalty of the linearised end-state error in the correction's quadratic programs
        [N^2 s per m^2] (:func:`castopt.core.davide_replan.box_qp`).
    ctol
        End-state tolerance of the correction [m, m/s].
    max_iter, qp_iter
        Gauss-Newton and dual-Newton iteration limits.
    max_delay, max_delay_fraction
        Largest postponement of the arrival by one correction: ``max(max_delay,
        max_delay_fraction * time to the arrival)`` [s] (``inf``: none). Late in the flight
        the minimum-time program brakes with its cables saturated, and a goal that moved by a
        millimetre is reached at once only by arriving later; bounded, the correction
        compromises (``stalled``) and the next decisions finish the job.
    stall_delay_fraction
        Largest postponement of the arrival by a compromise (a correction that does not
        reach the goal, ``stalled``): ``max(max_delay, stall_delay_fraction * time to the
        arrival)`` [s], at most the bound above. A compromise is made again at the next
        decision; allowed the full bound (0.02), the compromises of successive decisions each
        took it and ratcheted the arrival later; at 0.01, a scenario of the tests (wind, model
        error, a moving target) stalled at 9 decisions in a row and passed 46 mm from the target
        (1.4 mm at 0.0125-0.03): 0.015 between the two.
    arrival_pull
        The correction's reference arrival is ``arrival_pull`` of the time left earlier than
        the plan's (the tension reference stays the plan's): without it the minimum-deviation
        correction keeps the arrival at the plan's, and a plant lighter than the nominal
        model, which could arrive earlier, never does. Each decision moves the arrival
        earlier only as far as the tensions' deviation from the plan is worth it; a plant
        that cannot is held by the goal. When the pulled correction does not reach the goal
        (``stalled``, iteration limit), the correction is made again with the plan's own
        arrival as the reference, and a compromise is judged against the plan's end-state
        error (not the pulled reference's): a pulled compromise would trade the end state for
        the pull and, decision after decision, ratchet the arrival later.
    **kwargs
        Filter and aim options (:class:`DavideControllerBase`).

    A correction that cannot reach the goal in full (the goal out of the plan's reach in its
    linearisation: ``stalled``) is kept when it lowers the plan's end-state error, with the
    status ``stalled``; otherwise the last plan holds (``solve_failed_hold``).
    """

    name = "closed_loop"

    def __init__(self, seed: TableSeed, *, tf_weight: float = 1e5, penalty: float = 1e10,
                 ctol: float = 1e-6, max_iter: int = 10, qp_iter: int = 50,
                 max_delay: float = 0.005, max_delay_fraction: float = 0.02,
                 arrival_pull: float = 0.01, stall_delay_fraction: float = 0.015,
                 **kwargs: Any) -> None:
        super().__init__(seed, **kwargs)
        self.stall_delay_fraction = _check("stall_delay_fraction", stall_delay_fraction, 0.0,
                                           10.0, "")
        self.arrival_pull = _check("arrival_pull", arrival_pull, 0.0, 0.5, "")
        self.max_delay_fraction = _check("max_delay_fraction", max_delay_fraction, 0.0, 10.0,
                                         "")
        self.max_delay = math.inf if max_delay == math.inf else _check(
            "max_delay", max_delay, 0.0, 10.0, "s")
        self.tf_weight = _check("tf_weight", tf_weight, 0.0, 1e12, "N^2/s")
        self.penalty = _check("penalty", penalty, 1.0, 1e14, "")
        self.ctol = _check("ctol", ctol, 1e-14, 1e-2, "")
        self.max_iter = int(_check("max_iter", max_iter, 1, 1000, ""))
        self.qp_iter = int(_check("qp_iter", qp_iter, 1, 10000, ""))

    def _correct(self, time: float, x: np.ndarray) -> tuple[DecisionStatus, int, float, str]:
        from castopt.core.davide_replan import tail_end

        g = self.geom
        plan = self.plan
        assert plan is not None
        attach = self.model_attach
        m = self.model_mass
        iters, defect, detail = 0, math.nan, ""
        status = S.NONE
        for _ in range(self.passes):
            tl = plan.tail(time)
            if tl is None:
                break
            k0, w, zplan = tl
            aim, vel = self._goal_of(plan.arrival)
            goal = np.r_[aim, vel]
            M = len(w)
            h = zplan[-1]
            wt = np.r_[np.repeat(w * h, 3), self.tf_weight * float(np.sum(w)) ** 2]
            lo = np.r_[np.zeros(3 * M), 1e-4]
            delay = max(self.max_delay, self.max_delay_fraction * plan.remaining(time))
            hi = np.r_[np.full(3 * M, self.u_max), min(4.0 * h, h + delay / float(np.sum(w)))]
            # the reference arrival earlier than the plan's (the pull) while the pulled
            # correction reaches the goal; when it does not, the plan itself is the reference
            # (a pulled compromise would trade the end state for the pull and, repeated,
            # ratchet the arrival later)
            pulls = (self.arrival_pull, 0.0) if self.arrival_pull else (0.0,)
            for pull in pulls:
                zref = zplan.copy()
                zref[-1] = h * (1.0 - pull)
                z, st, it, defect = replan(zref, wt, lo, hi, goal, w, 1, x, attach, m, g.g,
                                           self.force, self.penalty, self.ctol,
                                           self.max_iter, self.qp_iter)
                iters += int(it)
                if st == RP_CONVERGED:
                    break
            stall_hi = h + max(self.max_delay, self.stall_delay_fraction
                               * plan.remaining(time)) / float(np.sum(w))
            if st != RP_CONVERGED and z[-1] > min(stall_hi, hi[-1]):
                # a compromise postpones the arrival by at most stall_delay_fraction of the
                # time left: repeated at every decision, it would ratchet the arrival later
                hi[-1] = min(stall_hi, hi[-1])
                zref = zplan.copy()
                z, st, it, defect = replan(zref, wt, lo, hi, goal, w, 1, x, attach, m, g.g,
                                           self.force, self.penalty, self.ctol,
                                           self.max_iter, self.qp_iter)
                iters += int(it)
            if st != RP_CONVERGED:
                J = np.zeros((6, len(zplan)))
                ref = tail_end(np.clip(zplan, lo, hi), w, 1, x, attach, m, g.g, self.force, J,
                               False)
                before = float(np.max(np.abs(ref - goal)))
                detail = (f"correction: {_RP_WORDS.get(int(st), st)}, end-state defect "
                          f"{defect:.3g} (plan kept: {before:.3g})")
                if st in (RP_STALLED, RP_ITERATION_LIMIT, RP_QP_FAILED) and defect < before:
                    plan = plan.with_tail(time, k0, w, z, goal)
                    status = S.STALLED
                break
            before = plan.arrival
            plan = plan.with_tail(time, k0, w, z, goal)
            status = S.SOLVED
            if abs(plan.arrival - before) * float(np.linalg.norm(vel)) <= self.aim_tol:
                break
        if status:
            self.plan = plan
            return status | S.PREDICTED, iters, float(defect), detail
        self.failures += 1
        return S.SOLVE_FAILED_HOLD | S.PREDICTED, iters, float(defect), detail


class ResolveController(_Estimating):
    """The reference: the minimum-time NLP re-solved by IPOPT at every measurement.

    Parameters
    ----------
    seed, freeze_time, estimate, mass_prior, force_prior, attach_prior, residual_sigma
        As for the base classes.
    tol
        IPOPT ``tol`` and ``constr_viol_tol`` (the terminal accuracy) [m, m/s].
    max_iter
        IPOPT iteration limit.
    **kwargs
        Filter and aim options (:class:`DavideControllerBase`).
    """

    name = "resolve"

    def __init__(self, seed: TableSeed, *, tol: float = 1e-8, max_iter: int = 200,
                 **kwargs: Any) -> None:  # noqa: D107
        from castopt.online.davide_resolve import shared_nlp

        super().__init__(seed, **kwargs)
        self.nlp = shared_nlp(self.geom, self.N, float(_check("tol", tol, 1e-14, 1e-2, "")),
                              int(_check("max_iter", max_iter, 1, 10000, "")))

    def _correct(self, time: float, x: np.ndarray) -> tuple[DecisionStatus, int, float, str]:
        plan = self.plan
        assert plan is not None
        aim, vel = self._goal_of(plan.arrival)
        goal = np.r_[aim, vel]
        res = self.nlp.solve(x, goal, self.model_attach, self.force, plan, time,
                             self.model_mass)
        if res.success:
            self.plan = Plan(time, res.tf / self.N, np.clip(res.u, 0.0, self.u_max),
                             plan.alpha0, goal, plan.version + 1)
            return S.SOLVED | S.PREDICTED, res.iterations, res.defect, ""
        self.failures += 1
        return (S.SOLVE_FAILED_HOLD | S.PREDICTED, res.iterations, res.defect,
                f"IPOPT: {res.return_status}")


def make_controller(name: str, seed: TableSeed, **options: Any) -> DavideControllerBase:
    """A DAVIDE controller by CLI name (:data:`CONTROLLERS`).

    Raises
    ------
    ParameterError
        An unknown name.
    """
    classes = {"closed_loop": ReplanController, "open_loop": OpenLoopController,
               "resolve": ResolveController}
    if name not in classes:
        raise ParameterError("--controller", f"unknown controller {name!r}; expected one of "
                             f"{', '.join(CONTROLLERS)}")
    return classes[name](seed, **options)
