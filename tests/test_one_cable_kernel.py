"""The compiled batch of the closed form (castopt.core.one_cable.solve_batch) against the
one-instance API (castopt.analytic.one_cable.solve_time_optimal), which calls the same kernel for
the chain and assembles the trajectory in Python.

Least times equal to 1e-12 s (relative to max(1, tf)) over random starts of every kind (negative
x0, starts at rest, at x = 0, on and an ulp around the braking curve, near the origin, large
energies), crossings and arcs equal too; infeasible or non-finite instances give NaN with their
status code; and the batch runs at >= 100 000 solves per second.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from castopt.analytic.one_cable import solve_time_optimal, solve_time_optimal_batch
from castopt.core import one_cable as kernel
from castopt.errors import ParameterError


def _starts(rng: np.random.Generator, n: int, a: float) -> tuple[np.ndarray, ...]:
    """Random starts, a fifth each: anywhere, at rest, at x = 0, near the braking curve, near
    the origin or with a large energy."""
    xt = rng.choice([-1.0, 1.0], n) * rng.uniform(0.05, 3.0, n)
    x0 = rng.uniform(-3.0, 3.0, n)
    v0 = rng.uniform(-3.0, 3.0, n)
    kind = np.arange(n) % 5
    v0[kind == 1] = 0.0                                   # at rest (negative x0 included)
    x0[kind == 2] = 0.0                                   # at the origin, moving
    # on the braking curve towards the target, exactly or a few ulps/1e-13 off
    k = kind == 3
    s = np.sign(xt[k])
    w = rng.uniform(0.0, 1.0, k.sum()) * np.sqrt(2.0 * a * np.abs(xt[k]))
    off = rng.choice([0.0, 1e-13, -1e-13, 1e-9, -1e-9], k.sum())
    x0[k] = (xt[k] - s * w * w / (2.0 * a)) * (1.0 + off)
    v0[k] = s * w
    k = kind == 4                                         # near the origin, or far away
    near = rng.random(k.sum()) < 0.5
    x0[k] = np.where(near, rng.uniform(-1e-4, 1e-4, k.sum()), rng.uniform(-300, 300, k.sum()))
    v0[k] = np.where(near, rng.uniform(-1e-4, 1e-4, k.sum()), rng.uniform(-20, 20, k.sum()))
    return x0, v0, xt


@pytest.mark.parametrize("seed, m, u_max", [(0, 1.0, 1.0), (1, 1.3, 2.1), (2, 0.2, 7.0)])
def test_batch_equals_python_closed_form(seed, m, u_max):
    rng = np.random.default_rng(seed)
    x0, v0, xt = _starts(rng, 600, u_max / m)
    batch = solve_time_optimal_batch(x0, v0, xt, m=m, u_max=u_max)
    assert batch.solved == x0.size
    for i in range(x0.size):
        ref = solve_time_optimal(float(x0[i]), float(v0[i]), float(xt[i]), m=m, u_max=u_max)
        assert abs(batch.tf[i] - ref.tf) <= 1e-12 * max(1.0, ref.tf), (x0[i], v0[i], xt[i])
        assert batch.crossings[i] == len(ref.crossing_times)
        assert batch.arcs[i] == len(ref.arcs)


def test_named_branches_and_edge_starts():
    starts = [(0.1, 0.8), (0.32, 0.6), (0.5, 1.2), (0.0, 3.0), (2.0, 0.0), (300.0, 0.0),
              (-1.0, 0.0), (-0.4, -0.4), (-1.0, 2.0), (0.1, -3.0), (1e-4, 0.0), (0.0, -0.3),
              (0.5, 0.0), (-0.5, 0.0), (1e-12, 0.0), (0.0, 1e-9)]
    x0, v0 = np.array(starts).T
    batch = solve_time_optimal_batch(x0, v0, 0.5)
    ref = np.array([solve_time_optimal(a, b, 0.5).tf for a, b in starts])
    np.testing.assert_allclose(batch.tf, ref, rtol=0.0, atol=1e-12 * max(1.0, ref.max()))
    # one chain behind both: the trajectory's time stamps sum the kernel's arcs in its order
    assert np.array_equal(batch.tf, ref)
    assert batch.tf[12] == 0.0  # at rest on the target
    crossings = [len(solve_time_optimal(a, b, 0.5).crossing_times) for a, b in starts]
    assert list(batch.crossings) == crossings
    assert batch.crossings[14] > batch.crossings[10] > 2  # nearer the origin: more swings


def test_infeasible_and_non_finite_instances_give_nan_and_status():
    batch = solve_time_optimal_batch([0.0, 1.0, math.nan, 1.0, 0.3],
                                     [0.0, 0.0, 0.0, math.inf, 0.0],
                                     [1.0, 0.0, 1.0, 1.0, 1.0])
    assert np.isnan(batch.tf[:4]).all()
    assert list(batch.status) == [kernel.STATUS_INFEASIBLE, kernel.STATUS_INFEASIBLE,
                                  kernel.STATUS_NOT_FINITE, kernel.STATUS_NOT_FINITE,
                                  kernel.STATUS_OK]
    assert batch.status_text(0) == "infeasible"
    assert batch.solved == 1
    assert batch.tf[4] == pytest.approx(solve_time_optimal(0.3, 0.0, 1.0).tf, abs=1e-12)


def test_shapes_broadcast_and_bad_parameters_name_the_field():
    b = solve_time_optimal_batch(np.full((2, 3), 0.4), 0.0, np.array([1.0, -1.0, 2.0]))
    assert b.tf.shape == (2, 3) and np.isfinite(b.tf).all()
    with pytest.raises(ParameterError, match="u_max"):
        solve_time_optimal_batch([1.0], [0.0], [1.0], u_max=0.0)
    with pytest.raises(ParameterError, match="m"):
        solve_time_optimal_batch([1.0], [0.0], [1.0], m=math.nan)
    with pytest.raises(ParameterError, match="broadcast"):
        solve_time_optimal_batch([1.0, 2.0], [0.0, 1.0, 2.0], [1.0])


def test_batch_rate_at_least_100k_per_second():
    rng = np.random.default_rng(5)
    n = 100_000
    x0, v0 = rng.uniform(-2, 2, (2, n))
    xt = rng.choice([-1.0, 1.0], n) * rng.uniform(0.2, 2.0, n)
    solve_time_optimal_batch(x0[:10], v0[:10], xt[:10])  # compiled (or loaded from the cache)
    best = math.inf
    for _ in range(3):  # the machine may be shared: the best of three
        t0 = time.perf_counter()
        b = solve_time_optimal_batch(x0, v0, xt)
        best = min(best, time.perf_counter() - t0)
    assert b.solved == n
    assert n / best >= 100_000, f"{n / best:,.0f} solves/s"
