"""Camera model and renderer: analytic projections, round trips, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from castopt.errors import ParameterError
from castopt.vision import DEFAULT_MARKERS, CameraModel, Renderer, SceneOptions
from castopt.vision.render import BLUE, WALL


def test_fronto_parallel_projection_is_the_pinhole_formula() -> None:
    cam = CameraModel()
    X, Y, Z = cam.position
    pts = np.array([[X + 0.5, Y], [X, Y + 0.4], [X - 1.2, Y - 0.9]])
    px = cam.project(pts)
    f = cam.fx
    expected = np.column_stack([cam.cx + f * (pts[:, 0] - X) / Z, cam.cy - f * (pts[:, 1] - Y) / Z])
    np.testing.assert_allclose(px, expected, atol=1e-9)


def test_plane_homography_agrees_with_projection() -> None:
    cam = CameraModel(yaw=0.05, pitch=-0.04, roll=0.02, position=(0.9, 1.2, 3.1))
    pts = np.random.default_rng(0).uniform([-0.5, 0.0], [2.5, 2.2], (50, 2))
    G = cam.plane_to_ideal_homography()
    hom = (G @ np.column_stack([pts, np.ones(50)]).T).T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:], cam.project(pts), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-0.5, 2.5), y=st.floats(0.0, 2.2), k1=st.floats(-0.2, 0.05),
    k2=st.floats(-0.02, 0.03), yaw=st.floats(-0.08, 0.08), pitch=st.floats(-0.08, 0.08),
)
def test_project_back_project_round_trip(x: float, y: float, k1: float, k2: float, yaw: float,
                                         pitch: float) -> None:
    cam = CameraModel(k1=k1, k2=k2, yaw=yaw, pitch=pitch)
    back = cam.back_project(cam.project(np.array([x, y])))
    assert np.hypot(*(back - [x, y])) < 1e-6


def test_workspace_and_markers_are_inside_the_frame() -> None:
    cam = CameraModel()
    corners = np.array([[-0.5, 0.0], [2.5, 0.0], [-0.5, 2.2], [2.5, 2.2]])
    for pts in (corners, DEFAULT_MARKERS):
        px = cam.project(pts)
        assert np.all(px[:, 0] > 20) and np.all(px[:, 0] < cam.width - 20)
        assert np.all(px[:, 1] > 20) and np.all(px[:, 1] < cam.height - 20)


def test_pixel_footprint_is_depth_over_focal_length() -> None:
    cam = CameraModel()
    assert cam.metres_per_pixel() == pytest.approx(cam.position[2] / cam.fx, rel=1e-6)


@pytest.mark.parametrize(("field", "value"), [
    ("fx", 0.0), ("fx", float("nan")), ("width", 8), ("cx", 700.0), ("k1", 1.5), ("yaw", 2.0),
    ("position", (1.0, 1.0, -3.0)),
])
def test_bad_camera_parameters_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ParameterError, match=f"camera.{field}"):
        CameraModel(**{field: value})


def test_bad_scene_options_name_the_field() -> None:
    with pytest.raises(ParameterError, match="scene.noise_sigma"):
        SceneOptions(noise_sigma=-1.0)
    with pytest.raises(ParameterError, match="scene.gain"):
        SceneOptions(gain=0.0)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CameraModel())


def test_render_is_deterministic_for_a_seed(renderer: Renderer) -> None:
    a = renderer.render((1.0, 1.0), seed=3)
    b = renderer.render((1.0, 1.0), seed=3)
    c = renderer.render((1.0, 1.0), seed=4)
    assert a.dtype == np.uint8 and a.shape == (480, 640, 3)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_render_noise_has_the_requested_sigma(renderer: Renderer) -> None:
    clean = renderer.render(None, SceneOptions(noise_sigma=0.0)).astype(float)
    noisy = renderer.render(None, SceneOptions(noise_sigma=2.0), seed=1).astype(float)
    wall = clean[100:200, 200:400]
    assert np.allclose(wall, WALL, atol=0.51)  # the wall colour, quantised
    diff = (noisy - clean)[100:200, 200:400]
    assert diff.std() == pytest.approx(2.0, rel=0.05)


def test_target_is_drawn_where_the_camera_projects_it(renderer: Renderer) -> None:
    frame = renderer.render((1.6, 0.7), SceneOptions(noise_sigma=0.0))
    u, v = np.rint(renderer.camera.project(np.array([1.6, 0.7]))).astype(int)
    np.testing.assert_allclose(frame[v, u], BLUE, atol=1.0)
    # the disc's radius in pixels is r f / Z: 4 cm at 3 m with f = 480 px is 6.4 px
    assert np.allclose(frame[v, u + 9], WALL, atol=1.0)
    assert np.allclose(frame[v, u + 5], BLUE, atol=1.0)
