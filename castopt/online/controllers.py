"""Online steering controllers with one interface: ``step(time, state, measurement) -> command``.

``state`` is the measured joint state of the planar manipulator ``(q1, q2, q3, q1d, q2d, q3d)``;
``measurement`` the latest :class:`~castopt.sim.planar_control.TargetMeasurement` or None; the
command a :class:`~castopt.sim.planar_control.SteeringCommand` (a tension in ``[0, u_max]`` or the
brake). Every controller recomputes only when a *new* measurement arrives (a new ``stamp``) and
holds its command in between (``hold_until = inf``: the simulator calls it again at the next
frame). Each keeps ``status`` (a short word) and ``history`` (one :class:`StepRecord` per
decision).

- :class:`ImpulseController` -- Sec. II-B-1: free unwinding, brake at the braking time (Eq. 8
  corrected, :func:`castopt.analytic.ballistic.braking_time_kernel`).
- :class:`VariationalController` -- Sec. II-B-2: nominal constant tension from the table, the
  convex variational correction, Gauss-Newton refinement on the flight model while the budget
  lasts (:func:`castopt.core.online.variational_step`).
- :class:`ResolveController` -- the reference: the constant-tension problem re-solved by
  CasADi/IPOPT at each measurement (:mod:`castopt.online.resolve`).

A non-finite measurement (or state) never reaches the numerics: the last command is held and the
status says ``measurement_nan_hold``.
"""

from __future__ import annotations

import functools
import math
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np

from castopt.analytic.ballistic import braking_time_kernel
from castopt.core import online as ok
from castopt.core import planar_manipulator as pm
from castopt.online.table import NominalTable
from castopt.sim.planar_control import SteeringCommand, TargetMeasurement

BRAKE = SteeringCommand(0.0, True, math.inf)


@dataclass(frozen=True)
class StepRecord:
    """One decision: time, target used, tension (NaN for the brake law), status, compute time."""

    time: float
    target: tuple[float, float]
    tension: float
    status: str
    compute_s: float
    extra: tuple[float, ...] = ()


_STATUS_WORDS = (
    (ok.ST_NO_ENTRY, "no_valid_entry_fallback"),
    (ok.ST_CONVERGED, "refined_converged"),
    (ok.ST_BUDGET, "refined_budget_ended"),
    (ok.ST_CLIPPED, "at_bound"),
    (ok.ST_NONFINITE, "nonfinite_kept_last"),
    (ok.ST_FLIGHT_FAIL, "flight_not_evaluable"),
    (ok.ST_STALLED, "refined_stalled"),
)


@functools.lru_cache(maxsize=512)
def status_words(bits: int) -> str:
    """Readable status of :func:`castopt.core.online.variational_step` bits."""
    words = []
    if bits & ok.ST_OUTSIDE:
        words.append("outside_table_bounded_solve_from_nearest_entry")
    elif bits & ok.ST_TABLE:
        words.append("table")
    words += [word for bit, word in _STATUS_WORDS if bits & bit]
    return "+".join(words) or "none"


def _finite_measurement(meas: TargetMeasurement | None) -> bool:
    return meas is not None and all(math.isfinite(v) for v in meas.position)


class _Base:
    """Shared bookkeeping: new-measurement detection, NaN hold, history."""

    def __init__(self, P: np.ndarray, u_max: float) -> None:
        self.P = np.ascontiguousarray(P, dtype=float)
        self.u_max = float(u_max)
        self.u_last = 0.0
        self.last_stamp = -math.inf
        self.status = "waiting"
        self.history: list[StepRecord] = []
        self.nan_holds = 0

    def _new(self, meas: TargetMeasurement | None) -> bool:
        return meas is not None and meas.stamp != self.last_stamp

    def _hold(self, time: float, meas: TargetMeasurement | None, status: str) -> None:
        """Keep the last command: this measurement (or the state) cannot be used."""
        self.status = status
        self.nan_holds += 1
        pos = meas.position if meas is not None else (math.nan, math.nan)
        self.history.append(StepRecord(time, tuple(pos), self.u_last, self.status, 0.0))

    def step(self, time: float, state: np.ndarray,
             measurement: TargetMeasurement | None) -> SteeringCommand:
        """The command for this control period.

        A new, finite measurement (and a finite state) leads to one decision
        (:meth:`_decide`, recorded in ``history`` with its compute time); otherwise the last
        decision holds (:meth:`_command`).
        """
        if not self._finished() and self._new(measurement):
            self.last_stamp = measurement.stamp
            if not _finite_measurement(measurement):
                self._hold(time, measurement, "measurement_nan_hold")
            else:
                t0 = _time.perf_counter()
                x = state if isinstance(state, np.ndarray) and state.dtype == np.float64 \
                    else np.asarray(state, dtype=float)
                finite, xe, ye, vx, vy, hx, hy = pm.flight_state(x, self.P)
                if not finite:
                    self._hold(time, measurement, "state_nan_hold")
                else:
                    target, tension, extra = self._decide(time, (xe, ye, vx, vy), hx, hy,
                                                          measurement)
                    self.history.append(StepRecord(time, target, tension, self.status,
                                                   _time.perf_counter() - t0, extra))
        return self._command(time)

    def _finished(self) -> bool:
        """True when no measurement changes the command any more."""
        return False

    def _decide(self, time: float, xi: tuple[float, ...], hx: float, hy: float,
                meas: TargetMeasurement) -> tuple[tuple[float, float], float, tuple]:
        """Decide on a new measurement; return ``(target used, tension, extra record)``."""
        raise NotImplementedError

    def _command(self, time: float) -> SteeringCommand:
        """The held command: the last tension."""
        return SteeringCommand(self.u_last, False, math.inf)

    def _ground_target(self, meas: TargetMeasurement) -> tuple[float, float]:
        tx, ty = meas.position
        return tx, max(ty, self.y_ground)  # a measured target below the ground is on it


class ImpulseController(_Base):
    """Impulse-based steering: tension 0, then the brake at the braking time of the latest
    measurement (recomputed at each new one; a NaN measurement keeps the schedule).

    Parameters
    ----------
    P
        Model parameter vector of the controller (``castopt.core.planar_manipulator``).
    dt
        Control period [s]; the brake engages at the period nearest ``t_b``.
    """

    name = "impulse"

    def __init__(self, P: np.ndarray, dt: float, u_max: float = 10.0) -> None:
        super().__init__(P, u_max)
        self.dt = float(dt)
        self.brake_at = math.nan
        self.braked = False

    def _finished(self) -> bool:
        return self.braked

    def _decide(self, time: float, xi: tuple[float, ...], hx: float, hy: float,
                meas: TargetMeasurement) -> tuple[tuple[float, float], float, tuple]:
        tx, ty = meas.position
        R = math.hypot(hx - tx, hy - ty)
        tb = braking_time_kernel(xi[0], xi[1], xi[2], xi[3], hx, hy, R, self.P[pm.GRAV])
        if math.isnan(tb):
            self.status = "no_braking_time_hold_schedule"
        else:
            self.status = "scheduled"
            self.brake_at = time + tb
        return (tx, ty), 0.0, (self.brake_at,)

    def _command(self, time: float) -> SteeringCommand:
        """Tension 0 until the braking time, then the brake (held)."""
        if self.braked:
            return BRAKE
        if math.isfinite(self.brake_at) and self.brake_at - time < 0.5 * self.dt:
            self.braked = True
            self.status = "braked"
            return BRAKE
        return SteeringCommand(0.0, False, self.brake_at if math.isfinite(self.brake_at)
                               else math.inf)


class _Setting:
    """A controller setting kept in the kernel's constants: assigning it later takes effect."""

    def __init__(self, index: int, cast: type) -> None:
        self.index, self.cast = index, cast

    def __set_name__(self, owner: type, name: str) -> None:
        self.attr = f"_{name}"

    def __get__(self, obj: Any, objtype: Any = None) -> Any:
        return self if obj is None else getattr(obj, self.attr)

    def __set__(self, obj: Any, value: Any) -> None:
        v = self.cast(value)
        setattr(obj, self.attr, v)
        tab = obj.__dict__.get("tab_f")
        if tab is not None:
            tab[self.index] = v


class VariationalController(_Base):
    """Table nominal + variational correction + Newton refinement (Sec. II-B-2).

    Parameters
    ----------
    P
        Controller's model parameters (``m3``, ``g``, geometry).
    table
        The :class:`~castopt.online.table.NominalTable` (its ``source``, kept as
        ``table_source``, says which lookup-table file it was read from and whether that file
        was the committed ``lut/planar_online.h5``, a cached one or built in this process).
    u_max
        Tension bound [N].
    budget_steps
        RK4 steps (event sub-steps included) the Gauss-Newton refinement may spend inside the
        table's domain ("while time allows"; the default, 320, is about 13 flights of 0.6 s
        with 32 ms steps; most steps converge after two); ``0`` = table + correction only.
    outside_budget_steps
        The same outside the domain (the bounded solve from the nearest entry).
    h
        RK4 step of the refinement flights [s].
    horizon
        Largest remaining flight time [s].
    tol_x
        The refinement stops when its next step moves the terminal point by less [m].
    lead
        Aim at the target extrapolated by its measured velocity to the predicted arrival
        (``False``: the measured position, as in the paper).

    The settings ``u_max``, ``budget_steps``, ``outside_budget_steps``, ``h``, ``horizon`` and
    ``tol_x`` live in the kernel's packed constants (``tab_f``); assigning them later takes
    effect at the next step. The table is fixed at construction.
    """

    name = "variational"
    u_max = _Setting(ok.CFG_U_MAX, float)
    budget_steps = _Setting(ok.CFG_BUDGET, int)
    outside_budget_steps = _Setting(ok.CFG_OUTSIDE_BUDGET, int)
    h = _Setting(ok.CFG_H, float)
    horizon = _Setting(ok.CFG_HORIZON, float)
    tol_x = _Setting(ok.CFG_TOL_X, float)

    def __init__(self, P: np.ndarray, table: NominalTable, u_max: float = 10.0,
                 budget_steps: int = 320, outside_budget_steps: int = 600, h: float = 0.032,
                 horizon: float = 2.0, tol_x: float = 1e-5, lead: bool = False) -> None:
        super().__init__(P, u_max)
        self._table = table
        #: Where the nominal table came from (lookup-table file, cached or built in-process).
        self.table_source = table.source
        self.m = float(self.P[pm.M3])
        self.g = float(self.P[pm.GRAV])
        self.y_ground = float(table.meta.get("y_ground", 0.0))
        self.budget_steps = int(budget_steps)
        self.outside_budget_steps = int(outside_budget_steps)
        self.h = float(h)
        self.horizon = float(horizon)
        self.tol_x = float(tol_x)
        self.lead = bool(lead)
        self.t_throw = math.nan
        self.x0_hat = math.nan
        self._nhx = self._nhy = 0.0
        cfg = ok.make_cfg(self.m, self.g, self.y_ground, self.horizon, self.h, self.u_max,
                          self.budget_steps, self.outside_budget_steps, self.tol_x)
        self.tab_f, self.tab_i = ok.pack_table(table.axes_flat, table.offsets, table.sizes,
                                               table.values, table.valid, cfg)
        #: The kernel's constants (a view of ``tab_f``).
        self.cfg = self.tab_f[:ok.CFG_SIZE]
        self.work = np.empty(ok.WORK_SIZE)
        self.work_i = np.zeros(3, dtype=np.int64)
        #: The last step's details (a view of the work array; see ``variational_step``).
        self.out = self.work[ok.W_OUT:ok.W_OUT + 12]
        self.prev_meas: TargetMeasurement | None = None
        self.tf_pred = math.nan

    def start(self, time: float, xi: np.ndarray, H: tuple[float, float]) -> None:
        """Register the throw: its time and the nearest nominal throw of the table."""
        rel = np.array([xi[0] - H[0], xi[1] - H[1], xi[2], xi[3]])
        x0, H_nom = self.table.match_throw(rel)
        self.set_throw(time, x0, H_nom)

    def solve(self, time: float, xi: Any, hx: float, hy: float, tx: float,
              ty: float) -> tuple[float, int]:
        """One variational step from a flight state (the arrays form of :meth:`step`).

        ``xi`` is the flight state ``(x, y, xd, yd)``; the result is ``(tension, status
        bits)`` with the details in ``out`` (see :func:`castopt.core.online.variational_step`).
        """
        bits = ok.variational_step(self.tab_f, self.tab_i, xi[0], xi[1], xi[2], xi[3],
                                   self.x0_hat, time - self.t_throw, hx, hy, self._nhx,
                                   self._nhy, tx, ty, self.u_last, self.work, self.work_i)
        return self.work[0], bits

    @property
    def table(self) -> NominalTable:
        """The nominal table (fixed at construction)."""
        return self._table

    @property
    def H_nom(self) -> np.ndarray:  # noqa: N802 - the paper's H (departure point)
        """Departure point of the matched nominal throw."""
        return np.array([self._nhx, self._nhy])

    @H_nom.setter
    def H_nom(self, value: Any) -> None:  # noqa: N802
        self._nhx, self._nhy = float(value[0]), float(value[1])

    def set_throw(self, time: float, x0: float, H_nom: tuple[float, float]) -> None:
        """Set the throw's time, its table coordinate ``x0`` and the nominal departure point."""
        self.t_throw = float(time)
        self.x0_hat = float(x0)
        self.H_nom = H_nom

    def _decide(self, time: float, xi: tuple[float, ...], hx: float, hy: float,
                meas: TargetMeasurement) -> tuple[tuple[float, float], float, tuple]:
        if not math.isfinite(self.t_throw):
            self.start(time, xi, (hx, hy))
        tx, ty = self._aim(time, meas)
        u, bits = self.solve(time, xi, hx, hy, tx, ty)
        self.u_last = u = float(u)
        self.status = status_words(bits)
        self.tf_pred = float(self.out[5])
        self.prev_meas = meas
        return (tx, ty), u, (float(self.out[1]), float(self.out[2]), float(self.out[9]),
                             float(self.out[7]))

    def _aim(self, time: float, meas: TargetMeasurement) -> tuple[float, float]:
        tx, ty = self._ground_target(meas)
        prev = self.prev_meas
        if self.lead and prev is not None and meas.stamp > prev.stamp and \
                math.isfinite(self.tf_pred) and _finite_measurement(prev):
            dt = meas.stamp - prev.stamp
            vx = (tx - prev.position[0]) / dt
            lead = (time - meas.stamp) + self.tf_pred
            return tx + vx * lead, ty
        return tx, ty


class ResolveController(_Base):
    """The reference: the constant-tension problem re-solved by CasADi/IPOPT per measurement.

    The first solve starts from the lean kernel's global scan; later ones from the previous
    solution. A failed solve holds the last command (status says ``solve_failed_hold`` and
    IPOPT's word).
    """

    name = "resolve"

    def __init__(self, P: np.ndarray, u_max: float = 10.0, y_ground: float = 0.0,
                 n_steps: int = 60, horizon: float = 2.0) -> None:
        from castopt.online.resolve import shared_nlp

        super().__init__(P, u_max)
        self.m = float(self.P[pm.M3])
        self.g = float(self.P[pm.GRAV])
        self.y_ground = float(y_ground)
        self.horizon = float(horizon)
        self.nlp = shared_nlp(self.m, self.g, self.y_ground, self.u_max, n_steps, self.horizon)
        self.tf_last = math.nan
        self.t_last = math.nan
        self.failures = 0

    def solve(self, time: float, xi: np.ndarray, hx: float, hy: float, tx: float,
              ty: float) -> tuple[float, str]:
        """One re-solve from a flight state (the arrays form of :meth:`step`)."""
        from castopt.online.table import optimal_tension

        if math.isfinite(self.tf_last):
            u0, tf0 = self.u_last, max(1e-3, self.tf_last - (time - self.t_last))
        else:
            u0, fl = optimal_tension(xi, np.array([hx, hy]), (tx, ty), self.m, self.g,
                                     self.y_ground, self.u_max, self.horizon, 4e-3, n_scan=21)
            tf0 = fl[4] if math.isfinite(fl[4]) else 0.5 * self.horizon
            u0 = u0 if math.isfinite(u0) else 0.0
        res = self.nlp.solve(xi, np.array([hx, hy]), np.array([tx, ty]), u0, tf0)
        if res.success and math.isfinite(res.u):
            self.tf_last, self.t_last = res.tf, time
            return min(max(res.u, 0.0), self.u_max), "solved"
        self.failures += 1
        return self.u_last, f"solve_failed_hold ({res.return_status})"

    def _decide(self, time: float, xi: tuple[float, ...], hx: float, hy: float,
                meas: TargetMeasurement) -> tuple[tuple[float, float], float, tuple]:
        tx, ty = self._ground_target(meas)
        u, self.status = self.solve(time, xi, hx, hy, tx, ty)
        self.u_last = u
        return (tx, ty), u, ()


def make_controller(name: str, P: np.ndarray, dt: float, values: dict[str, Any],
                    table: NominalTable | None = None, table_path: Any = None,
                    **options: Any) -> Any:
    """A controller by CLI name (``impulse``, ``variational``, ``resolve``).

    The variational controller takes ``table``, or the lookup table at ``table_path`` (loaded
    with the digest check against ``values``), or by default the table
    :func:`castopt.online.table.default_table` finds or builds for ``values``
    (``lut/planar_online.h5``); its ``table_source`` says which.
    """
    from castopt.errors import ParameterError

    u_max = float(values["steering"]["u_max"])
    if name == "impulse":
        return ImpulseController(P, dt, u_max)
    if name == "variational":
        if table is None:
            from castopt.online.table import default_table

            table = default_table(values, path=table_path)
        return VariationalController(P, table, u_max, **options)
    if name == "resolve":
        return ResolveController(P, u_max, **options)
    raise ParameterError("--controller", f"unknown controller {name!r}; expected impulse, "
                         "variational or resolve")


def default_cache_path() -> Any:
    """Directory of nominal tables built in-process (``$CASTOPT_CACHE`` or
    ``~/.cache/castopt``; see :func:`castopt.online.table.resolve_table`)."""
    from castopt.online.table import cache_dir

    return cache_dir()
