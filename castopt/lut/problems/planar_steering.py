"""The planar-steering table (Sec. II-B, Problem 10, constant-tension online form).

The online solver re-solves Problem 10 at each measurement from the *current* state ``xi`` for
the *current* target ``p_t`` and needs a good initial tension and the sensitivities of the
terminal point. A table over the full ``(xi, p_t)`` space would be 6-dimensional; it is reduced
to 3 axes by the physics of the flight and of the task:

* **states the flight visits** — from the fixed throw ``xi0`` (problem file, ``[throw]``), under
  the tensions ``u in [0, u_max]`` the online loop applies, the state after an elapsed time
  ``tau`` is (to first order in the tension variations) the state reached by holding one tension
  ``u_h`` since the release: the reachable states form the 2-parameter family
  ``xi(tau; u_h)``. Axes ``elapsed`` [s] and ``tension_held`` [N]; the stored ``state`` and the
  stored ``dpoint_dstate`` correct for the actual state's distance from that family.
* **targets on the ground** — ``y_t = y_ground`` leaves one coordinate. Because the tether can
  only pull back towards ``H``, the farthest reachable ground point is the free-flight landing
  point ``x_free(xi)`` (closed form, ERRATA B1); targets are indexed by their offset from it,
  ``target_offset = x_t - x_free(xi) <= 0`` [m]. This keeps every grid row inside (or at the
  edge of) the reachable interval whatever the state, so few points are unreachable.

Per point: the optimal constant tension, the remaining time to the closest approach, the
terminal point and miss, the trajectory (shooting nodes, uniform in time), and the numba
kernel's sensitivities of the terminal point and time to the tension and to the state.
Unreachable targets are stored with status ``unreachable`` and never interpolated.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from castopt.lut.adapters import BatchWorker, PointResult, TableAdapter
from castopt.lut.schema import FieldSpec
from castopt.ocp.status import SolveStatus
from castopt.params import Field


def grid_point(elapsed: float, tension_held: float, state: Any, target_x: float,
               g: float = 9.81, y_ground: float = 0.0) -> np.ndarray:
    """Grid coordinates of an online query: the target offset from the free-flight landing.

    ``state`` is the current ``(x, y, xd, yd)``; ``elapsed`` and ``tension_held`` (the mean
    tension applied since the release) locate it on the table's family of visited states.
    """
    from castopt.analytic.ballistic import landing_point

    x_free = float(landing_point(np.asarray(state, dtype=float), g=g, y_ground=y_ground))
    return np.array([float(elapsed), float(tension_held), float(target_x) - x_free])


class PlanarSteeringTable(TableAdapter):
    """Adapter of the ``planar_steering`` problem, constant-tension form."""

    name = "planar_steering"
    version = 1
    problem_kinds = ("planar_steering",)
    AXES = ("elapsed", "tension_held", "target_offset")
    OPTIONS: ClassVar[dict[str, Field]] = {
        "state_dt": Field("float", 1e-3, lower=1e-5, upper=1e-2, unit="s",
                          doc="RK4 step of the flight that generates the visited states"),
    }

    def check_grid(self) -> None:
        from castopt.errors import ParameterError

        el, uh, off = (a.array() for a in self.axes)
        if el[0] < 0:
            raise ParameterError("grid.elapsed", "must be >= 0 s (time since the release)")
        u_max = self.problem.values["model"]["u_max"]
        if uh[0] < 0 or uh[-1] > u_max:
            raise ParameterError("grid.tension_held", f"must lie in [0, u_max = {u_max}] N")
        if off[-1] > 0:
            raise ParameterError("grid.target_offset", "must be <= 0 m: the tether only pulls "
                                 "back, nothing beyond the free-flight landing is reachable")

    def own_fields(self) -> tuple[FieldSpec, ...]:
        n = int(self.problem.values["solver"]["N_constant"]) + 1
        return (
            FieldSpec("tension", (), "f8", "N", "optimal constant tension"),
            FieldSpec("state", (4,), "f8", "m, m, m/s, m/s",
                      "start state xi(elapsed; tension_held) of the re-solve"),
            FieldSpec("target", (2,), "f8", "m", "target position (on the ground)"),
            FieldSpec("free_landing_x", (), "f8", "m", "free-flight landing x from the state"),
            FieldSpec("point", (2,), "f8", "m", "terminal point p(tf)"),
            FieldSpec("miss", (), "f8", "m", "|p(tf) - p_t|"),
            FieldSpec("x", (n, 4), "f8", "m, m, m/s, m/s",
                      "states at the shooting nodes, uniform on [0, tf]"),
            FieldSpec("dpoint_du", (2,), "f8", "m/N", "d p(tf) / d u (numba kernel)"),
            FieldSpec("dpoint_dstate", (2, 4), "f8", "", "d p(tf) / d xi (numba kernel)"),
            FieldSpec("dtf_du", (), "f8", "s/N", "d tf / d u (numba kernel)"),
            FieldSpec("dtf_dstate", (4,), "f8", "", "d tf / d xi (numba kernel)"),
        )

    def attributes(self) -> dict[str, Any]:
        return {"form": "constant", "target_y": float(self.problem.values["model"]["y_ground"]),
                "query": "grid coordinates (elapsed, tension_held, target_x - x_free(state)); "
                         "see castopt.lut.problems.planar_steering.grid_point"}

    def make_worker(self) -> BatchWorker:
        return PlanarSteeringWorker(self)


class PlanarSteeringWorker(BatchWorker):
    """Builds the constant-tension NLP once; warm-starts along the target axis."""

    def __init__(self, adapter: PlanarSteeringTable) -> None:
        super().__init__(adapter)
        from castopt.models.planar_steering import PlanarSteering

        self.ps = PlanarSteering.from_file(adapter.problem)
        self.dt = adapter.options["state_dt"]
        self._states: dict[tuple[float, float], np.ndarray] = {}

    def visited_state(self, elapsed: float, tension_held: float) -> np.ndarray:
        """State after ``elapsed`` seconds of flight under the constant ``tension_held``."""
        from castopt.errors import ParameterError
        from castopt.models.planar_tether import simulate_flight

        key = (elapsed, tension_held)
        if key not in self._states:
            ps = self.ps
            if elapsed == 0.0:
                xi = ps.xi0.copy()
            else:
                tr = simulate_flight(ps.xi0, ps.H, [0.0, elapsed], [tension_held], ps.model,
                                     ps.u_max, dt=self.dt, rdot_tol=ps.rdot_tol)
                if tr.landed or not tr.regime.valid:
                    raise ParameterError("grid", f"no flight state at elapsed = {elapsed} s "
                                         f"with tension {tension_held} N: "
                                         f"{'landed' if tr.landed else tr.regime.message}")
                xi = tr.x[-1].copy()
            self._states[key] = xi
        return self._states[key]

    def solve_point(self, point: np.ndarray, warm: Any | None) -> PointResult:
        from castopt.analytic.ballistic import landing_point

        ps = self.ps
        xi = self.visited_state(float(point[0]), float(point[1]))
        x_free = float(landing_point(xi, g=ps.model.g, y_ground=ps.model.y_ground))
        target = np.array([x_free + float(point[2]), ps.model.y_ground])
        r = ps.solve(target, form="constant", state=xi, H=ps.H, guess=warm)
        res = PointResult(status=r.status, iterations=r.solution.iterations, state=xi,
                          target=target, free_landing_x=x_free)
        if r.status is SolveStatus.SUCCESS:
            u = float(r.tensions[0])
            ep = ps.endpoint(u, target, state=xi, H=ps.H)
            res.update(tension=u, tf=r.tf, point=r.point, miss=r.miss, x=r.solution.x,
                       dpoint_du=ep.dpoint_du, dpoint_dstate=ep.dpoint_dstate,
                       dtf_du=ep.dtf_du, dtf_dstate=ep.dtf_dstate)
            res.warm = r.solution
        return res
