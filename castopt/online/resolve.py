"""The reference online solve: the constant-tension Problem 10 re-solved with CasADi/IPOPT.

Decision variables ``w = (u, tf)``; NLP parameters the start state ``xi`` (4), the departure point
``H`` (2) and the target (2). Single shooting: ``n_steps`` RK4 steps of ``tf / n_steps`` of the
flight ``p'' = -g e_y - (u/m) (p - H)/|p - H|`` (Eq. 9 corrected); cost ``|p(tf) - p_t|^2``;
constraints ``0 <= u <= u_max``, ``tf_min <= tf <= horizon``, ``y(tf) >= y_ground``. With a free
``tf`` the optimum is the closest approach of the flight above the ground, the definition shared
with :mod:`castopt.core.planar_tether`. The NLP is built once and re-solved, warm-started from the
previous solution (or from the lean kernel's scan at the first call).

This is the slow baseline of the benchmark and the third controller of the Monte-Carlo study; the
core's multiple-shooting form (:class:`castopt.models.planar_steering.PlanarSteering`, ~0.2 s a
solve here) gives the same tension but is too slow for 1000 closed-loop trials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np


@dataclass
class ResolveResult:
    """One re-solve: tension, terminal time and point, IPOPT's word, iterations, success."""

    u: float
    tf: float
    point: np.ndarray
    return_status: str
    iterations: int
    success: bool


class ConstantTensionNLP:
    """The constant-tension Problem 10 as a 2-variable NLP, built once.

    Parameters
    ----------
    m, g, y_ground, u_max
        Flight model and tension bound.
    n_steps
        RK4 steps of the single-shooting flight.
    horizon, tf_min
        Bounds of the terminal time [s].
    tol, max_iter
        IPOPT settings.
    """

    def __init__(self, m: float, g: float, y_ground: float, u_max: float, n_steps: int = 60,
                 horizon: float = 3.0, tf_min: float = 1e-3, tol: float = 1e-12,
                 max_iter: int = 100, hessian: str = "exact",
                 mu_init: float = 1e-5, ground_constraint: bool = False) -> None:
        self.m, self.g, self.y_ground, self.u_max = m, g, y_ground, u_max
        self.horizon, self.tf_min = horizon, tf_min
        w = ca.SX.sym("w", 2)
        p = ca.SX.sym("p", 8)
        u, tf = w[0], w[1]
        H, tgt = p[4:6], p[6:8]
        x = p[0:4]
        h = tf / n_steps

        def f(s: ca.SX) -> ca.SX:
            d = s[0:2] - H
            r = ca.sqrt(ca.dot(d, d))
            return ca.vertcat(s[2], s[3], -(u / m) * d[0] / r, -g - (u / m) * d[1] / r)

        for _ in range(n_steps):
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            k4 = f(x + h * k3)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        e = x[0:2] - tgt
        self._end = ca.Function("end", [w, p], [x])
        self.ground_constraint = ground_constraint
        nlp = {"x": w, "p": p, "f": ca.dot(e, e)}
        if ground_constraint:
            nlp["g"] = x[1] - y_ground
        self.solver = ca.nlpsol("resolve", "ipopt", nlp, {
            "ipopt.tol": tol, "ipopt.max_iter": max_iter, "ipopt.print_level": 0,
            "ipopt.sb": "yes", "print_time": False, "ipopt.acceptable_iter": 0,
            "ipopt.hessian_approximation": hessian, "ipopt.mu_init": mu_init,
            "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_strategy": "monotone"})
        self.lbx = [0.0, tf_min]
        self.ubx = [u_max, horizon]

    def solve(self, xi: np.ndarray, H: np.ndarray, target: np.ndarray, u0: float,
              tf0: float) -> ResolveResult:
        """Solve from the guess ``(u0, tf0)``; never raises on a failed solve."""
        p = np.concatenate([np.asarray(xi, float), np.asarray(H, float),
                            np.asarray(target, float)])
        w0 = [min(max(u0, 0.0), self.u_max), min(max(tf0, self.tf_min), self.horizon)]
        kw = {"lbg": 0.0, "ubg": math.inf} if self.ground_constraint else {}
        sol = self.solver(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, **kw)
        st = self.solver.stats()
        w = np.asarray(sol["x"]).reshape(-1)
        end = np.asarray(self._end(w, p)).reshape(-1)
        return ResolveResult(float(w[0]), float(w[1]), end[0:2], str(st["return_status"]),
                             int(st["iter_count"]), bool(st["success"]))


@lru_cache(maxsize=8)
def shared_nlp(m: float, g: float, y_ground: float, u_max: float, n_steps: int = 60,
               horizon: float = 3.0) -> ConstantTensionNLP:
    """One :class:`ConstantTensionNLP` per process and setting (built once, re-solved)."""
    return ConstantTensionNLP(m, g, y_ground, u_max, n_steps=n_steps, horizon=horizon)
