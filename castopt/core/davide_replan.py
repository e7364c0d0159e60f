"""Minimum-deviation re-planning of a DAVIDE tension program from a measured state (numba).

The closed loop of :mod:`castopt.online.davide_controller` keeps a *plan*: a program of
:mod:`castopt.core.davide_sqp` (intervals of a common length ``h``, piecewise-constant tensions)
that ends at the goal state.  At a new measurement the part of the plan still ahead (its first
interval partly flown) is corrected so that, from the measured state, it reaches the (new) goal:

    min   1/2 sum_j w_j (z_j - zref_j)^2
    s.t.  x_end(z; x0) = goal,   lo <= z <= hi,

``zref`` being the plan itself (tensions and interval length).  This is a Gauss-Newton SQP: at
each iterate the end-state constraint is linearised (end state and Jacobian by
:func:`castopt.core.davide_sqp.program_end`) and the quadratic program above (diagonal metric,
six equality constraints, box) is solved exactly by a semismooth Newton method on its
six-dimensional dual (:func:`box_qp`): ``y(lam) = clip(zref - W^-1 J^T lam, lo, hi)``, Newton
steps on ``J y(lam) = b`` with a backtracking line search on the concave dual function.

Why not minimum time again: the plan is a minimum-time (bang-bang) program, whose tensions sit
on their bounds almost everywhere; the minimum-time problem of its tail from a perturbed state
needs a change of its active set at every perturbation (measured in ``docs/davide-closed-loop.md``:
the active-set SQP of :mod:`castopt.core.davide_sqp` stalls there).  The deviation problem is
strictly convex in the variables, always has the unsaturated directions (any tension may move
inwards from its bound) and the interval length (the arrival time) to correct with, and its
solution is unique and continuous in the data.

Statuses (``RP_*``): converged, iteration limit, dual QP did not converge (the linearised goal
is out of the box's reach), non-finite values.
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.davide_plant import clip_tensions, plant_rhs
from castopt.core.jit import jit

RP_CONVERGED = 0
RP_ITERATION_LIMIT = 1
RP_QP_FAILED = 2
RP_NOT_FINITE = 3
RP_STALLED = 4


@jit
def _dual_value(lam: np.ndarray, zref: np.ndarray, winv: np.ndarray, w: np.ndarray,
                J: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, rho: float,
                y: np.ndarray, F: np.ndarray) -> float:
    """``q(lam)``; fills ``y = y(lam)`` and ``F = J y - b - lam / rho`` (the gradient of
    ``q``)."""
    n = zref.shape[0]
    q = 0.0
    for j in range(n):
        s = 0.0
        for a in range(6):
            s += J[a, j] * lam[a]
        v = zref[j] - winv[j] * s
        if v < lo[j]:
            v = lo[j]
        elif v > hi[j]:
            v = hi[j]
        y[j] = v
        d = v - zref[j]
        q += 0.5 * w[j] * d * d
    for a in range(6):
        acc = -b[a]
        for j in range(n):
            acc += J[a, j] * y[j]
        q += lam[a] * acc - 0.5 * lam[a] * lam[a] / rho
        F[a] = acc - lam[a] / rho
    return q


@jit
def box_qp(zref: np.ndarray, w: np.ndarray, J: np.ndarray, b: np.ndarray, lo: np.ndarray,
           hi: np.ndarray, rho: float, lam: np.ndarray, tol: float, max_iter: int,
           y: np.ndarray) -> tuple:
    """``min 1/2 sum w_j (y_j - zref_j)^2 + rho/2 |J y - b|^2  s.t.  lo <= y <= hi``.

    ``J`` is 6 x n. The penalty ``rho`` makes the problem solvable whatever ``b`` (the
    constraint ``J y = b`` may be out of the box's reach); for a reachable ``b`` the residual
    is ``O(1/rho)``. Semismooth Newton on the dual (six multipliers ``lam = rho (J y - b)``,
    strictly concave dual), started from ``lam`` (updated in place); the solution is written
    to ``y``. Converged: the dual gradient within ``tol`` times ``max(1, |b|, |lam| / rho)``
    (the magnitude of its terms: large when ``b`` is far out of reach, and its rounding floor
    with them). Returns ``(converged, iterations, |gradient of the dual|_inf)``.
    """
    n = zref.shape[0]
    winv = np.empty(n)
    for j in range(n):
        winv[j] = 1.0 / w[j]
    F = np.empty(6)
    Ft = np.empty(6)
    yt = np.empty(n)
    lt = np.empty(6)
    H = np.empty((6, 6))
    q = _dual_value(lam, zref, winv, w, J, b, lo, hi, rho, y, F)
    res = 0.0
    it = 0
    for it in range(max_iter + 1):
        res = 0.0
        scale = 0.0
        for a in range(6):
            res = max(res, abs(F[a]))
            scale = max(scale, abs(b[a]), abs(lam[a]) / rho)
        if not math.isfinite(res):
            return False, it, res
        # relative to the terms the gradient is the difference of (b, lam / rho): far out of
        # reach they are large and the gradient's rounding floor with them
        if res <= tol * max(1.0, scale):
            return True, it, res
        if it == max_iter:
            break
        # H = J D W^-1 J^T over the unclipped variables (the negative dual Hessian)
        for a in range(6):
            for c in range(6):
                H[a, c] = 0.0
        for j in range(n):
            s = 0.0
            for a in range(6):
                s += J[a, j] * lam[a]
            v = zref[j] - winv[j] * s
            if lo[j] < v < hi[j]:
                for a in range(6):
                    ja = J[a, j] * winv[j]
                    for c in range(a, 6):
                        H[a, c] += ja * J[c, j]
        for a in range(6):
            for c in range(a):
                H[a, c] = H[c, a]
            H[a, a] += 1.0 / rho
        step = np.linalg.solve(H, F)
        slope = 0.0
        for a in range(6):
            slope += F[a] * step[a]
        t = 1.0
        accepted = False
        for _ in range(40):
            for a in range(6):
                lt[a] = lam[a] + t * step[a]
            qt = _dual_value(lt, zref, winv, w, J, b, lo, hi, rho, yt, Ft)
            if qt >= q + 1e-4 * t * slope:
                accepted = True
                break
            if t == 1.0:
                # near the optimum the dual's increase is below its rounding: take the Newton
                # step when it lowers the gradient
                rt = 0.0
                for a in range(6):
                    rt = max(rt, abs(Ft[a]))
                if rt < res:
                    accepted = True
                    break
            t *= 0.5
        if not accepted:
            return False, it, res
        for a in range(6):
            lam[a] = lt[a]
            F[a] = Ft[a]
        for j in range(n):
            y[j] = yt[j]
        q = qt
    return False, it, res


# ---------------------------------------------------------------------- the tail program
@jit
def _rhs_tangent(y: np.ndarray, Dy: np.ndarray, u: np.ndarray, attach: np.ndarray, m: float,
                 g: float, force: np.ndarray, k: np.ndarray, Dk: np.ndarray) -> None:
    """``k = f(y, u)`` (cables, gravity ``-g e_z`` and the constant ``force``) and
    ``Dk = df/dy Dy + df/du Du`` (tangent columns: 0-5 the step's start state, 6-8 the
    tensions, 9 the step length)."""
    k[0], k[1], k[2] = y[3], y[4], y[5]
    ax, ay, az = force[0] / m, force[1] / m, force[2] / m - g
    p00 = p01 = p02 = p11 = p12 = p22 = 0.0
    for j in range(10):
        Dk[0, j] = Dy[3, j]
        Dk[1, j] = Dy[4, j]
        Dk[2, j] = Dy[5, j]
    for i in range(3):
        dx = y[0] - attach[i, 0]
        dy = y[1] - attach[i, 1]
        dz = y[2] - attach[i, 2]
        inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        nx, ny, nz = dx * inv, dy * inv, dz * inv
        ui = u[i]
        ax -= ui * nx / m
        ay -= ui * ny / m
        az -= ui * nz / m
        # d a / d p = -(u_i / m) (I - n n^T) / |d|  (symmetric)
        w = ui * inv / m
        p00 -= w * (1.0 - nx * nx)
        p11 -= w * (1.0 - ny * ny)
        p22 -= w * (1.0 - nz * nz)
        p01 += w * nx * ny
        p02 += w * nx * nz
        p12 += w * ny * nz
        Dk[3, 6 + i] = -nx / m
        Dk[4, 6 + i] = -ny / m
        Dk[5, 6 + i] = -nz / m
    k[3], k[4], k[5] = ax, ay, az
    for j in range(10):
        d0, d1, d2 = Dy[0, j], Dy[1, j], Dy[2, j]
        e0 = p00 * d0 + p01 * d1 + p02 * d2
        e1 = p01 * d0 + p11 * d1 + p12 * d2
        e2 = p02 * d0 + p12 * d1 + p22 * d2
        if 6 <= j <= 8:
            Dk[3, j] += e0
            Dk[4, j] += e1
            Dk[5, j] += e2
        else:
            Dk[3, j] = e0
            Dk[4, j] = e1
            Dk[5, j] = e2


@jit
def rk4_tangent(x: np.ndarray, u: np.ndarray, h: float, attach: np.ndarray, m: float, g: float,
                force: np.ndarray, xn: np.ndarray, D: np.ndarray, kw: np.ndarray,
                Dw: np.ndarray) -> None:
    """One RK4 step ``xn = Phi(x, u, h)`` and its Jacobian ``D`` (6 x 10; columns: ``x``,
    ``u``, ``h``). ``kw`` (5 x 6) and ``Dw`` (5 x 6 x 10) are work arrays."""
    y = kw[4]
    Dy = Dw[4]
    for i in range(6):
        y[i] = x[i]
        for j in range(10):
            Dy[i, j] = 1.0 if i == j else 0.0
    _rhs_tangent(y, Dy, u, attach, m, g, force, kw[0], Dw[0])
    for s_ in range(3):
        c = 1.0 if s_ == 2 else 0.5
        kp = kw[s_]
        Dp = Dw[s_]
        for i in range(6):
            y[i] = x[i] + c * h * kp[i]
            for j in range(10):
                Dy[i, j] = (1.0 if i == j else 0.0) + c * h * Dp[i, j]
            Dy[i, 9] += c * kp[i]
        _rhs_tangent(y, Dy, u, attach, m, g, force, kw[s_ + 1], Dw[s_ + 1])
    for i in range(6):
        s = kw[0, i] + 2.0 * kw[1, i] + 2.0 * kw[2, i] + kw[3, i]
        xn[i] = x[i] + h / 6.0 * s
        for j in range(10):
            D[i, j] = ((1.0 if i == j else 0.0)
                       + h / 6.0 * (Dw[0, i, j] + 2.0 * Dw[1, i, j] + 2.0 * Dw[2, i, j]
                                    + Dw[3, i, j]))
        D[i, 9] += s / 6.0


@jit
def tail_end(z: np.ndarray, weights: np.ndarray, substeps: int, x0: np.ndarray,
             attach: np.ndarray, m: float, g: float, force: np.ndarray, J: np.ndarray,
             want_jac: bool) -> np.ndarray:
    """End state of a tail program and (``want_jac``) its Jacobian ``J`` (6 x len(z)).

    ``z = (u_0, ..., u_{M-1}, h)`` (tensions row by row, then the interval length); interval
    ``k`` lasts ``weights[k] h`` (the first one is partly flown: ``weights[0] <= 1``) and is
    integrated by ``substeps`` RK4 steps from ``x0`` under cables at ``attach`` (rows), gravity
    and the constant ``force``.
    """
    M = weights.shape[0]
    h = z[3 * M]
    A = np.empty((M, 6, 6))
    B = np.empty((M, 6, 3))
    ch = np.empty((M, 6))
    x = x0.copy()
    xn = np.empty(6)
    D = np.empty((6, 10))
    u = np.empty(3)
    Mk = np.empty((6, 6))
    Bk = np.empty((6, 3))
    bk = np.empty(6)
    t6 = np.empty((6, 6))
    t3 = np.empty((6, 3))
    tb = np.empty(6)
    kw = np.empty((5, 6))
    Dw = np.empty((5, 6, 10))
    for k in range(M):
        for i in range(3):
            u[i] = z[3 * k + i]
        s = weights[k] * h / substeps
        if want_jac:
            for i in range(6):
                for j in range(6):
                    Mk[i, j] = 1.0 if i == j else 0.0
                for j in range(3):
                    Bk[i, j] = 0.0
                bk[i] = 0.0
        for _ in range(substeps):
            rk4_tangent(x, u, s, attach, m, g, force, xn, D, kw, Dw)
            if want_jac:
                for i in range(6):
                    for j in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += D[i, q] * Mk[q, j]
                        t6[i, j] = acc
                    for j in range(3):
                        acc = D[i, 6 + j]
                        for q in range(6):
                            acc += D[i, q] * Bk[q, j]
                        t3[i, j] = acc
                    acc = D[i, 9] * weights[k] / substeps
                    for q in range(6):
                        acc += D[i, q] * bk[q]
                    tb[i] = acc
                for i in range(6):
                    for j in range(6):
                        Mk[i, j] = t6[i, j]
                    for j in range(3):
                        Bk[i, j] = t3[i, j]
                    bk[i] = tb[i]
            for i in range(6):
                x[i] = xn[i]
        if want_jac:
            A[k] = Mk
            B[k] = Bk
            ch[k] = bk
    if want_jac:
        n = 3 * M + 1
        for a in range(6):
            for j in range(n):
                J[a, j] = 0.0
        S = np.eye(6)
        St = np.empty((6, 6))
        for k in range(M - 1, -1, -1):
            for a in range(6):
                for i in range(3):
                    acc = 0.0
                    for q in range(6):
                        acc += S[a, q] * B[k, q, i]
                    J[a, 3 * k + i] = acc
                acc = 0.0
                for q in range(6):
                    acc += S[a, q] * ch[k, q]
                J[a, 3 * M] += acc
            for a in range(6):
                for j in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += S[a, q] * A[k, q, j]
                    St[a, j] = acc
            for a in range(6):
                for j in range(6):
                    S[a, j] = St[a, j]
    return x


@jit
def tail_states(z: np.ndarray, weights: np.ndarray, substeps: int, x0: np.ndarray,
                attach: np.ndarray, m: float, g: float, force: np.ndarray) -> np.ndarray:
    """States at the interval boundaries of a tail program, ``(M + 1, 6)``."""
    M = weights.shape[0]
    h = z[3 * M]
    out = np.empty((M + 1, 6))
    x = x0.copy()
    out[0] = x
    xn = np.empty(6)
    D = np.empty((6, 10))
    kw = np.empty((5, 6))
    Dw = np.empty((5, 6, 10))
    u = np.empty(3)
    for k in range(M):
        for i in range(3):
            u[i] = z[3 * k + i]
        s = weights[k] * h / substeps
        for _ in range(substeps):
            rk4_tangent(x, u, s, attach, m, g, force, xn, D, kw, Dw)
            for i in range(6):
                x[i] = xn[i]
        out[k + 1] = x
    return out


@jit
def replan(zref: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, goal: np.ndarray,
           weights: np.ndarray, substeps: int, x0: np.ndarray, attach: np.ndarray, m: float,
           g: float, force: np.ndarray, rho: float, ctol: float, max_iter: int,
           qp_iter: int) -> tuple:
    """The tail program nearest ``zref`` (metric ``w``) that takes ``x0`` to ``goal``.

    Parameters
    ----------
    zref, w
        Reference program ``(u_0, ..., u_{M-1}, h)`` (the plan) and the diagonal weights of
        the deviation (``w > 0``).
    lo, hi
        Bounds of ``z``; the iteration starts from ``zref`` clipped into them.
    goal
        End state ``(p, v)`` to reach.
    weights, substeps
        Interval lengths in units of ``h`` and RK4 steps per interval (:func:`tail_end`).
    x0, attach, m, g, force
        Measured start state and the model: attachment points (rows), mass, gravity, constant
        disturbance force.
    rho
        Penalty of the linearised end-state error in the quadratic programs (:func:`box_qp`):
        a goal out of reach gives the nearest compromise instead of no answer.
    ctol
        Convergence: ``|x_end - goal|_inf <= ctol`` [m, m/s].
    max_iter, qp_iter
        Gauss-Newton iterations; dual Newton iterations per quadratic program.

    Returns
    -------
    tuple
        ``(z, status, iterations, defect)`` with one of the ``RP_*`` statuses and
        ``|x_end - goal|_inf`` at ``z``: ``RP_STALLED`` when a Gauss-Newton step lowers the
        end-state error above ``ctol`` by less than a tenth (the goal out of reach: ``z`` is
        then the best program found, its defect lower than the reference's unless no step was
        taken).
    """
    n = zref.shape[0]
    z = np.empty(n)
    for j in range(n):
        z[j] = min(max(zref[j], lo[j]), hi[j])
    J = np.zeros((6, n))
    Jt = np.zeros((6, n))
    c = np.empty(6)
    bq = np.empty(6)
    lam = np.zeros(6)
    y = np.empty(n)
    zt = np.empty(n)
    xe = tail_end(z, weights, substeps, x0, attach, m, g, force, J, True)
    defect = 0.0
    for a in range(6):
        c[a] = xe[a] - goal[a]
        defect = max(defect, abs(c[a]))
    for it in range(max_iter + 1):
        if not math.isfinite(defect):
            return z, RP_NOT_FINITE, it, defect
        if defect <= ctol:
            return z, RP_CONVERGED, it, defect
        if it == max_iter:
            break
        # linearised constraint J (y - z) + c = 0  ->  J y = J z - c
        for a in range(6):
            acc = -c[a]
            for j in range(n):
                acc += J[a, j] * z[j]
            bq[a] = acc
        ok, _, _ = box_qp(zref, w, J, bq, lo, hi, rho, lam, 1e-2 * ctol, qp_iter, y)
        if not ok:
            # the dual iteration ran out: its last point is still a program in the box, and
            # the step below is judged by the end-state error it reaches
            for j in range(n):
                if not math.isfinite(y[j]):
                    return z, RP_QP_FAILED, it, defect
        # full Gauss-Newton step, halved while the end-state error grows
        t = 1.0
        new_defect = math.inf
        xt = xe
        for _ in range(8):
            for j in range(n):
                zt[j] = z[j] + t * (y[j] - z[j])
            xt = tail_end(zt, weights, substeps, x0, attach, m, g, force, Jt, True)
            new_defect = 0.0
            for a in range(6):
                new_defect = max(new_defect, abs(xt[a] - goal[a]))
            if new_defect < defect:
                break
            t *= 0.5
        if not new_defect < defect:
            return z, RP_STALLED, it + 1, defect
        for j in range(n):
            z[j] = zt[j]
        for a in range(6):
            c[a] = xt[a] - goal[a]
            for j in range(n):
                J[a, j] = Jt[a, j]
        slow = new_defect > 0.9 * defect  # a compromise: the goal is out of reach
        defect = new_defect
        if slow and defect > ctol:
            return z, RP_STALLED, it + 1, defect
    return z, RP_ITERATION_LIMIT, max_iter, defect


# ---------------------------------------------------------------------- model estimation
@jit
def _rk4_run(x0: np.ndarray, controls: np.ndarray, dt: float, params: np.ndarray,
             out: np.ndarray, work: np.ndarray) -> None:
    """``out`` = the state after the ``controls`` ``(n, 3)``, each held (clipped) over ``dt``:
    the arithmetic of :func:`castopt.core.davide_plant.plant_run` with one RK4 step per period,
    without its per-step allocations (``work``: ``(6, 6)``)."""
    y = work[0]
    k1 = work[1]
    k2 = work[2]
    k3 = work[3]
    k4 = work[4]
    tmp = work[5]
    uc = np.empty(3)
    for j in range(6):
        y[j] = x0[j]
    for k in range(controls.shape[0]):
        clip_tensions(controls[k], params[11], uc)
        plant_rhs(y, uc, params, k1)
        for j in range(6):
            tmp[j] = y[j] + 0.5 * dt * k1[j]
        plant_rhs(tmp, uc, params, k2)
        for j in range(6):
            tmp[j] = y[j] + 0.5 * dt * k2[j]
        plant_rhs(tmp, uc, params, k3)
        for j in range(6):
            tmp[j] = y[j] + dt * k3[j]
        plant_rhs(tmp, uc, params, k4)
        for j in range(6):
            y[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for j in range(6):
        out[j] = y[j]


@jit
def interval_sensitivity(x0: np.ndarray, controls: np.ndarray, dt: float, params: np.ndarray,
                         index: np.ndarray, rel_step: float, stride: int) -> tuple:
    """The state the plant model ``params`` predicts after ``controls`` ``(n, 3)`` from ``x0``
    (one RK4 step per period ``dt``, as the plant), and its derivatives with respect to
    ``params[index]`` ``(6, len(index))``: forward differences (steps ``rel_step * max(1,
    |p|)``) of the same flight integrated with steps of ``stride`` periods under the periods'
    mean tensions (the derivatives only: RK4 on a few milliseconds is accurate to ~1e-4 of
    them, at a fraction of the cost)."""
    work = np.empty((6, 6))
    pred = np.empty(6)
    _rk4_run(x0, controls, dt, params, pred, work)
    n = controls.shape[0]
    stride = max(1, min(stride, n))
    n_coarse = (n + stride - 1) // stride
    coarse = np.zeros((n_coarse, 3))
    lengths = np.zeros(n_coarse)
    for k in range(n):
        c = k // stride
        for i in range(3):
            coarse[c, i] += controls[k, i]
        lengths[c] += 1.0
    base = np.empty(6)
    xq = np.empty(6)
    A = np.empty((6, index.shape[0]))
    q = params.copy()
    # the coarse flight: equal steps of stride periods, the last one shorter
    for c in range(n_coarse):
        for i in range(3):
            coarse[c, i] /= lengths[c]
    _coarse_run(x0, coarse, lengths, dt, params, base, work)
    for j in range(index.shape[0]):
        i = index[j]
        eps = rel_step * max(1.0, abs(params[i]))
        q[i] = params[i] + eps
        _coarse_run(x0, coarse, lengths, dt, q, xq, work)
        q[i] = params[i]
        for a in range(6):
            A[a, j] = (xq[a] - base[a]) / eps
    return pred, A


@jit
def _coarse_run(x0: np.ndarray, controls: np.ndarray, lengths: np.ndarray, dt: float,
                params: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """RK4 steps of ``lengths[k] dt`` under ``controls[k]``."""
    y = work[0]
    k1 = work[1]
    k2 = work[2]
    k3 = work[3]
    k4 = work[4]
    tmp = work[5]
    uc = np.empty(3)
    for j in range(6):
        y[j] = x0[j]
    for k in range(controls.shape[0]):
        h = lengths[k] * dt
        clip_tensions(controls[k], params[11], uc)
        plant_rhs(y, uc, params, k1)
        for j in range(6):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        plant_rhs(tmp, uc, params, k2)
        for j in range(6):
            tmp[j] = y[j] + 0.5 * h * k2[j]
        plant_rhs(tmp, uc, params, k3)
        for j in range(6):
            tmp[j] = y[j] + h * k3[j]
        plant_rhs(tmp, uc, params, k4)
        for j in range(6):
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for j in range(6):
        out[j] = y[j]
