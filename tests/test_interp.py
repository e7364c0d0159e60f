"""The multilinear interpolation kernel of castopt.core.interp (masks, bounds, exactness)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from castopt.core.interp import (
    INSIDE_ALL_VALID,
    INSIDE_NO_VALID,
    INSIDE_SOME_EXCLUDED,
    OUTSIDE,
    interp_many,
    interp_point,
)


def grid(axes):
    flat = np.concatenate(axes).astype(float)
    sizes = np.array([len(a) for a in axes], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    pts = np.array(list(itertools.product(*axes)))  # C order
    return flat, offsets, sizes, pts


def call(axes, values, valid, q):
    flat, offsets, sizes, _ = grid(axes)
    out = np.empty(values.shape[1])
    wi = np.zeros(len(axes), dtype=np.int64)
    wf = np.zeros(len(axes))
    code = interp_point(flat, offsets, sizes, values, valid, np.asarray(q, float), out, wi, wf)
    return code, out, wi


AXES = [np.array([0.0, 0.5, 2.0, 3.0]), np.array([-1.0, 1.0, 4.0]), np.array([0.0, 1.0])]


@given(st.tuples(st.floats(0, 3), st.floats(-1, 4), st.floats(0, 1)))
def test_multilinear_function_is_reproduced_exactly(q):
    # f = a + b x + c y + d z + e x y z is multilinear: interpolation must be exact
    _, _, _, pts = grid(AXES)
    def f(p):
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        return 1.0 + 2 * x - 3 * y + 0.5 * z + x * y * z

    values = np.stack([f(pts), -f(pts)], axis=1)
    code, out, _ = call(AXES, values, np.ones(len(pts), bool), q)
    assert code == INSIDE_ALL_VALID
    assert out[0] == pytest.approx(f(np.array(q)), abs=1e-9)
    assert out[1] == pytest.approx(-f(np.array(q)), abs=1e-9)


def test_failed_corner_is_excluded_and_weights_renormalised():
    axes = [np.array([0.0, 1.0]), np.array([0.0, 1.0])]
    _, _, _, pts = grid(axes)
    values = np.array([[1.0], [2.0], [3.0], [1000.0]])  # corner (1, 1) "failed"
    valid = np.array([True, True, True, False])
    code, out, _ = call(axes, values, valid, [0.25, 0.5])
    w = np.array([0.75 * 0.5, 0.75 * 0.5, 0.25 * 0.5])
    assert code == INSIDE_SOME_EXCLUDED
    assert out[0] == pytest.approx(np.dot(w, [1.0, 2.0, 3.0]) / w.sum())
    assert out[0] < 3.0  # the failed value never leaks in


def test_query_on_a_failed_node_has_no_value():
    axes = [np.array([0.0, 1.0, 2.0])]
    values = np.array([[1.0], [np.nan], [3.0]])
    valid = np.array([True, False, True])
    code, out, _ = call(axes, values, valid, [1.0])
    assert code == INSIDE_NO_VALID and np.isnan(out[0])
    code, out, _ = call(axes, values, valid, [1.5])  # only the valid neighbour weighs
    assert code == INSIDE_SOME_EXCLUDED and out[0] == pytest.approx(3.0)


def test_outside_reports_the_axis():
    code, out, wi = call(AXES, np.zeros((24, 1)), np.ones(24, bool), [1.0, 5.0, 0.5])
    assert code == OUTSIDE and wi[0] == 1 and np.isnan(out[0])
    code, _, wi = call(AXES, np.zeros((24, 1)), np.ones(24, bool), [-0.1, 0.0, 0.5])
    assert code == OUTSIDE and wi[0] == 0
    code, _, _ = call(AXES, np.zeros((24, 1)), np.ones(24, bool), [np.nan, 0.0, 0.5])
    assert code == OUTSIDE


def test_single_point_axis_and_many():
    axes = [np.array([2.0]), np.array([0.0, 1.0])]
    flat, offsets, sizes, pts = grid(axes)
    values = np.array([[10.0], [20.0]])
    q = np.array([[2.0, 0.5], [2.0, 0.0], [2.1, 0.5]])
    out = np.empty((3, 1))
    codes = np.empty(3, dtype=np.int64)
    interp_many(flat, offsets, sizes, values, np.ones(2, bool), q, out, codes)
    assert list(codes) == [INSIDE_ALL_VALID, INSIDE_ALL_VALID, OUTSIDE]
    assert out[0, 0] == pytest.approx(15.0) and out[1, 0] == pytest.approx(10.0)
