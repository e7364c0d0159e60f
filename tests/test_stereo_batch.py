"""The render-free stereo estimate of many frames at once against the frame-by-frame one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from castopt.errors import ParameterError
from castopt.vision.pose import PosedCamera
from castopt.vision.render3d import silhouette, silhouettes, sphere_image_centre
from castopt.vision.stereo import StereoMeasurement, StereoRig, StereoStatus, default_cameras

CAMERAS = default_cameras()
IDEAL = StereoRig(truth=CAMERAS, calibrated=CAMERAS)
#: The cameras it believes in are off by ~2 mm and ~0.6 mrad: the rays of a noisy centroid
#: pair may miss each other by more than the ray check lets through.
OFF = StereoRig(truth=CAMERAS, calibrated=(
    PosedCamera(CAMERAS[0].model, CAMERAS[0].rotated_about_z(6e-4).R, CAMERAS[0].t + 2e-3,
                name=CAMERAS[0].name), CAMERAS[1]))
CENTRE = np.array([1.5, 0.0, 0.0])
RADIUS = 0.04


def _points(seed: int, n: int = 60) -> np.ndarray:
    """Points in the common view, seen by one camera only, by neither, behind a camera, at a
    camera and in front of a camera closer than the ball's radius."""
    rng = np.random.default_rng(seed)
    near = CENTRE + rng.uniform([-0.5, -0.6, -0.4], [0.5, 0.6, 0.4], (n, 3))
    wide = CENTRE + rng.uniform([-2.0, -3.0, -2.0], [2.0, 3.0, 2.0], (n // 2, 3))
    special = [CENTRE + [0.0, 0.0, 3.0]]
    for cam in CAMERAS:
        special += [cam.position - 0.5 * cam.axis, cam.position,
                    cam.position + 0.5 * RADIUS * cam.axis]
    return np.vstack([near, wide, special])


def _assert_same(batch: StereoMeasurement, single: StereoMeasurement) -> None:
    assert batch.status is single.status, (batch, single)
    assert batch.message == single.message
    assert batch.camera_status == single.camera_status
    assert batch.stamp == single.stamp
    assert (batch.position is None) == (single.position is None)
    if single.position is not None:
        np.testing.assert_allclose(batch.position, single.position, rtol=0.0, atol=1e-12)
    for a, b in zip(batch.pixels, single.pixels, strict=True):
        assert (a is None) == (b is None)
        if b is not None:
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9)
    assert (batch.reprojection_px is None) == (single.reprojection_px is None)
    if single.reprojection_px is not None:
        assert batch.reprojection_px == pytest.approx(single.reprojection_px, rel=1e-7,
                                                      abs=1e-9)


def test_sphere_image_centres_solve_each_points_conic() -> None:
    """The closed form against the 2x2 solve of the conic, point by point."""
    for cam in CAMERAS:
        pts = _points(1)
        got = sphere_image_centre(cam, pts, RADIUS)
        for p, g in zip(pts, got, strict=True):
            C = cam.to_camera(p)[0]
            k = float(C @ C) - RADIUS ** 2
            if C[2] <= RADIUS or k <= 0.0:
                assert np.all(np.isnan(g)), p
                continue
            xy = np.linalg.solve(np.outer(C[:2], C[:2]) - k * np.eye(2), -C[2] * C[:2])
            want = (cam.model.fx * xy[0] + cam.model.cx, cam.model.fy * xy[1] + cam.model.cy)
            np.testing.assert_allclose(g, want, rtol=0.0, atol=1e-8)
        assert np.isnan(got).any() and np.isfinite(got).any()


def test_silhouettes_lie_on_each_spheres_tangent_cone() -> None:
    cam = CAMERAS[1]
    pts = _points(2)
    rings = silhouettes(cam, pts, RADIUS)
    assert rings.shape == (len(pts), 24, 2)
    n_front = 0
    for p, ring in zip(pts, rings, strict=True):
        single = silhouette(cam, p, RADIUS)
        c = cam.to_camera(p)[0]
        if single is None:
            assert np.all(np.isnan(ring))
            assert c[2] <= RADIUS or np.linalg.norm(c) <= RADIUS
            continue
        n_front += 1
        np.testing.assert_allclose(ring, single, rtol=0.0, atol=1e-9)
        if not np.all((ring > -100.0) & (ring < 740.0)):
            continue  # far outside the image, where the inverse distortion is not accurate
        # each outline pixel's ray touches the sphere: its angle to the centre's direction is
        # the sphere's angular radius
        rays = cam.rays(ring)
        cosang = rays @ (c / np.linalg.norm(c))
        np.testing.assert_allclose(np.arccos(np.clip(cosang, -1, 1)),
                                   math.asin(RADIUS / np.linalg.norm(c)), atol=1e-9)
    assert n_front >= len(pts) // 2
    assert np.all(np.isnan(silhouettes(cam, cam.position.reshape(1, 3), RADIUS)))


@pytest.mark.parametrize("rig_name, pixel_sigma", [("ideal", 0.0), ("ideal", 0.7),
                                                   ("off", 0.0), ("off", 0.7)])
def test_many_frames_measure_as_each_frame_alone(rig_name: str, pixel_sigma: float) -> None:
    rig = {"ideal": IDEAL, "off": OFF}[rig_name]
    pts = _points(3)
    stamps = 0.0625 * np.arange(len(pts)) - 1.0
    seeds = [int(s) for s in np.random.default_rng(4).integers(0, 2 ** 62, len(pts))]
    batch = rig.observe_many(pts, stamps, seeds, pixel_sigma=pixel_sigma)
    assert len(batch) == len(pts)
    for p, t, s, m in zip(pts, stamps, seeds, batch, strict=True):
        _assert_same(m, rig.observe(p, stamp=float(t), seed=s, pixel_sigma=pixel_sigma,
                                    render=False))
    kinds = {m.status for m in batch}
    assert {StereoStatus.OK, StereoStatus.TARGET_LOST} <= kinds
    lost = {m.lost for m in batch if m.status is StereoStatus.TARGET_LOST}
    assert {(0,), (1,), (0, 1)} <= lost  # one camera, the other, both
    if rig is OFF and pixel_sigma > 0:
        assert StereoStatus.INCONSISTENT in kinds


def test_many_estimates_are_each_estimate() -> None:
    """Pixel pairs whose rays meet, miss, or meet behind the cameras."""
    rng = np.random.default_rng(5)
    pts = _points(6)[:60]
    pts = pts[np.all(np.isfinite(np.hstack([sphere_image_centre(c, pts, RADIUS)
                                            for c in CAMERAS])), axis=1)]
    n = len(pts)
    a, b = (sphere_image_centre(c, pts, RADIUS) for c in CAMERAS)
    a[n // 2:] += rng.normal(0.0, 3.0, (n - n // 2, 2))  # the first half exact
    b[-10:] = rng.uniform([0.0, 0.0], [640.0, 480.0], (10, 2))  # anything
    # the images of points behind both cameras, as the projection matrices make them
    mid = 0.5 * (CAMERAS[0].position + CAMERAS[1].position)
    back = mid - CAMERAS[0].axis - CAMERAS[1].axis + rng.normal(0.0, 0.2, (5, 3))
    hom = np.hstack([back, np.ones((5, 1))])
    a, b = (np.vstack([x, (c.P @ hom.T)[:2].T / (c.P @ hom.T)[2][:, None]])
            for x, c in ((a, CAMERAS[0]), (b, CAMERAS[1])))
    n += 5
    for rig in (IDEAL, OFF):
        X, err = rig.estimate_many(a, b)
        assert X.shape == (n, 3) and err.shape == (n,)
        behind = 0
        for i in range(n):
            Xi, ei = rig.estimate(a[i:i + 1], b[i:i + 1])
            np.testing.assert_allclose(X[i], Xi[0], rtol=1e-12, atol=1e-12)
            assert err[i] == pytest.approx(ei, rel=1e-7, abs=1e-9)
            behind += int(min(c.depth(Xi)[0] for c in rig.calibrated) <= 0.0)
        assert behind > 0 and np.any(err > 1.0)
    assert np.any(IDEAL.estimate_many(a, b)[1] < 1e-6)


def test_bad_batches_are_refused_naming_the_argument() -> None:
    pts = np.array([CENTRE, CENTRE])
    with pytest.raises(ParameterError, match=r"^points: coordinate \[1, 2\]"):
        IDEAL.observe_many([CENTRE, [1.0, 0.0, math.nan]], [0.0, 0.1], [1, 2])
    with pytest.raises(ParameterError, match="^stamps"):
        IDEAL.observe_many(pts, [0.0], [1, 2])
    with pytest.raises(ParameterError, match="^stamps"):
        IDEAL.observe_many(pts, [0.0, math.inf], [1, 2])
    with pytest.raises(ParameterError, match="^seeds"):
        IDEAL.observe_many(pts, [0.0, 0.1], [1, -2])
    with pytest.raises(ParameterError, match="^pixel_sigma"):
        IDEAL.observe_many(pts, [0.0, 0.1], [1, 2], pixel_sigma=-1.0)
    with pytest.raises(ParameterError, match="^ideal_b"):
        IDEAL.estimate_many(np.zeros((2, 2)), np.zeros((3, 2)))
    assert IDEAL.observe_many(np.empty((0, 3)), [], []) == []
