"""Constant-velocity filter: exact on straight lines, better than holding the last fix."""

from __future__ import annotations

import numpy as np
import pytest

from castopt.errors import ParameterError
from castopt.vision import (
    CameraModel,
    ConstantVelocityFilter,
    Renderer,
    SyntheticSource,
    Tracker,
)

FRAME = 1.0 / 16.0


def test_noiseless_constant_velocity_is_recovered_exactly() -> None:
    f = ConstantVelocityFilter(accel_psd=1e-6, position_sigma=1e-4)
    p0, v = np.array([2.0, 0.5]), np.array([-0.5, 0.2])
    for k in range(20):
        f.update(k * FRAME, p0 + v * k * FRAME)
    pred = f.predict(19 * FRAME + FRAME)
    np.testing.assert_allclose(pred.velocity, v, atol=1e-3)
    np.testing.assert_allclose(pred.position, p0 + v * 20 * FRAME, atol=1e-4)


def test_prediction_beats_holding_the_last_fix() -> None:
    rng = np.random.default_rng(0)
    f = ConstantVelocityFilter(accel_psd=1.0, position_sigma=1e-3)
    hold, pred = [], []
    for k in range(64):  # target at 0.5 m/s with a slow turn, 1 mm noise
        t = k * FRAME
        truth = np.array([1.5 - 0.5 * t, 1.0 + 0.1 * np.sin(t)])
        f.update(t, truth + rng.normal(0.0, 1e-3, 2))
        if k >= 8:
            later = t + FRAME
            truth_later = np.array([1.5 - 0.5 * later, 1.0 + 0.1 * np.sin(later)])
            pred.append(np.hypot(*(np.array(f.predict(later).position) - truth_later)))
            hold.append(np.hypot(*(truth - truth_later)))
    assert np.mean(pred) < 0.1 * np.mean(hold)  # hold-last is 31 mm behind at 0.5 m/s
    assert f.predict(f.t).position_sigma < 2e-3


def test_gate_rejects_a_jump_and_keeps_the_state() -> None:
    f = ConstantVelocityFilter(gate_sigma=5.0)
    for k in range(10):
        assert f.update(k * FRAME, (1.0 + 0.01 * k, 1.0))
    before = f.x.copy()
    assert not f.update(10 * FRAME, (1.6, 1.0))
    assert np.array_equal(f.x, before)


def test_misuse_raises_named_errors() -> None:
    f = ConstantVelocityFilter()
    with pytest.raises(ParameterError, match="no fix yet"):
        f.predict(0.0)
    f.update(1.0, (0.0, 0.0))
    with pytest.raises(ParameterError, match="before the last fix"):
        f.update(0.5, (0.0, 0.0))
    with pytest.raises(ParameterError, match="position"):
        f.update(2.0, (np.nan, 0.0))
    with pytest.raises(ParameterError, match="filter.accel_psd"):
        ConstantVelocityFilter(accel_psd=0.0)


def test_tracker_and_filter_on_a_moving_target() -> None:
    camera = CameraModel()
    velocity = np.array([-0.5, 0.1])  # the paper's maximum target speed

    def trajectory(t: float) -> tuple[float, float]:
        return tuple(np.array([2.0, 0.6]) + velocity * t)

    tracker, f = Tracker(camera=camera), ConstantVelocityFilter(accel_psd=0.1)
    source = SyntheticSource(Renderer(camera), trajectory, n_frames=24, seed=3)
    for t, frame in source:
        res = tracker.process(frame, t)
        assert res.ok
        assert f.observe(res)
    last = source.times()[-1]
    pred = f.predict(last + FRAME)
    np.testing.assert_allclose(pred.velocity, velocity, atol=0.01)
    assert np.hypot(*(np.array(pred.position) - trajectory(last + FRAME))) < 1.5e-3
