"""The 3D target of the DAVIDE loop and the stereo camera that observes it."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from castopt.errors import ParameterError
from castopt.sim.davide_target import DavideTarget, StereoCamera
from castopt.vision.stereo import StereoRig, StereoStatus, default_cameras

CAMERAS = default_cameras()
IDEAL = StereoRig(truth=CAMERAS, calibrated=CAMERAS)
START = (1.5, 0.1, 0.05)


def test_positions_are_static_before_t0_then_linear() -> None:
    target = DavideTarget(START, velocity=(0.3, -0.2, 0.1), t0=0.5)
    times = np.array([-1.0, 0.0, 0.5, 0.75, 1.5])
    got = target.positions(times)
    want = np.array(START) + np.maximum(times - 0.5, 0.0)[:, None] * np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(got, want, atol=1e-15)
    np.testing.assert_allclose(np.array([target.position(t) for t in times]), got, atol=0.0)
    np.testing.assert_allclose(target.velocities(times)[[0, -1]], [[0, 0, 0], [0.3, -0.2, 0.1]])
    assert target.positions(2.0).shape == (1, 3)


def test_moving_points_the_velocity_along_heading_and_climb() -> None:
    flat = DavideTarget.moving(START, speed=0.5, heading=math.radians(120))
    assert flat.velocity[2] == 0.0 and flat.speed == pytest.approx(0.5, rel=1e-15)
    assert math.atan2(flat.velocity[1], flat.velocity[0]) == pytest.approx(math.radians(120))
    up = DavideTarget.moving(START, speed=0.4, heading=0.0, climb=math.radians(30))
    np.testing.assert_allclose(up.velocity, [0.4 * math.cos(math.radians(30)), 0.0, 0.2],
                               atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.0, 0.5), heading=st.floats(-7.0, 7.0), climb=st.floats(-1.5, 1.5),
       t=st.floats(-10.0, 10.0))
def test_the_target_never_outruns_its_cap(speed: float, heading: float, climb: float,
                                          t: float) -> None:
    target = DavideTarget.moving(START, speed=speed, heading=heading, climb=climb, t0=0.2)
    moved = np.linalg.norm(target.position(t) - np.array(START))
    assert moved <= 0.5 * max(t - 0.2, 0.0) * (1 + 1e-12) + 1e-15
    assert moved == pytest.approx(speed * max(t - 0.2, 0.0), abs=1e-12)


@pytest.mark.parametrize("kwargs, field", [
    ({"velocity": (0.5, 0.1, 0.0)}, "target.velocity"),
    ({"velocity": (0.1, math.nan, 0.0)}, "target.velocity"),
    ({"start": (1.0, math.inf, 0.0)}, "target.start"),
    ({"start": (1.0, 0.0)}, "target.start"),
    ({"max_speed": 3.0}, "target.max_speed"),
    ({"t0": math.nan}, "target.t0"),
])
def test_bad_targets_name_the_field(kwargs: dict, field: str) -> None:
    args = {"start": START}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=f"^{field}"):
        DavideTarget(**args)


def test_non_finite_times_are_refused() -> None:
    with pytest.raises(ParameterError, match="^times"):
        DavideTarget(START).positions([0.0, math.nan])


def test_frames_every_period_available_after_the_delay() -> None:
    target = DavideTarget.moving(START, speed=0.5, heading=2.0)
    cam = StereoCamera(target, rig=IDEAL, render=False)
    assert (cam.period, cam.delay) == (0.0625, 0.02)
    for t, k in ((0.0, -1), (0.0199, -1), (0.02, 0), (0.0824, 0), (0.0825, 1), (1.0, 15)):
        assert cam.frame_index(t) == k, t
    assert cam.next_frame(0.05) == pytest.approx(0.0825)
    m = cam.measure(0.5)
    assert m.stamp == pytest.approx(7 * 0.0625) and m.ok
    # the measurement is where the target was when the frame was taken, not where it is now
    np.testing.assert_allclose(m.as_array(), target.position(m.stamp), atol=1e-7)
    assert np.linalg.norm(m.as_array() - target.position(0.5)) > 0.02
    assert cam.measure(0.51) is m  # the same frame


def test_the_same_frame_measures_the_same_whenever_asked() -> None:
    target = DavideTarget(START)
    a = StereoCamera(target, rig=IDEAL, pixel_sigma=0.5, render=False, seed=4)
    b = StereoCamera(target, rig=IDEAL, pixel_sigma=0.5, render=False, seed=4)
    first = [a.measure(t).position for t in (0.1, 0.3, 0.1)]
    assert first[0] == first[2] == b.measure(0.1).position
    assert first[0] != first[1]


@pytest.mark.parametrize("noise_m", [0.002, 0.006])
def test_camera_noise_in_metres_gives_that_error(noise_m: float) -> None:
    target = DavideTarget(START)
    cam = StereoCamera(target, rig=IDEAL, noise_m=noise_m, render=False, seed=1)
    errs = np.array([cam.frame(k).as_array() - np.array(START) for k in range(400)])
    assert np.all(np.isfinite(errs))  # the ray check was widened with the noise
    assert float(np.sqrt(np.mean(errs ** 2))) == pytest.approx(noise_m, rel=0.12)


def test_rendered_frames_measure_the_target() -> None:
    target = DavideTarget.moving(START, speed=0.3, heading=1.0, climb=0.2)
    cam = StereoCamera(target, rig=IDEAL, seed=2)
    for t in (0.1, 0.4):
        m = cam.measure(t)
        assert m.ok, m.message
        assert np.linalg.norm(m.as_array() - target.position(m.stamp)) < 1e-3


def test_dropped_frames_are_lost_with_a_status() -> None:
    target = DavideTarget(START)
    lost = StereoCamera(target, rig=IDEAL, dropout=1.0, render=False)
    m = lost.measure(0.3)
    assert m.status is StereoStatus.TARGET_LOST and m.position is None and m.lost == (0, 1)
    kept = StereoCamera(target, rig=IDEAL, dropout=0.0, render=False)
    assert all(kept.frame(k).ok for k in range(20))
    half = StereoCamera(target, rig=IDEAL, dropout=0.5, render=False)
    n_lost = sum(not half.frame(k).ok for k in range(200))
    assert 70 < n_lost < 130


def test_bad_cameras_name_the_field() -> None:
    target = DavideTarget(START)
    with pytest.raises(ParameterError, match="camera.noise_m"):
        StereoCamera(target, rig=IDEAL, noise_m=0.004, pixel_sigma=1.0)
    with pytest.raises(ParameterError, match="camera.period"):
        StereoCamera(target, rig=IDEAL, period=0.0)
    with pytest.raises(ParameterError, match="camera.dropout"):
        StereoCamera(target, rig=IDEAL, dropout=math.nan)
    with pytest.raises(ParameterError, match="^time"):
        StereoCamera(target, rig=IDEAL).measure(math.inf)
    with pytest.raises(ParameterError, match="^target"):
        StereoCamera(START, rig=IDEAL)


def test_the_docs_example_runs() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "stereo.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "docs/stereo.md", "exec"), scope)  # noqa: S102 - the project's own docs
    m, target = scope["m"], scope["target"]
    assert m.ok and np.linalg.norm(m.as_array() - target.position(m.stamp)) < 0.02
    assert scope["states"].shape == (501, 6)
    np.testing.assert_array_equal(scope["x"], scope["x1"])  # in place = checked step


def _same_measurement(a, b) -> bool:
    if (a.status, a.message, a.camera_status, a.stamp) != (b.status, b.message,
                                                           b.camera_status, b.stamp):
        return False
    if (a.position is None) != (b.position is None):
        return False
    return a.position is None or bool(np.allclose(a.position, b.position, rtol=0.0, atol=1e-12))


@pytest.mark.parametrize("batch", [2, 7, 32])
def test_frames_measured_in_batches_are_those_measured_one_by_one(batch: int) -> None:
    """Any order of asking, dropped frames, frames out of view (the target leaves it)."""
    target = DavideTarget.moving(START, speed=0.5, heading=2.0, climb=0.3, t0=-1.0)
    one = StereoCamera(target, rig=IDEAL, pixel_sigma=0.4, render=False, dropout=0.2, seed=9,
                       batch=1)
    many = StereoCamera(target, rig=IDEAL, pixel_sigma=0.4, render=False, dropout=0.2, seed=9,
                        batch=batch)
    order = [int(k) for k in np.random.default_rng(batch).permutation(np.arange(-30, 90))]
    order += [5, 5, -3, 70]  # asked again
    statuses = set()
    for k in order:
        m = many.frame(k)
        assert _same_measurement(m, one.frame(k)), (k, m, one.frame(k))
        assert m.stamp == k * many.period
        statuses.add(m.message if m.message == "frame dropped" else m.status.value)
        assert len(many._cache) <= 4 * batch  # bounded
    assert {"ok", "frame dropped", "target_lost"} <= statuses
    assert many.measure(1.0) is many.frame(15)


def test_the_batch_must_be_a_positive_count() -> None:
    target = DavideTarget(START)
    for bad in (0, 1.5, 2000):
        with pytest.raises(ParameterError, match="camera.batch"):
            StereoCamera(target, rig=IDEAL, render=False, batch=bad)
    assert StereoCamera(target, rig=IDEAL, render=True, batch=8).batch == 1  # rendered: 1 by 1


def test_the_camera_noise_is_the_requested_one_where_it_is_asked_for():
    """``noise_m`` is converted to pixels at ``noise_at`` (a cast: the target at the throw), not
    at the moving target's start, up to 0.75 m away (the error then was 0.7-2x the request)."""
    from castopt.sim.davide_target import DavideTarget, StereoCamera

    at = (1.5, 0.0, 0.0)
    target = DavideTarget((2.2, 0.0, 0.0), (-0.5, 0.0, 0.0), t0=-1.4)
    cam = StereoCamera(target, noise_m=0.004, render=False, noise_at=at)
    J = cam.rig.jacobian(at)
    assert math.sqrt(np.trace(J @ J.T) / 3.0) * cam.pixel_sigma == pytest.approx(0.004)
    off = StereoCamera(target, noise_m=0.004, render=False)
    assert off.pixel_sigma != pytest.approx(cam.pixel_sigma, rel=0.05)
