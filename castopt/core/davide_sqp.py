"""Active-set SQP for DAVIDE minimum-time programs with piecewise-constant tensions (numba).

A *program* is a sequence of intervals; interval ``k`` lasts ``dur_w[k] * z[dur_var[k]]``, holds
the tensions ``u[k, i] = z[u_var[k, i]]`` (or the fixed level ``u_fix[k, i]`` where
``u_var[k, i] < 0``) and is integrated by ``substeps[k]`` RK4 steps. The throwing angle is
``z[alpha_var]`` (or ``alpha_fix`` where ``alpha_var < 0``); it sets the start state
``xi0(alpha)`` and the attachment points. Two programs matter:

* the multiple-shooting grid of :class:`castopt.models.davide_ocp.DavideMinTime` with the states
  eliminated (``N`` intervals of ``T / N``, every tension a variable): the same NLP as the
  CasADi transcription, so the same optimum;
* the switching-time problem of a bang-bang structure (one variable duration per arc, levels
  fixed), the refinement of that grid solution.

The problem is ``min sum_k duration_k`` s.t. ``x(end) = x_goal`` and ``lo <= z <= hi``. The
solver is a primal active-set SQP on the condensed problem: the end state and its Jacobian come
from one forward pass with the RK4 step Jacobians (hand-derived tangents, the same arithmetic as
the integration) and one backward sweep; the Hessian of the Lagrangian on the free variables is
a forward difference of the Lagrangian's gradient. Every Newton step solves the equality-
constrained KKT system of the free variables exactly; a ratio test adds the first blocking bound,
and at a stationary point of the working set the bound with the most negative multiplier is
released. It is a *local* method for warm starts (a neighbour's solution, a table entry, the
previous decision): the callers solve cold starts with IPOPT.

Statuses (``SQP_*``): converged, iteration limit, singular KKT system, non-finite values.
"""

from __future__ import annotations

import math

import numpy as np

from castopt.core.jit import jit

SQP_CONVERGED = 0
SQP_ITERATION_LIMIT = 1
SQP_SINGULAR = 2
SQP_NOT_FINITE = 3

#: Working-set states of a variable.
FREE = 0
AT_LOWER = -1
AT_UPPER = 1

SQRT3 = math.sqrt(3.0)


@jit
def throw_geometry(alpha: float, b: float, r: float, omega0: float, attach: np.ndarray,
                   dattach: np.ndarray, x0: np.ndarray, dx0: np.ndarray) -> None:
    """Attachment points (rows), their ``d/d alpha``, the throw state and its ``d/d alpha``.

    The formulas of :mod:`castopt.models.davide`: ``e = (cos, sin, 0)``, ``n = (-sin, cos, 0)``,
    ``a1 = -b e - (b sqrt3/3) e_z``, ``a2 = b e - (b sqrt3/3) e_z``, ``a3 = (2 b sqrt3/3) e_z``,
    ``p0 = r n``, ``v0 = -r omega0 e``.
    """
    c, s = math.cos(alpha), math.sin(alpha)
    low = b * SQRT3 / 3.0
    attach[0, 0], attach[0, 1], attach[0, 2] = -b * c, -b * s, -low
    attach[1, 0], attach[1, 1], attach[1, 2] = b * c, b * s, -low
    attach[2, 0], attach[2, 1], attach[2, 2] = 0.0, 0.0, 2.0 * low
    dattach[0, 0], dattach[0, 1], dattach[0, 2] = b * s, -b * c, 0.0
    dattach[1, 0], dattach[1, 1], dattach[1, 2] = -b * s, b * c, 0.0
    dattach[2, 0], dattach[2, 1], dattach[2, 2] = 0.0, 0.0, 0.0
    x0[0], x0[1], x0[2] = -r * s, r * c, 0.0
    x0[3], x0[4], x0[5] = -r * omega0 * c, -r * omega0 * s, 0.0
    dx0[0], dx0[1], dx0[2] = -r * c, -r * s, 0.0
    dx0[3], dx0[4], dx0[5] = r * omega0 * s, -r * omega0 * c, 0.0


@jit
def _stage(y: np.ndarray, Dy: np.ndarray, u: np.ndarray, attach: np.ndarray,
           dattach: np.ndarray, m: float, g: float, k: np.ndarray, Dk: np.ndarray) -> None:
    """``k = f(y, u, alpha)`` and ``Dk = df/dy Dy + df/du Du + df/dalpha Dalpha``.

    Tangent columns: 0-5 the interval's start state, 6-8 the tensions, 9 the step, 10 alpha.
    """
    k[0], k[1], k[2] = y[3], y[4], y[5]
    ax, ay, az = 0.0, 0.0, -g
    aal0, aal1, aal2 = 0.0, 0.0, 0.0
    p00 = p01 = p02 = p11 = p12 = p22 = 0.0
    for j in range(11):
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
        # d a / d alpha = +(u_i / m) (I - n n^T) / |d| . d a_i / d alpha
        da0, da1, da2 = dattach[i, 0], dattach[i, 1], dattach[i, 2]
        proj = nx * da0 + ny * da1 + nz * da2
        aal0 += w * (da0 - nx * proj)
        aal1 += w * (da1 - ny * proj)
        aal2 += w * (da2 - nz * proj)
        # d a / d u_i = -n_i / m (filled below, after the state part)
        Dk[3, 6 + i] = -nx / m
        Dk[4, 6 + i] = -ny / m
        Dk[5, 6 + i] = -nz / m
    k[3], k[4], k[5] = ax, ay, az
    for j in range(11):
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
    Dk[3, 10] += aal0
    Dk[4, 10] += aal1
    Dk[5, 10] += aal2


@jit
def rk4_step_jac(x: np.ndarray, u: np.ndarray, h: float, attach: np.ndarray,
                 dattach: np.ndarray, m: float, g: float, xn: np.ndarray, D: np.ndarray,
                 kw: np.ndarray, Dw: np.ndarray) -> None:
    """One RK4 step ``xn = Phi(x, u, h, alpha)`` and its Jacobian ``D`` (6 x 11, columns: x,
    u, h, alpha). ``kw`` (5 x 6) and ``Dw`` (5 x 6 x 11) are work arrays."""
    y = kw[4]
    Dy = Dw[4]
    for i in range(6):
        y[i] = x[i]
        for j in range(11):
            Dy[i, j] = 1.0 if i == j else 0.0
    _stage(y, Dy, u, attach, dattach, m, g, kw[0], Dw[0])
    for s_ in range(3):
        c = 1.0 if s_ == 2 else 0.5
        kp = kw[s_]
        Dp = Dw[s_]
        for i in range(6):
            y[i] = x[i] + c * h * kp[i]
            for j in range(11):
                Dy[i, j] = (1.0 if i == j else 0.0) + c * h * Dp[i, j]
            Dy[i, 9] += c * kp[i]
        _stage(y, Dy, u, attach, dattach, m, g, kw[s_ + 1], Dw[s_ + 1])
    for i in range(6):
        s = kw[0, i] + 2.0 * kw[1, i] + 2.0 * kw[2, i] + kw[3, i]
        xn[i] = x[i] + h / 6.0 * s
        for j in range(11):
            D[i, j] = ((1.0 if i == j else 0.0)
                       + h / 6.0 * (Dw[0, i, j] + 2.0 * Dw[1, i, j] + 2.0 * Dw[2, i, j]
                                    + Dw[3, i, j]))
        D[i, 9] += s / 6.0


@jit
def program_end(z: np.ndarray, dur_var: np.ndarray, dur_w: np.ndarray, u_var: np.ndarray,
                u_fix: np.ndarray, substeps: np.ndarray, alpha_var: int, alpha_fix: float,
                b: float, r: float, omega0: float, m: float, g: float, x0_in: np.ndarray,
                use_x0: bool, J: np.ndarray, want_jac: bool) -> np.ndarray:
    """End state of a program and (``want_jac``) its Jacobian ``J`` (6 x len(z)) w.r.t. ``z``.

    ``use_x0`` starts from ``x0_in`` (a measured state: its ``d/d alpha`` is 0) instead of the
    throw state ``xi0(alpha)``.
    """
    n_iv = dur_var.shape[0]
    alpha = z[alpha_var] if alpha_var >= 0 else alpha_fix
    attach, dattach = np.empty((3, 3)), np.empty((3, 3))
    x0, dx0 = np.empty(6), np.empty(6)
    throw_geometry(alpha, b, r, omega0, attach, dattach, x0, dx0)
    if use_x0:
        for i in range(6):
            x0[i] = x0_in[i]
            dx0[i] = 0.0
    A = np.empty((n_iv, 6, 6))
    B = np.empty((n_iv, 6, 3))
    ch = np.empty((n_iv, 6))
    cal = np.empty((n_iv, 6))
    x = x0.copy()
    xn = np.empty(6)
    D = np.empty((6, 11))
    u = np.empty(3)
    M = np.empty((6, 6))
    Bu = np.empty((6, 3))
    bh = np.empty(6)
    ba = np.empty(6)
    tmp6 = np.empty((6, 6))
    tmp3 = np.empty((6, 3))
    tv = np.empty(6)
    ta = np.empty(6)
    kw = np.empty((5, 6))
    Dw = np.empty((5, 6, 11))
    for k in range(n_iv):
        dur = dur_w[k] * z[dur_var[k]]
        for i in range(3):
            u[i] = z[u_var[k, i]] if u_var[k, i] >= 0 else u_fix[k, i]
        S = substeps[k]
        h = dur / S
        if want_jac:
            for i in range(6):
                for j in range(6):
                    M[i, j] = 1.0 if i == j else 0.0
                for j in range(3):
                    Bu[i, j] = 0.0
                bh[i] = 0.0
                ba[i] = 0.0
        for _ in range(S):
            rk4_step_jac(x, u, h, attach, dattach, m, g, xn, D, kw, Dw)
            if want_jac:
                # chain: new = D_x old + D_direct
                for i in range(6):
                    for j in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += D[i, q] * M[q, j]
                        tmp6[i, j] = acc
                    for j in range(3):
                        acc = D[i, 6 + j]
                        for q in range(6):
                            acc += D[i, q] * Bu[q, j]
                        tmp3[i, j] = acc
                    acc_h = D[i, 9] / S
                    acc_a = D[i, 10]
                    for q in range(6):
                        acc_h += D[i, q] * bh[q]
                        acc_a += D[i, q] * ba[q]
                    tv[i] = acc_h
                    ta[i] = acc_a
                for i in range(6):
                    for j in range(6):
                        M[i, j] = tmp6[i, j]
                    for j in range(3):
                        Bu[i, j] = tmp3[i, j]
                    bh[i] = tv[i]
                    ba[i] = ta[i]
            for i in range(6):
                x[i] = xn[i]
        if want_jac:
            A[k] = M
            B[k] = Bu
            ch[k] = bh
            cal[k] = ba
    if want_jac:
        J[:, :] = 0.0
        Sx = np.eye(6)
        col = np.empty(6)
        for k in range(n_iv - 1, -1, -1):
            for i in range(3):
                v = u_var[k, i]
                if v >= 0:
                    for a in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += Sx[a, q] * B[k, q, i]
                        J[a, v] += acc
            dv = dur_var[k]
            for a in range(6):
                acc = 0.0
                for q in range(6):
                    acc += Sx[a, q] * ch[k, q]
                col[a] = acc
                J[a, dv] += dur_w[k] * acc
            if alpha_var >= 0:
                for a in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += Sx[a, q] * cal[k, q]
                    J[a, alpha_var] += acc
            Sx = Sx @ A[k]
        if alpha_var >= 0:
            for a in range(6):
                acc = 0.0
                for q in range(6):
                    acc += Sx[a, q] * dx0[q]
                J[a, alpha_var] += acc
    return x


@jit
def _rk4_step(x: np.ndarray, u: np.ndarray, h: float, attach: np.ndarray, m: float, g: float,
              kw: np.ndarray, xn: np.ndarray) -> None:
    """One plain RK4 step (no Jacobian): ``xn = Phi(x, u, h)``; ``kw`` is a (5, 6) work array."""
    y = kw[4]
    for s_ in range(4):
        k = kw[s_]
        if s_ == 0:
            for i in range(6):
                y[i] = x[i]
        else:
            c = 1.0 if s_ == 3 else 0.5
            for i in range(6):
                y[i] = x[i] + c * h * kw[s_ - 1, i]
        k[0], k[1], k[2] = y[3], y[4], y[5]
        ax, ay, az = 0.0, 0.0, -g
        for i in range(3):
            dx = y[0] - attach[i, 0]
            dy = y[1] - attach[i, 1]
            dz = y[2] - attach[i, 2]
            inv = u[i] / (m * math.sqrt(dx * dx + dy * dy + dz * dz))
            ax -= dx * inv
            ay -= dy * inv
            az -= dz * inv
        k[3], k[4], k[5] = ax, ay, az
    for i in range(6):
        xn[i] = x[i] + h / 6.0 * (kw[0, i] + 2.0 * kw[1, i] + 2.0 * kw[2, i] + kw[3, i])


@jit
def program_states(z: np.ndarray, dur_var: np.ndarray, dur_w: np.ndarray, u_var: np.ndarray,
                   u_fix: np.ndarray, substeps: np.ndarray, alpha_var: int, alpha_fix: float,
                   b: float, r: float, omega0: float, m: float, g: float, x0_in: np.ndarray,
                   use_x0: bool) -> np.ndarray:
    """States at the interval boundaries, ``(n_iv + 1, 6)`` (the same RK4 arithmetic as
    :func:`program_end`, without the Jacobians)."""
    n_iv = dur_var.shape[0]
    alpha = z[alpha_var] if alpha_var >= 0 else alpha_fix
    attach, dattach = np.empty((3, 3)), np.empty((3, 3))
    x0, dx0 = np.empty(6), np.empty(6)
    throw_geometry(alpha, b, r, omega0, attach, dattach, x0, dx0)
    if use_x0:
        for i in range(6):
            x0[i] = x0_in[i]
    out = np.empty((n_iv + 1, 6))
    x = x0.copy()
    out[0] = x
    xn = np.empty(6)
    kw = np.empty((5, 6))
    u = np.empty(3)
    for k in range(n_iv):
        dur = dur_w[k] * z[dur_var[k]]
        for i in range(3):
            u[i] = z[u_var[k, i]] if u_var[k, i] >= 0 else u_fix[k, i]
        S = substeps[k]
        for _ in range(S):
            _rk4_step(x, u, dur / S, attach, m, g, kw, xn)
            for i in range(6):
                x[i] = xn[i]
        out[k + 1] = x
    return out


@jit
def _solve_kkt(K: np.ndarray, rhs: np.ndarray) -> tuple:
    """Solve ``K s = rhs``; ``ok`` False when ``K`` is numerically singular."""
    n = K.shape[0]
    # Gaussian elimination with partial pivoting (small dense systems; no exceptions in nopython)
    Aa = K.copy()
    bb = rhs.copy()
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(Aa[i, j]))
    if scale == 0.0:
        return bb, False
    for col in range(n):
        piv = col
        best = abs(Aa[col, col])
        for i in range(col + 1, n):
            if abs(Aa[i, col]) > best:
                best = abs(Aa[i, col])
                piv = i
        if best <= 1e-14 * scale:
            return bb, False
        if piv != col:
            for j in range(n):
                t = Aa[col, j]
                Aa[col, j] = Aa[piv, j]
                Aa[piv, j] = t
            t = bb[col]
            bb[col] = bb[piv]
            bb[piv] = t
        for i in range(col + 1, n):
            f = Aa[i, col] / Aa[col, col]
            if f != 0.0:
                for j in range(col, n):
                    Aa[i, j] -= f * Aa[col, j]
                bb[i] -= f * bb[col]
    for i in range(n - 1, -1, -1):
        acc = bb[i]
        for j in range(i + 1, n):
            acc -= Aa[i, j] * bb[j]
        bb[i] = acc / Aa[i, i]
    return bb, True


@jit
def _lagrangian_hv(z: np.ndarray, free: np.ndarray, d: np.ndarray, lam: np.ndarray,
                   gl: np.ndarray, dur_var: np.ndarray, dur_w: np.ndarray, u_var: np.ndarray,
                   u_fix: np.ndarray, substeps: np.ndarray, alpha_var: int, alpha_fix: float,
                   b: float, r: float, omega0: float, m: float, g: float, x0_in: np.ndarray,
                   use_x0: bool, Jp: np.ndarray, zp: np.ndarray, out: np.ndarray) -> None:
    """``out = (H d)[free]``: the Hessian of ``lam^T x(end)`` along ``d`` (free variables) by a
    forward difference of its gradient ``gl = J^T lam`` (given at ``z``)."""
    nf = free.shape[0]
    dn, zn = 0.0, 0.0
    for jj in range(nf):
        dn = max(dn, abs(d[jj]))
        zn = max(zn, abs(z[free[jj]]))
    if dn == 0.0:
        for jj in range(nf):
            out[jj] = 0.0
        return
    eps = 1e-7 * max(1.0, zn) / dn
    for j in range(z.shape[0]):
        zp[j] = z[j]
    for jj in range(nf):
        zp[free[jj]] += eps * d[jj]
    program_end(zp, dur_var, dur_w, u_var, u_fix, substeps, alpha_var, alpha_fix, b, r, omega0,
                m, g, x0_in, use_x0, Jp, True)
    for jj in range(nf):
        j = free[jj]
        acc = 0.0
        for a in range(6):
            acc += Jp[a, j] * lam[a]
        out[jj] = (acc - gl[j]) / eps


@jit
def sqp_solve(z0: np.ndarray, lo: np.ndarray, hi: np.ndarray, goal: np.ndarray,
              dur_var: np.ndarray, dur_w: np.ndarray, u_var: np.ndarray, u_fix: np.ndarray,
              substeps: np.ndarray, substeps_h: np.ndarray, alpha_var: int, alpha_fix: float,
              b: float, r: float,
              omega0: float, m: float, g: float, x0_in: np.ndarray, use_x0: bool,
              bound_tol: float, ctol: float, gtol: float, mtol: float,
              max_iter: int) -> tuple:
    """Active-set SQP: ``min sum_k duration_k`` s.t. ``x(end) = goal``, ``lo <= z <= hi``.

    Parameters
    ----------
    z0
        Start (a warm start: a neighbouring solution); clipped into the bounds. Variables within
        ``bound_tol * max(1, |bound|)`` of a bound start on it (the working set).
    ctol, gtol, mtol
        Convergence: ``|x(end) - goal|_inf <= ctol``, the reduced gradient on the free
        variables ``<= gtol`` and no bound multiplier of the wrong sign beyond ``mtol``.
    max_iter
        Newton iterations (each one KKT solve).
    substeps_h
        RK4 steps per interval of the Hessian's gradient differences (``substeps`` or fewer:
        the Hessian only shapes the steps, the end state and its Jacobian set the solution).

    Returns
    -------
    tuple
        ``(z, lam, working_set, status, iterations, defect)``: the solution, the multipliers of
        the end-state constraint, the working set (``FREE``/``AT_LOWER``/``AT_UPPER``), one of
        the ``SQP_*`` statuses, the Newton iterations and ``|x(end) - goal|_inf``.

    Notes
    -----
    Each iteration works in the null space of the free columns of the end-state Jacobian
    ``JF = U S V^T``: the range step ``dy = -Y (U S)^-1 c`` restores the end state to first
    order, the null-space step solves the reduced Newton system ``Z^T H Z pz = -Z^T (g + H dy)``
    (``H`` the Lagrangian Hessian, needed only along ``Z`` and ``dy``: ``1 + dim Z`` gradient
    differences, the eigenvalues of the reduced matrix floored at a small positive value), and
    the multipliers follow from ``Y^T (g + H d + JF^T lam) = 0``.
    """
    n = z0.shape[0]
    z = z0.copy()
    ws = np.zeros(n, dtype=np.int64)
    for j in range(n):
        z[j] = min(max(z[j], lo[j]), hi[j])
        if math.isfinite(lo[j]) and z[j] - lo[j] <= bound_tol * max(1.0, abs(lo[j])):
            ws[j] = AT_LOWER
            z[j] = lo[j]
        elif math.isfinite(hi[j]) and hi[j] - z[j] <= bound_tol * max(1.0, abs(hi[j])):
            ws[j] = AT_UPPER
            z[j] = hi[j]
    gf = np.zeros(n)
    for k in range(dur_var.shape[0]):
        gf[dur_var[k]] += dur_w[k]
    J = np.zeros((6, n))
    Jp = np.zeros((6, n))
    Jc = np.zeros((6, n))
    zp = np.empty(n)
    coarse = False
    for k in range(substeps.shape[0]):
        if substeps_h[k] != substeps[k]:
            coarse = True
    lam = np.zeros(6)
    c = np.empty(6)
    status = SQP_ITERATION_LIMIT
    it = 0
    defect = math.inf
    evals = 0
    tabu = np.full(3, -1, dtype=np.int64)  # the last variables a ratio test put on a bound
    ls_done = False
    while evals < 50 * max_iter:
        xe = program_end(z, dur_var, dur_w, u_var, u_fix, substeps, alpha_var, alpha_fix,
                         b, r, omega0, m, g, x0_in, use_x0, J, True)
        evals += 1
        # ``max`` would drop a NaN (``max(0.0, nan)`` is 0.0): a NaN goal or state would pass
        # as on the goal; every value of the end state and its Jacobian is tested instead
        defect = 0.0
        finite = True
        for a in range(6):
            c[a] = xe[a] - goal[a]
            if not math.isfinite(c[a]):
                finite = False
            elif abs(c[a]) > defect:
                defect = abs(c[a])
            for j in range(n):
                if not math.isfinite(J[a, j]):
                    finite = False
        if not finite:
            defect = math.inf
            status = SQP_NOT_FINITE
            break
        free = np.flatnonzero(ws == FREE)
        nf = free.shape[0]
        gF = np.empty(nf)
        JF = np.empty((6, nf))
        for jj in range(nf):
            gF[jj] = gf[free[jj]]
            for a in range(6):
                JF[a, jj] = J[a, free[jj]]
        rank = 0
        if nf >= 6:
            Uq, sv, Vt = np.linalg.svd(JF)
            for a in range(6):
                if sv[a] > 1e-11 * max(sv[0], 1e-300):
                    rank += 1
        if rank < 6 and defect <= ctol and nf > 0:
            # on the goal with a rank-deficient working set (few free variables, e.g. a short
            # remaining horizon): the minimum-norm multipliers decide which bound, if any, to
            # release
            lam_ls = np.linalg.lstsq(JF.T, -gF)[0]
            for a in range(6):
                lam[a] = lam_ls[a]
            gl = gf + J.T @ lam
            worst, worst_j = mtol, -1
            res = 0.0
            for jj in range(nf):
                res = max(res, abs(gl[free[jj]]))
            for j in range(n):
                if ws[j] == AT_LOWER and -gl[j] > worst:
                    worst, worst_j = -gl[j], j
                elif ws[j] == AT_UPPER and gl[j] > worst:
                    worst, worst_j = gl[j], j
            if worst_j < 0 and res <= gtol:
                status = SQP_CONVERGED
                break
            if worst_j >= 0 and worst_j != tabu[0]:
                ws[worst_j] = FREE
                continue
        if rank < 6 and nf > 0 and defect > ctol and not ls_done:
            # least-squares step on the free variables first: the goal may be reachable with
            # them alone (near the end of a horizon); bounds by the ratio test
            ls_done = True
            d = np.linalg.lstsq(JF, -c)[0]
            tmax = 1.0
            for jj in range(nf):
                j = free[jj]
                if d[jj] > 0.0 and math.isfinite(hi[j]) and z[j] + d[jj] > hi[j]:
                    tmax = min(tmax, (hi[j] - z[j]) / d[jj])
                elif d[jj] < 0.0 and math.isfinite(lo[j]) and z[j] + d[jj] < lo[j]:
                    tmax = min(tmax, (lo[j] - z[j]) / d[jj])
            if tmax > 0.0:
                for jj in range(nf):
                    z[free[jj]] += tmax * d[jj]
                it += 1
                continue
        if rank < 6:
            # the working set leaves too few free variables to move the end state in every
            # direction: release the bound variable whose inward move reduces |c|^2 fastest
            # (the steepest-descent direction of the end-state error points inwards for it)
            ls_done = False
            gc = J.T @ c
            best, best_j = 0.0, -1
            for j in range(n):
                if j == tabu[0] or j == tabu[1] or j == tabu[2]:
                    continue  # just blocked: releasing it again would cycle
                if ws[j] == AT_LOWER:
                    score = -gc[j]
                elif ws[j] == AT_UPPER:
                    score = gc[j]
                else:
                    continue
                if score > best:
                    best, best_j = score, j
            if best_j < 0:
                status = SQP_SINGULAR
                break
            ws[best_j] = FREE
            continue
        Y = Vt[:6].T.copy()
        Z = Vt[6:].T.copy()
        nz = nf - 6
        # least-squares multipliers and the reduced gradient at the current point
        ytg = Y.T @ gF
        for a in range(6):
            acc = 0.0
            for q in range(6):
                acc -= Uq[a, q] * ytg[q] / sv[q]
            lam[a] = acc
        red = 0.0
        ztg = Z.T @ gF
        for q in range(nz):
            red = max(red, abs(ztg[q]))
        if defect <= ctol and red <= gtol:
            gl = gf + J.T @ lam
            worst, worst_j = mtol, -1
            for j in range(n):
                if ws[j] == AT_LOWER and -gl[j] > worst:
                    worst, worst_j = -gl[j], j
                elif ws[j] == AT_UPPER and gl[j] > worst:
                    worst, worst_j = gl[j], j
            if worst_j < 0:
                status = SQP_CONVERGED
                break
            ws[worst_j] = FREE
            continue
        if it >= max_iter:
            break
        it += 1
        # range step
        ut_c = Uq.T @ c
        py = np.empty(6)
        for q in range(6):
            py[q] = -ut_c[q] / sv[q]
        dy = Y @ py
        if coarse:
            program_end(z, dur_var, dur_w, u_var, u_fix, substeps_h, alpha_var, alpha_fix, b, r,
                        omega0, m, g, x0_in, use_x0, Jc, True)
            evals += 1
            gl = Jc.T @ lam
        else:
            gl = J.T @ lam
        hdy = np.empty(nf)
        _lagrangian_hv(z, free, dy, lam, gl, dur_var, dur_w, u_var, u_fix, substeps_h,
                       alpha_var, alpha_fix, b, r, omega0, m, g, x0_in, use_x0, Jp, zp, hdy)
        evals += 1
        d = dy.copy()
        hd = hdy.copy()
        if nz > 0:
            HZ = np.empty((nf, nz))
            col = np.empty(nf)
            for q in range(nz):
                _lagrangian_hv(z, free, Z[:, q].copy(), lam, gl, dur_var, dur_w, u_var, u_fix,
                               substeps_h, alpha_var, alpha_fix, b, r, omega0, m, g, x0_in,
                               use_x0, Jp, zp, col)
                evals += 1
                HZ[:, q] = col
            R = Z.T @ HZ
            R = 0.5 * (R + R.T)
            ev, EV = np.linalg.eigh(R)
            floor = 1e-8 * max(1.0, np.max(np.abs(ev)))
            rz = -(Z.T @ (gF + hdy))
            pz = np.zeros(nz)
            proj = EV.T @ rz
            for q in range(nz):
                lam_q = ev[q] if ev[q] > floor else floor
                for t in range(nz):
                    pz[t] += EV[t, q] * proj[q] / lam_q
            d += Z @ pz
            hd += HZ @ pz
        # new multipliers: (U S)^T... lam = -U S^-1 Y^T (g + H d)
        w6 = Y.T @ (gF + hd)
        for a in range(6):
            acc = 0.0
            for q in range(6):
                acc -= Uq[a, q] * w6[q] / sv[q]
            lam[a] = acc
        # ratio test on the free variables
        tmax = 1.0
        block = -1
        for jj in range(nf):
            j = free[jj]
            dj = d[jj]
            if dj > 0.0 and math.isfinite(hi[j]) and z[j] + dj > hi[j]:
                t = (hi[j] - z[j]) / dj
                if t < tmax:
                    tmax, block = t, jj
            elif dj < 0.0 and math.isfinite(lo[j]) and z[j] + dj < lo[j]:
                t = (lo[j] - z[j]) / dj
                if t < tmax:
                    tmax, block = t, jj
        for jj in range(nf):
            z[free[jj]] += tmax * d[jj]
        if block >= 0:
            j = free[block]
            tabu[2] = tabu[1]
            tabu[1] = tabu[0]
            tabu[0] = j
            if d[block] > 0.0:
                z[j] = hi[j]
                ws[j] = AT_UPPER
            else:
                z[j] = lo[j]
                ws[j] = AT_LOWER
    return z, lam, ws, status, it, defect


@jit
def switching_margin(z: np.ndarray, lam: np.ndarray, dur_var: np.ndarray, dur_w: np.ndarray,
                     u_var: np.ndarray, u_fix: np.ndarray, substeps: np.ndarray, alpha_var: int,
                     alpha_fix: float, b: float, r: float, omega0: float, m: float, g: float,
                     u_lo: float, u_hi: float, x0_in: np.ndarray, use_x0: bool) -> tuple:
    """Sign check of the switching function of a bang-bang program (minimum principle).

    The discrete costate ``mu`` is carried back from ``mu(end) = lam`` through the RK4 steps;
    on every step of every interval with fixed tensions the switching function of cable ``i``
    is ``sigma_i = mu_next^T dPhi/du_i / h`` (the first-order change of ``tf + lam^T x(end)``
    per unit of tension and time). A tension at ``u_hi`` needs ``sigma_i <= 0``, one at
    ``u_lo`` needs ``sigma_i >= 0``; interior or variable tensions are not checked.

    Returns
    -------
    tuple
        ``(worst, scale, interval, cable, fraction)``: the largest wrong-sign value (0 if
        none), the largest ``|sigma|``, where the worst value sits (-1 if none) and how far into
        that interval (0..1).
    """
    n_iv = dur_var.shape[0]
    alpha = z[alpha_var] if alpha_var >= 0 else alpha_fix
    attach, dattach = np.empty((3, 3)), np.empty((3, 3))
    x0, dx0 = np.empty(6), np.empty(6)
    throw_geometry(alpha, b, r, omega0, attach, dattach, x0, dx0)
    if use_x0:
        for i in range(6):
            x0[i] = x0_in[i]
    total = 0
    for k in range(n_iv):
        total += substeps[k]
    Dx = np.empty((total, 6, 6))
    Du = np.empty((total, 6, 3))
    hs = np.empty(total)
    owner = np.empty(total, dtype=np.int64)
    x = x0.copy()
    xn = np.empty(6)
    D = np.empty((6, 11))
    kw = np.empty((5, 6))
    Dw = np.empty((5, 6, 11))
    u = np.empty(3)
    j = 0
    for k in range(n_iv):
        dur = dur_w[k] * z[dur_var[k]]
        for i in range(3):
            u[i] = z[u_var[k, i]] if u_var[k, i] >= 0 else u_fix[k, i]
        S = substeps[k]
        for _ in range(S):
            rk4_step_jac(x, u, dur / S, attach, dattach, m, g, xn, D, kw, Dw)
            for a in range(6):
                for q in range(6):
                    Dx[j, a, q] = D[a, q]
                for q in range(3):
                    Du[j, a, q] = D[a, 6 + q]
            hs[j] = dur / S
            owner[j] = k
            j += 1
            for a in range(6):
                x[a] = xn[a]
    mu = lam.copy()
    tmp = np.empty(6)
    worst, scale = 0.0, 0.0
    w_iv, w_cable, w_step = -1, -1, -1
    first = np.empty(n_iv, dtype=np.int64)
    acc_s = 0
    for k in range(n_iv):
        first[k] = acc_s
        acc_s += substeps[k]
    for j in range(total - 1, -1, -1):
        k = owner[j]
        if hs[j] > 0.0:
            for i in range(3):
                sig = 0.0
                for a in range(6):
                    sig += mu[a] * Du[j, a, i]
                sig /= hs[j]
                scale = max(scale, abs(sig))
                if u_var[k, i] >= 0:
                    continue
                level = u_fix[k, i]
                bad = 0.0
                if level >= u_hi:
                    bad = sig
                elif level <= u_lo:
                    bad = -sig
                if bad > worst:
                    worst, w_iv, w_cable, w_step = bad, k, i, j
        for q in range(6):
            acc = 0.0
            for a in range(6):
                acc += Dx[j, a, q] * mu[a]
            tmp[q] = acc
        for q in range(6):
            mu[q] = tmp[q]
    frac = 0.0
    if w_iv >= 0:
        frac = (w_step - first[w_iv] + 0.5) / substeps[w_iv]
    return worst, scale, w_iv, w_cable, frac
