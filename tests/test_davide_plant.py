"""The DAVIDE plant (numba, 1 kHz): agreement with the flight kernel, wind, saturation, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from castopt.core import davide_plant as dp
from castopt.core.davide import rk4_piecewise
from castopt.errors import ParameterError
from castopt.models.davide import DavideGeometry, attachment_points, throw_state

ALPHA = 0.7
DT = 1e-3


def _nominal(g: float = 9.81) -> tuple[DavideGeometry, np.ndarray, np.ndarray]:
    geom = DavideGeometry(g=g)
    attach = np.vstack(attachment_points(ALPHA, geom.b))
    return geom, attach, throw_state(ALPHA, geom)


@pytest.mark.parametrize("g", [0.0, 9.81])
def test_without_error_or_wind_the_plant_is_the_flight_kernel(g: float) -> None:
    geom, attach, x0 = _nominal(g)
    params = dp.plant_params(attach, geom.m, geom.g, geom.u_max)
    durations = np.array([0.12, 0.31, 0.07, 0.2])
    levels = np.array([[10.0, 0.0, 3.0], [0.0, 10.0, 10.0], [5.0, 5.0, 0.0], [0.0, 0.0, 0.0]])
    steps = 40
    want = rk4_piecewise(x0, durations, levels, attach, geom.m, geom.g, steps)
    x, got = x0.copy(), [x0.copy()]
    for duration, level in zip(durations, levels, strict=True):
        for _ in range(steps):
            x = dp.step(x, level, duration / steps, params)
        got.append(x.copy())
    np.testing.assert_allclose(np.array(got), want, rtol=0.0, atol=1e-12)
    # one arc at 1 kHz through the loop kernel
    one = rk4_piecewise(x0, np.array([0.5]), levels[:1], attach, geom.m, geom.g, 500)
    run = dp.simulate(x0, np.repeat(levels[:1], 500, axis=0), DT, params)
    assert np.abs(run[-1] - one[-1]).max() <= 1e-12
    # and it moved: the comparison is not of two resting states
    assert np.linalg.norm(run[-1, :3] - x0[:3]) > 0.1


def test_the_first_integral_holds_with_constant_tensions_and_wind() -> None:
    geom, attach, x0 = _nominal()
    wind = (0.4, -0.3)
    params = dp.plant_params(attach, geom.m, geom.g, geom.u_max, wind=wind)
    u = np.array([4.0, 7.0, 12.0])  # 12 N is clipped to u_max = 10 N
    states = dp.simulate(x0, np.tile(u, (800, 1)), DT, params)
    e = dp.first_integral(states, u, params)
    scale = float(np.abs(e).max() + 0.5 * geom.m * np.sum(x0[3:] ** 2))
    assert np.abs(e - e[0]).max() < 1e-9 * scale
    # the same integral without the wind's work, or with the unclipped tension, drifts
    still = dp.plant_params(attach, geom.m, geom.g, geom.u_max)
    assert np.abs(dp.first_integral(states, u, still) - dp.first_integral(states[:1], u, still)
                  ).max() > 1e-3 * scale
    dist = np.linalg.norm(states[:, None, :3] - attach[None], axis=2)
    unclipped = e + dist @ (u - np.minimum(u, geom.u_max))  # as if the cable pulled 12 N
    assert np.abs(unclipped - unclipped[0]).max() > 1e-3 * scale


@pytest.mark.parametrize("g", [0.0, 9.81])
def test_slack_cables_and_wind_give_the_ballistic_drift(g: float) -> None:
    geom, attach, x0 = _nominal(g)
    wind = np.array([0.5, -0.2])
    m = geom.m * 1.05
    params = dp.plant_params(attach, geom.m, geom.g, geom.u_max, mass_error=0.05, wind=wind)
    n = 700
    states = dp.simulate(x0, np.zeros((n, 3)), DT, params)
    t = DT * np.arange(n + 1)
    acc = np.array([wind[0] / m, wind[1] / m, -g])
    want = x0[:3] + np.outer(t, x0[3:]) + 0.5 * np.outer(t ** 2, acc)
    np.testing.assert_allclose(states[:, :3], want, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(states[:, 3:], x0[3:] + np.outer(t, acc), rtol=0.0, atol=1e-12)
    # the wind's share of the drift after 0.7 s: F / m t^2 / 2 = 0.117 m along x
    assert states[-1, 0] - (x0[0] + 0.7 * x0[3]) == pytest.approx(0.5 * 0.5 / m * 0.49,
                                                                 abs=1e-12)


def test_the_plant_saturates_the_tensions() -> None:
    geom, attach, x0 = _nominal()
    params = dp.plant_params(attach, geom.m, geom.g, geom.u_max)
    clipped = dp.step(x0, [10.0, 0.0, 3.0], DT, params)
    np.testing.assert_array_equal(dp.step(x0, [25.0, -3.0, 3.0], DT, params), clipped)
    # the kernel: NaN -> slack, +inf -> u_max
    out = np.empty(6)
    dp.plant_advance(x0, np.array([math.inf, math.nan, 3.0]), DT, params, 1, out)
    np.testing.assert_array_equal(out, clipped)
    assert not np.array_equal(clipped, dp.step(x0, [9.0, 0.0, 3.0], DT, params))


@settings(max_examples=60, deadline=None)
@given(u=st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3),
       u_max=st.floats(0.5, 50.0))
def test_any_command_acts_as_its_clip_to_the_bounds(u: list[float], u_max: float) -> None:
    geom, attach, x0 = _nominal()
    params = dp.plant_params(attach, geom.m, geom.g, u_max)
    got = dp.step(x0, u, 5 * DT, params, substeps=5)
    want = dp.step(x0, np.clip(u, 0.0, u_max), 5 * DT, params, substeps=5)
    np.testing.assert_array_equal(got, want)
    assert np.all(np.isfinite(got))


def test_model_errors_move_the_mass_and_the_attachment_points() -> None:
    geom, attach, x0 = _nominal()
    scale = dp.attachment_scale(attach)
    assert scale == pytest.approx(2 * geom.b / math.sqrt(3), rel=1e-12)  # the circumradius
    err = np.array([[0.05, -0.05, 0.0], [0.0, 0.02, -0.03], [-0.05, 0.0, 0.05]])
    params = dp.plant_params(attach, geom.m, geom.g, geom.u_max, mass_error=-0.05,
                             attach_error=err)
    assert params[dp.MASS] == pytest.approx(0.95 * geom.m, rel=1e-15)
    np.testing.assert_allclose(params[dp.ATTACH].reshape(3, 3), attach + err * scale,
                               atol=1e-15)
    nominal = dp.plant_params(attach, geom.m, geom.g, geom.u_max)
    u = np.tile([6.0, 6.0, 6.0], (300, 1))
    drift = np.linalg.norm(dp.simulate(x0, u, DT, params)[-1, :3]
                           - dp.simulate(x0, u, DT, nominal)[-1, :3])
    assert 1e-3 < drift < 0.2


def test_the_batch_kernel_is_the_loop_kernel_per_trial() -> None:
    geom, attach, x0 = _nominal()
    rng = np.random.default_rng(3)
    b, n = 4, 120
    params = np.array([dp.plant_params(attach, geom.m, geom.g, geom.u_max,
                                       mass_error=rng.uniform(-0.05, 0.05),
                                       attach_error=rng.uniform(-0.05, 0.05, (3, 3)),
                                       wind=rng.uniform(-0.3, 0.3, 2)) for _ in range(b)])
    controls = rng.uniform(-2.0, 12.0, (b, n, 3))
    x0s = np.tile(x0, (b, 1)) + rng.normal(0.0, 0.01, (b, 6))
    batch = dp.plant_run_batch(x0s, controls, DT, params, 1)
    for i in range(b):
        np.testing.assert_array_equal(batch[i], dp.plant_run(x0s[i], controls[i], DT,
                                                             params[i], 1))
    assert not np.allclose(batch[0], batch[1])


@pytest.mark.parametrize("kwargs, field, expected", [
    ({"mass_error": 0.3}, "mass_error", r"\[-0.2, 0.2\]"),
    ({"mass_error": math.nan}, "mass_error", r"\[-0.2, 0.2\]"),
    ({"attach_error": np.full((3, 3), 0.01) + np.eye(3) * 0.3}, "attach_error",
     r"entry \[0, 0\].*\[-0.2, 0.2\]"),
    ({"attach_error": np.zeros((2, 3))}, "attach_error", r"\(3, 3\)"),
    ({"wind": (11.0, 0.0)}, "wind", "at most u_max"),
    ({"wind": (math.inf, 0.0)}, "wind", "finite"),
    ({"wind": (0.1, 0.0, 0.0)}, "wind", r"\(F_x, F_y\)"),
    ({"m": 0.0}, "m", "> 0 kg"),
    ({"g": -1.0}, "g", ">= 0"),
    ({"u_max": math.nan}, "u_max", "> 0 N"),
    ({"attach": np.zeros((3, 3))}, "attach", "coincide"),
    ({"attach": np.zeros(9)}, "attach", r"\(3, 3\)"),
])
def test_bad_parameters_name_the_field_and_the_range(kwargs: dict, field: str,
                                                     expected: str) -> None:
    geom, attach, _ = _nominal()
    args = {"attach": attach, "m": geom.m, "g": geom.g, "u_max": geom.u_max}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=rf"^{field}: .*{expected}") as info:
        dp.plant_params(args.pop("attach"), args.pop("m"), args.pop("g"), args.pop("u_max"),
                        **args)
    assert info.value.field == field


def test_non_finite_states_commands_and_periods_are_refused() -> None:
    geom, attach, x0 = _nominal()
    params = dp.plant_params(attach, geom.m, geom.g, geom.u_max)
    bad = x0.copy()
    bad[4] = math.nan
    with pytest.raises(ParameterError, match=r"^state: entry \[4\]"):
        dp.step(bad, [1.0, 1.0, 1.0], DT, params)
    with pytest.raises(ParameterError, match=r"^u: entry \[1\]"):
        dp.step(x0, [1.0, math.nan, 1.0], DT, params)
    with pytest.raises(ParameterError, match=r"^dt: .*\(0, 0.1\]"):
        dp.step(x0, [1.0, 1.0, 1.0], 0.0, params)
    with pytest.raises(ParameterError, match="^substeps"):
        dp.step(x0, [1.0, 1.0, 1.0], DT, params, substeps=0)
    with pytest.raises(ParameterError, match=r"^params\[9\]: mass"):
        p = params.copy()
        p[dp.MASS] = -1.0
        dp.step(x0, [1.0, 1.0, 1.0], DT, p)
    with pytest.raises(ParameterError, match="^controls"):
        dp.simulate(x0, np.full((4, 3), math.inf), DT, params)
