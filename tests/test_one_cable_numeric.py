"""Numerical 1-cable optimum (multiple shooting + switching-time refinement) against the analytic
Pontryagin solution: tf to 1e-8 relative and identical arc sequences.

The full 200-state comparison is ``bench/bench_one_cable_agreement.py`` (``make bench``); this is
a representative subset covering starts on both sides, moving towards and away from the origin,
targets on either side, and starts at the origin.
"""

from __future__ import annotations

import numpy as np
import pytest

from castopt.analytic.one_cable import solve_time_optimal
from castopt.models.one_cable import OneCable
from castopt.ocp import SolveStatus

STATES = [
    (1.0, 0.0, 0.5),      # must cross and come back
    (-1.0, 0.0, 0.5),     # one crossing
    (0.2, 0.0, 0.5),      # pulled inward first although the target is further out
    (0.3, 0.8, 1.5),      # moving outward, no crossing
    (2.0, 0.5, -0.3),     # moving away, target on the other side
    (0.0, 1.2, 0.4),      # start at the origin
    (-2.06, -0.45, 1.13),
    (0.96, 0.85, 0.27),   # a short coast right after a crossing
    (-1.03, -0.97, -0.33),
    (1.5, -2.0, -1.13),
    (-0.63, 1.85, 0.59),
    (0.7, -0.3, 1.9),
]


@pytest.fixture(scope="module")
def model() -> OneCable:
    return OneCable(max_crossings=4)


@pytest.mark.parametrize(("x0", "v0", "xt"), STATES)
def test_refined_numeric_equals_analytic(model, x0, v0, xt):
    exact = solve_time_optimal(x0, v0, xt, m=model.m, u_max=model.u_max)
    numeric = model.numeric(x0, v0, xt)
    assert numeric.status is SolveStatus.SUCCESS
    assert numeric.tf == pytest.approx(exact.tf, rel=1e-8)
    assert numeric.arc_sequence() == exact.arc_sequence()
    np.testing.assert_allclose(numeric.switching_times, exact.switching_times, atol=1e-7)
    np.testing.assert_allclose(numeric.crossing_times, exact.crossing_times, atol=1e-7)
    # the grid solution alone is only good to the grid
    assert numeric.grid.tf >= exact.tf * (1 - 1e-9)
    # controls within bounds everywhere
    assert np.all(numeric.refined.u >= 0) and np.all(numeric.refined.u <= model.u_max)


def test_refinement_is_what_reaches_the_precision(model):
    x0, v0, xt = 0.96, 0.85, 0.27
    exact = solve_time_optimal(x0, v0, xt, m=model.m, u_max=model.u_max)
    numeric = model.numeric(x0, v0, xt)
    grid_err = abs(numeric.grid.tf - exact.tf) / exact.tf
    refined_err = abs(numeric.tf - exact.tf) / exact.tf
    assert refined_err < 1e-8 < grid_err


def test_other_mass_and_force(model):
    heavy = OneCable(m=2.5, u_max=4.0, max_crossings=4)
    exact = solve_time_optimal(1.2, -0.4, 0.8, m=2.5, u_max=4.0)
    numeric = heavy.numeric(1.2, -0.4, 0.8)
    assert numeric.tf == pytest.approx(exact.tf, rel=1e-8)
    assert numeric.arc_sequence() == exact.arc_sequence()


def test_too_few_crossings_allowed_is_reported_not_hidden():
    # (1, 0) -> 0.5 needs two crossings; with none allowed no candidate exists that converges
    model = OneCable(max_crossings=0, crossings_limit=0)
    result = model.numeric(1.0, 0.0, 0.5, raise_on_failure=False)
    assert not result.success
    assert result.candidates[0][0] != "success"


def test_search_goes_past_max_crossings_while_the_best_has_the_most():
    # a fast start near the origin against a close target: the optimum crosses x = 0 six times
    exact = solve_time_optimal(0.3067, -6.5661, 0.0045)
    sides = [a.side for a in exact.arcs]
    assert sum(a != b for a, b in zip(sides, sides[1:], strict=False)) == 6
    result = OneCable(max_crossings=4).numeric(0.3067, -6.5661, 0.0045)
    assert result.success and max(result.candidates) == 8
    assert result.tf == pytest.approx(exact.tf, rel=1e-8)
    assert result.arc_sequence() == exact.arc_sequence()
    # a search capped below the optimum's crossings says so instead of claiming success
    capped = OneCable(max_crossings=4, crossings_limit=4).numeric(0.3067, -6.5661, 0.0045)
    assert capped.status == "iteration_limit" and not capped.success
    assert capped.tf > exact.tf
