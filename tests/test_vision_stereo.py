"""Stereo vision: posed cameras, 3D rendering, rig calibration, triangulation, statuses."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from castopt.errors import ParameterError
from castopt.vision import BLUE_TARGET, CameraModel, detect_blobs
from castopt.vision.pose import PosedCamera, rotation_z
from castopt.vision.render import Chessboard
from castopt.vision.render3d import (
    BoardPose,
    Sphere,
    render_board,
    render_spheres,
    silhouette,
    sphere_image_centre,
)
from castopt.vision.stereo import (
    DEFAULT_LENS,
    StereoConfig,
    StereoRig,
    StereoStatus,
    _first_square_is_dark,
    board_corners,
    default_boards,
    default_cameras,
    default_rig,
)

CAMERAS = default_cameras()
#: A rig that knows its cameras exactly (no calibration): isolates the geometry.
IDEAL = StereoRig(truth=CAMERAS, calibrated=CAMERAS)
CENTRE = np.array([1.5, 0.0, 0.0])
GREY = (90.0, 90.0, 90.0)


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    """The default rig calibrated from rendered images (~5 s, once per process)."""
    return default_rig()


def _points_at_2_to_3_m(n: int, seed: int, margin_px: float = 25.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = CENTRE + rng.uniform([-0.6, -0.7, -0.5], [0.6, 0.7, 0.5])
        d = [np.linalg.norm(p - c.position) for c in CAMERAS]
        if 2.0 <= min(d) and max(d) <= 3.0 and IDEAL.in_view(p, margin_px)[0]:
            out.append(p)
    return np.array(out)


# ---------------------------------------------------------------------- posed cameras
def test_look_at_centres_the_target_and_the_projection_matrix_agrees_with_opencv() -> None:
    cam = CAMERAS[0]
    np.testing.assert_allclose(cam.ideal_project(CENTRE)[0], [cam.model.cx, cam.model.cy],
                               atol=1e-9)
    assert cam.depth(CENTRE)[0] == pytest.approx(2.5, abs=1e-12)
    pts = _points_at_2_to_3_m(20, seed=1)
    hom = (cam.P @ np.column_stack([pts, np.ones(len(pts))]).T).T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:], cam.ideal_project(pts), atol=1e-9)
    rvec, _ = cv2.Rodrigues(cam.R)
    want, _ = cv2.projectPoints(pts, rvec, cam.t, cam.model.K, cam.model.dist)
    np.testing.assert_allclose(cam.project(pts), want.reshape(-1, 2), atol=1e-6)
    # the image's up is the world's up, and the left camera is on the left
    up = cam.ideal_project(CENTRE + [0.0, 0.0, 0.1])[0]
    assert up[1] < cam.model.cy
    assert CAMERAS[0].position[1] < 0 < CAMERAS[1].position[1]


def test_points_behind_the_camera_project_to_nan() -> None:
    cam = CAMERAS[0]
    behind = cam.position - 1.0 * cam.axis
    assert np.all(np.isnan(cam.project(behind)))
    assert not cam.in_view(behind)[0]


@settings(max_examples=40, deadline=None)
@given(u=st.floats(0.0, 639.0), v=st.floats(0.0, 479.0), k1=st.floats(-0.15, 0.05),
       k2=st.floats(-0.02, 0.03), depth=st.floats(0.5, 5.0))
def test_rays_invert_the_projection(u: float, v: float, k1: float, k2: float,
                                    depth: float) -> None:
    cam = PosedCamera.look_at(CameraModel(k1=k1, k2=k2), (3.0, -1.0, 1.2), CENTRE)
    d = cam.rays(np.array([[u, v]]))[0]
    world = cam.position + depth * (cam.R.T @ d)
    np.testing.assert_allclose(cam.project(world)[0], [u, v], atol=1e-6)


def test_a_rotated_camera_sees_the_rotated_world() -> None:
    pts = _points_at_2_to_3_m(10, seed=2)
    for cam in CAMERAS:
        turned = cam.rotated_about_z(1.1)
        np.testing.assert_allclose(turned.project(pts @ rotation_z(1.1).T), cam.project(pts),
                                   atol=1e-9)


def test_bad_poses_are_refused_naming_the_field() -> None:
    with pytest.raises(ParameterError, match="camera.R"):
        PosedCamera(DEFAULT_LENS, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ParameterError, match=r"camera.t.*finite"):
        PosedCamera(DEFAULT_LENS, np.eye(3), [0.0, np.nan, 0.0])
    with pytest.raises(ParameterError, match="camera.up"):
        PosedCamera.look_at(DEFAULT_LENS, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="camera.target"):
        PosedCamera.look_at(DEFAULT_LENS, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0))


# ---------------------------------------------------------------------- rendering
def test_sphere_image_centre_is_the_centre_of_the_outline_ellipse() -> None:
    cam = CAMERAS[1].__class__(model=DEFAULT_LENS.without_distortion(), R=CAMERAS[1].R,
                               t=CAMERAS[1].t)
    corner = cam.position + 2.5 * (cam.R.T @ cam.rays(np.array([[40.0, 40.0]]))[0])
    for p, r in ((CENTRE, 0.04), (corner, 0.04), (corner, 0.2)):
        ring = silhouette(cam, p, r, n=720)
        (cu, cv), _, _ = cv2.fitEllipse(ring.astype(np.float32))
        want = sphere_image_centre(cam, p, r)[0]
        np.testing.assert_allclose(want, [cu, cv], atol=2e-3)
    # in the corner the ellipse centre is off the projection of the sphere's centre (the test
    # can tell the two apart), on the axis it is not
    assert np.linalg.norm(sphere_image_centre(cam, corner, 0.04)[0]
                          - cam.ideal_project(corner)[0]) > 0.1
    assert np.linalg.norm(sphere_image_centre(cam, CENTRE, 0.04)[0]
                          - cam.ideal_project(CENTRE)[0]) < 1e-9


def test_the_ball_is_rendered_where_its_image_centre_is() -> None:
    cam = CAMERAS[0]
    errs = []
    for k, p in enumerate(_points_at_2_to_3_m(12, seed=4)):
        frame = render_spheres(cam, [Sphere(tuple(p), 0.04)], seed=k)
        (blob,) = detect_blobs(frame, BLUE_TARGET)
        want = cam.model.distort_pixels(sphere_image_centre(cam, p, 0.04)[0])
        errs.append(np.hypot(*(np.array(blob.centroid) - want)))
    assert np.sqrt(np.mean(np.square(errs))) < 0.05  # px


def test_nearer_spheres_hide_farther_ones() -> None:
    cam = CAMERAS[0]
    near = cam.position + 1.0 * cam.axis
    frame = render_spheres(cam, [Sphere(tuple(near), 0.05, GREY), Sphere(tuple(CENTRE), 0.04)],
                           noise_sigma=0.0)
    assert detect_blobs(frame, BLUE_TARGET) == []
    frame = render_spheres(cam, [Sphere(tuple(CENTRE), 0.04)], noise_sigma=0.0)
    assert len(detect_blobs(frame, BLUE_TARGET)) == 1
    with pytest.raises(ParameterError, match="inside the sphere"):
        render_spheres(cam, [Sphere(tuple(cam.position), 0.1)])


def test_board_corners_are_found_where_the_camera_projects_them_in_board_order() -> None:
    board = Chessboard()
    for cam in CAMERAS:
        for k, pose in enumerate(default_boards(CAMERAS, board)):
            frame = render_board(cam, board, pose, seed=k)
            corners, _ = board_corners(frame, board)
            want = cam.project(pose.world_points(board))
            assert np.abs(corners - want).max() < 0.2  # px, and not a half turn
            turned = corners.reshape(board.rows, board.cols, 2)[::-1, ::-1].reshape(-1, 2)
            assert _first_square_is_dark(frame, corners, board)
            assert not _first_square_is_dark(frame, turned, board)


def test_a_board_seen_from_behind_is_not_drawn() -> None:
    board = Chessboard()
    front = default_boards(CAMERAS, board)[0]
    back = BoardPose(front.origin, tuple(-np.asarray(front.x_axis)), front.y_axis)
    assert board_corners(render_board(CAMERAS[0], board, back), board) is None


# ---------------------------------------------------------------------- calibration
def test_calibration_estimates_the_cameras_from_images(rig: StereoRig) -> None:
    for cal, truth in zip(rig.calibration, rig.truth, strict=True):
        est = cal.camera
        assert cal.pnp_rms_px < 0.1 and cal.n_corners == 3 * 54
        assert np.linalg.norm(est.position - truth.position) < 3e-3  # m
        rot, _ = cv2.Rodrigues(est.R @ truth.R.T)
        assert np.linalg.norm(rot) < 5e-4  # rad
        assert abs(est.model.fx - truth.model.fx) < 1.0
        assert abs(est.model.k1 - truth.model.k1) < 5e-3
        # estimated, not copied
        assert np.linalg.norm(est.position - truth.position) > 1e-7
        assert est.model.fx != truth.model.fx
    Pa, Pb = rig.projection_matrices
    assert Pa.shape == Pb.shape == (3, 4)


def test_rendered_triangulation_is_within_a_millimetre_at_2_to_3_m(rig: StereoRig) -> None:
    pts = _points_at_2_to_3_m(16, seed=5)
    errs = []
    for k, p in enumerate(pts):
        m = rig.observe(p, stamp=k / 16, seed=k)
        assert m.status is StereoStatus.OK, m.message
        assert m.reprojection_px < 0.3
        errs.append(np.linalg.norm(m.as_array() - p))
    # the benchmark's acceptance is 2 mm RMS (bench/bench_stereo.py); measured ~0.15 mm
    assert np.sqrt(np.mean(np.square(errs))) < 0.5e-3
    assert max(errs) < 1e-3


def test_the_sphere_correction_removes_the_ellipse_offset() -> None:
    corner = CAMERAS[0].position + 2.5 * (CAMERAS[0].R.T
                                          @ CAMERAS[0].rays(np.array([[60.0, 60.0]]))[0])
    assert IDEAL.in_view(corner, 20)[0]
    exact = IDEAL.observe(corner, render=False)
    plain = IDEAL.with_config(StereoConfig(correct_sphere=False)).observe(corner, render=False)
    assert np.linalg.norm(exact.as_array() - corner) < 1e-7
    assert np.linalg.norm(plain.as_array() - corner) > 1e-5


@settings(max_examples=60, deadline=None)
@given(x=st.floats(0.9, 2.1), y=st.floats(-0.7, 0.7), z=st.floats(-0.5, 0.5))
def test_any_point_in_the_common_view_is_triangulated(x: float, y: float, z: float) -> None:
    p = np.array([x, y, z])
    assume(IDEAL.in_view(p, margin_px=20.0)[0])
    m = IDEAL.observe(p, render=False)
    assert m.ok, m.message
    np.testing.assert_allclose(m.as_array(), p, atol=1e-7)
    # the linear triangulation itself, from the projections of the point
    X = IDEAL.triangulate(CAMERAS[0].ideal_project(p), CAMERAS[1].ideal_project(p))
    np.testing.assert_allclose(X[0], p, atol=1e-8)


@settings(max_examples=12, deadline=None)
@given(x=st.floats(1.0, 2.0), y=st.floats(-0.5, 0.5), z=st.floats(-0.4, 0.4),
       seed=st.integers(0, 2**31))
def test_any_rendered_point_in_the_common_view_is_triangulated_by_the_calibrated_rig(
        rig: StereoRig, x: float, y: float, z: float, seed: int) -> None:
    p = np.array([x, y, z])
    assume(rig.in_view(p, margin_px=20.0)[0])
    m = rig.observe(p, seed=seed)
    assert m.ok, m.message
    assert np.linalg.norm(m.as_array() - p) < 1.5e-3


@settings(max_examples=30, deadline=None)
@given(index=st.integers(0, 2), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_inputs_are_refused_naming_the_argument(index: int, bad: float) -> None:
    p = [1.5, 0.0, 0.0]
    p[index] = bad
    with pytest.raises(ParameterError, match=rf"point: coordinate \[0, {index}\]"):
        IDEAL.observe(p)
    with pytest.raises(ParameterError, match="point"):
        IDEAL.render(p)
    pix = np.array([[320.0, 240.0]])
    bad_pix = pix.copy()
    bad_pix[0, index % 2] = bad
    with pytest.raises(ParameterError, match="ideal_b"):
        IDEAL.triangulate(pix, bad_pix)
    with pytest.raises(ParameterError, match="stamp"):
        IDEAL.observe(CENTRE, stamp=bad)
    with pytest.raises(ParameterError, match="pixel_sigma"):
        IDEAL.observe(CENTRE, pixel_sigma=bad)
    with pytest.raises(ParameterError, match="sphere.centre"):
        Sphere((1.0, bad, 0.0), 0.04)


# ---------------------------------------------------------------------- statuses
def _in_one_camera_only(rig: StereoRig, which: int) -> np.ndarray:
    cam, other = rig.truth[which], rig.truth[1 - which]
    for depth in (2.5, 2.0, 1.5, 1.0):
        for v in (240.0, 120.0, 360.0):
            for u in np.linspace(40.0, 600.0, 57):
                p = cam.position + depth * (cam.R.T @ cam.rays(np.array([[u, v]]))[0])
                if cam.in_view(p, 40)[0] and not other.in_view(p, -40)[0]:
                    return p
    raise AssertionError("no point seen by one camera only")


@pytest.mark.parametrize("which", [0, 1])
def test_a_camera_that_loses_the_target_is_named(which: int) -> None:
    p = _in_one_camera_only(IDEAL, which)
    for render in (True, False):
        m = IDEAL.observe(p, render=render)
        assert m.status is StereoStatus.TARGET_LOST and m.position is None
        assert m.lost == (1 - which,)
        assert np.all(np.isnan(m.as_array()))
        assert m.pixels[which] is not None and m.pixels[1 - which] is None
    both = IDEAL.observe(CENTRE + [0.0, 0.0, 3.0])
    assert both.status is StereoStatus.TARGET_LOST and both.lost == (0, 1)


def test_an_occluded_ball_is_occluded_and_a_second_ball_ambiguous() -> None:
    c0 = CAMERAS[0].position
    d = (CENTRE - c0) / np.linalg.norm(CENTRE - c0)
    side = np.cross(d, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    cut = Sphere(tuple(c0 + 1.0 * d + 0.035 * side), 0.03, GREY)  # hides ~a third of the ball
    m = IDEAL.observe(CENTRE, extra=[cut])
    assert m.status is StereoStatus.OCCLUDED and m.camera_status == ("occluded", "ok"), m
    hidden = Sphere(tuple(c0 + 1.0 * d), 0.03, GREY)
    m = IDEAL.observe(CENTRE, extra=[hidden])
    assert m.status is StereoStatus.TARGET_LOST and m.lost == (0,)
    clear = Sphere(tuple(c0 + 1.0 * d + 0.08 * side), 0.03, GREY)
    assert IDEAL.observe(CENTRE, extra=[clear]).ok
    m = IDEAL.observe(CENTRE, extra=[Sphere((1.5, 0.3, 0.1), 0.04)])
    assert m.status is StereoStatus.AMBIGUOUS and "2 blue blobs" in m.message
    # two balls whose images touch in one camera: one blob, too large
    touching = CENTRE + 0.07 * side
    m = IDEAL.observe(CENTRE, extra=[Sphere(tuple(touching), 0.04)])
    assert m.status is StereoStatus.AMBIGUOUS


def test_rays_that_do_not_meet_are_inconsistent() -> None:
    a, _ = IDEAL.render(CENTRE, seed=1)
    _, b = IDEAL.render(CENTRE + [0.0, 0.0, 0.05], seed=1)  # across the epipolar lines
    m = IDEAL.measure((a, b), stamp=0.5)
    assert m.status is StereoStatus.INCONSISTENT and m.reprojection_px > 1.0
    assert m.stamp == 0.5 and m.position is None
    assert IDEAL.measure(IDEAL.render(CENTRE, seed=1)).ok


def test_bad_frames_are_reported() -> None:
    a, b = IDEAL.render(CENTRE)
    m = IDEAL.measure((a.astype(np.float32), b))
    assert m.status is StereoStatus.BAD_FRAME and m.camera_status[0] == "bad_frame"
    m = IDEAL.measure((a, b[:100]))
    assert m.status is StereoStatus.BAD_FRAME and "640x100" in m.message
    with pytest.raises(ParameterError, match="frames"):
        IDEAL.measure((a,))


def test_pixel_sigma_for_gives_the_requested_error() -> None:
    for sigma_m in (0.002, 0.006):
        s = IDEAL.pixel_sigma_for(CENTRE, sigma_m)
        rig = IDEAL.with_config(StereoConfig(max_reprojection_px=max(1.0, 6 * s)))
        errs = np.array([rig.observe(CENTRE, seed=k, pixel_sigma=s, render=False).as_array()
                         - CENTRE for k in range(400)])
        per_axis = float(np.sqrt(np.mean(errs ** 2)))
        assert per_axis == pytest.approx(sigma_m, rel=0.12)
    assert IDEAL.pixel_sigma_for(CENTRE, 0.004) > IDEAL.pixel_sigma_for(CENTRE, 0.002)


def test_the_rotated_rig_measures_the_rotated_world(rig: StereoRig) -> None:
    turned = rig.rotated(2.0)
    Rz = rotation_z(2.0)
    for p in _points_at_2_to_3_m(5, seed=6):
        m0 = rig.observe(p, seed=3, render=False)
        m1 = turned.observe(Rz @ p, seed=3, render=False)
        np.testing.assert_allclose(m1.as_array(), Rz @ m0.as_array(), atol=1e-9)
    assert turned.calibration[0].camera.position == pytest.approx(
        Rz @ rig.calibration[0].camera.position)


def test_bad_settings_are_refused_naming_the_field() -> None:
    with pytest.raises(ParameterError, match="stereo.ball_radius"):
        StereoConfig(ball_radius=0.0)
    with pytest.raises(ParameterError, match="stereo.shape_range"):
        StereoConfig(shape_range=(1.1, 1.2))
    with pytest.raises(ParameterError, match="stereo.max_reprojection_px"):
        StereoConfig(max_reprojection_px=math.nan)
    with pytest.raises(ParameterError, match="rig.calibrated"):
        StereoRig(truth=CAMERAS, calibrated=(CAMERAS[0], CAMERAS[0]))
    with pytest.raises(ParameterError, match="half_angle"):
        default_cameras(half_angle=0.0)
