"""Controllers of the DAVIDE 3D loop: filter, plans, nominal from the table, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from castopt.core.davide_replan import tail_end
from castopt.errors import ParameterError, TableError
from castopt.models.davide import attachment_points, throw_state
from castopt.models.davide_ocp import DavideMinTime
from castopt.online.contract import DecisionStatus
from castopt.online.davide_controller import (
    CONTROLLERS,
    OpenLoopController,
    ReplanController,
    make_controller,
)
from castopt.online.davide_filter import TargetFilter3D
from castopt.online.davide_plan import Plan, TableSeed
from castopt.problems import load_problem_file
from castopt.vision.stereo import StereoMeasurement, StereoStatus

S = DecisionStatus
TARGET = np.array([1.5 * math.cos(2.0), 1.5 * math.sin(2.0), 0.1])


@pytest.fixture(scope="module")
def seed() -> TableSeed:
    return TableSeed(DavideMinTime.from_file(load_problem_file("davide_3d")))


def _meas(stamp: float, pos, status=StereoStatus.OK) -> StereoMeasurement:
    return StereoMeasurement(stamp, None if pos is None else tuple(pos), status)


def _thrown(seed: TableSeed, name: str = "closed_loop", velocity=(0.0, 0.0, 0.0)):
    c = make_controller(name, seed)
    v = np.asarray(velocity)
    for k in range(-8, 0):
        c.observe(k * 0.0625 + 0.02, _meas(k * 0.0625, TARGET + v * k * 0.0625))
    c.plan_throw(-0.0425)
    return c


# ---------------------------------------------------------------------- filter
def test_filter_recovers_a_constant_velocity_and_predicts_without_changing():
    f = TargetFilter3D(position_sigma=0.001)
    p0, v = np.array([1.0, 0.5, 0.2]), np.array([0.3, -0.1, 0.05])
    for k in range(12):
        f.update(0.0625 * k, p0 + v * 0.0625 * k)
    pred = f.predict(2.0)
    np.testing.assert_allclose(pred.velocity, v, atol=1e-3)
    np.testing.assert_allclose(pred.position, p0 + 2.0 * v, atol=2e-3)
    assert f.predict(2.0).position.tolist() == pred.position.tolist()  # predict is pure
    assert f.predict(3.0).position_sigma > f.predict(1.0).position_sigma


@pytest.mark.parametrize("t, pos", [(math.nan, (1, 2, 3)), (0.1, (1, math.inf, 3)),
                                    (0.1, (1, 2))])
def test_filter_refuses_non_finite_fixes(t, pos):
    f = TargetFilter3D()
    with pytest.raises(ParameterError):
        f.update(t, pos)


def test_filter_refuses_an_older_fix_and_predicting_before_the_first():
    f = TargetFilter3D()
    with pytest.raises(ParameterError, match="no fix yet"):
        f.predict(0.0)
    f.update(1.0, (1.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="before the last fix"):
        f.update(0.5, (1.0, 0.0, 0.0))


# ---------------------------------------------------------------------- plans
def test_plan_commands_are_the_period_averages_and_tail_round_trips():
    rng = np.random.default_rng(0)
    p = Plan(0.0, 0.0287, rng.uniform(0.0, 10.0, (40, 3)), 0.3, np.zeros(6))
    cmds = p.commands(0.0, 1e-3, 1200, 10.0)
    # the average over each period: the integral over [0, 1.148] equals h * sum(u)
    np.testing.assert_allclose(cmds.sum(axis=0) * 1e-3, p.u.sum(axis=0) * p.h, rtol=1e-12)
    assert np.all(cmds[1148:] == 0.0)  # after the arrival (N h = 1.148 s)
    k0, w, z = p.tail(0.5)
    assert k0 == math.floor(0.5 / p.h) and 0.0 < w[0] <= 1.0 and len(w) == 40 - k0
    same = p.with_tail(0.5, k0, w, z, p.goal)
    np.testing.assert_allclose(same.commands(0.5, 1e-3, 600, 10.0),
                               p.commands(0.5, 1e-3, 600, 10.0), atol=1e-12)
    assert same.arrival == pytest.approx(p.arrival, abs=1e-14)
    assert p.tail(p.arrival + 1e-6) is None


# ---------------------------------------------------------------------- nominal
def test_nominal_deforms_the_table_entry_to_the_goal_state(seed):
    goal_v = np.array([0.2, -0.3, 0.1])
    nom, info = seed.nominal(TARGET, goal_v)
    assert nom is not None and nom.success and info["inside_table"]
    g = seed.solver.geom
    N = nom.u.shape[0]
    z = np.r_[nom.u.ravel(), nom.tf / N]
    att = np.vstack([np.asarray(a) for a in attachment_points(nom.alpha0, g.b)])
    xe = tail_end(z, np.ones(N), 1, np.asarray(throw_state(nom.alpha0, g)), att, g.m, g.g,
                  np.zeros(3), np.zeros((6, 3 * N + 1)), False)
    np.testing.assert_allclose(xe, np.r_[TARGET, goal_v], atol=1e-8)
    assert np.all((nom.u >= 0.0) & (nom.u <= g.u_max))
    entry = info["seeds"][0]["tf_entry"]
    assert abs(nom.tf - entry) < 0.1 * entry  # a deformation of the entry, not a new flight


def test_a_foreign_table_is_refused(seed, tmp_path):
    with pytest.raises(TableError, match="no such DAVIDE table"):
        TableSeed(seed.solver, tmp_path / "missing.h5")
    other = DavideMinTime.from_file(load_problem_file("davide_3d"), u_max=20.0)
    with pytest.raises(TableError, match="another robot"):
        TableSeed(other, seed.table)


def test_throw_needs_a_measurement(seed):
    c = make_controller("closed_loop", seed)
    c.observe(-0.1, _meas(-0.12, None, StereoStatus.TARGET_LOST))
    with pytest.raises(ParameterError, match="not measured before the throw"):
        c.plan_throw(-0.04)
    with pytest.raises(ParameterError, match="unknown controller"):
        make_controller("pid", seed)
    assert set(CONTROLLERS) == {"closed_loop", "open_loop", "resolve"}


def test_throw_decision_aims_at_the_prediction_at_the_arrival(seed):
    v = np.array([0.3, 0.0, -0.1])
    c = _thrown(seed, velocity=v)
    aim = np.array(c.throw_info["aim"])
    tf = c.nominal.arrival
    np.testing.assert_allclose(aim, TARGET + v * tf, atol=2e-3)  # noiseless fixes
    np.testing.assert_allclose(c.throw_info["velocity"], v, atol=1e-3)
    d = c.history[0]
    assert d.status & S.SOLVED and d.status & S.TABLE and d.status & S.PREDICTED


# ---------------------------------------------------------------------- decisions
def test_a_lost_target_keeps_the_last_plan_with_its_status(seed):
    c = _thrown(seed)
    plan = c.plan
    x = c.plan.states(np.asarray(throw_state(c.alpha0, c.geom)), 0.0, c.geom)[1][1]
    t = c.plan.h
    for k, status in enumerate((StereoStatus.TARGET_LOST, StereoStatus.OCCLUDED,
                                StereoStatus.AMBIGUOUS)):
        d = c.decide(t, x, _meas(0.0625 * k, None, status))
        assert d is not None and d.status == S.TARGET_LOST
        assert c.plan is plan and c.status == S.TARGET_LOST
    assert c.lost == 3 and c.holds == 3
    # a finite measurement afterwards re-plans
    d = c.decide(t, x, _meas(0.2, TARGET))
    assert d.status & S.SOLVED and c.plan is not plan


def test_an_old_frame_is_ignored_and_a_nan_one_held(seed):
    c = _thrown(seed)
    x = np.asarray(throw_state(c.alpha0, c.geom))
    assert c.decide(0.02, x, _meas(-0.2, TARGET)) is None  # older than the last one used
    d = c.decide(0.02, x, _meas(0.0, (math.nan, 1.0, 0.0)))
    assert d.status == S.MEASUREMENT_NAN_HOLD
    d = c.decide(0.03, np.full(6, math.nan), _meas(0.01, TARGET))
    assert d.status == S.STATE_NAN_HOLD


def test_the_open_loop_never_changes_its_plan(seed):
    c = _thrown(seed, "open_loop")
    assert isinstance(c, OpenLoopController)
    plan = c.plan
    x = np.asarray(throw_state(c.alpha0, c.geom))
    for k in range(3):
        c.decide(0.02 + 0.0625 * k, x, _meas(0.0625 * k, TARGET + 0.05))
    assert c.plan is plan


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(pos=st.tuples(finite_or_not, finite_or_not, finite_or_not),
       stamp=finite_or_not, lost=st.booleans(),
       state_noise=st.tuples(*[st.floats(-1.0, 1.0)] * 6))
def test_tensions_are_finite_and_in_bounds_for_any_measurement(seed, pos, stamp, lost,
                                                               state_noise):
    """Whatever the measurement (finite, huge, NaN, infinite, lost) and a perturbed state, the
    commands are finite and in [0, u_max]; an unusable one keeps the plan with its status."""
    c = _thrown(seed)
    plan, last = c.plan, c.last_stamp
    x = np.asarray(throw_state(c.alpha0, c.geom)) + np.asarray(state_noise)
    m = _meas(stamp, None if lost else pos,
              StereoStatus.TARGET_LOST if lost else StereoStatus.OK)
    d = c.decide(0.1, x, m)
    for t in (0.1, 0.6, c.plan.arrival - 0.01):
        u = c.commands(t, 1e-3, 100)
        assert np.all(np.isfinite(u)) and np.all((u >= 0.0) & (u <= c.u_max))
    new = not math.isfinite(stamp) or stamp > last
    usable = not lost and all(math.isfinite(v) for v in pos) and math.isfinite(stamp) \
        and abs(stamp) < 1e9
    if not new:
        assert d is None and c.plan is plan  # an older frame than the last one used
    elif not usable:
        assert d.status in (S.TARGET_LOST, S.MEASUREMENT_NAN_HOLD) and c.plan is plan
    else:
        assert d.status & S.PREDICTED and d.status & (S.SOLVED | S.STALLED
                                                      | S.SOLVE_FAILED_HOLD)


def test_replan_controller_checks_its_settings(seed):
    with pytest.raises(ParameterError, match="controller.tf_weight"):
        ReplanController(seed, tf_weight=-1.0)
    with pytest.raises(ParameterError, match="controller.freeze_time"):
        ReplanController(seed, freeze_time=math.nan)
    with pytest.raises(ParameterError, match="controller.passes"):
        ReplanController(seed, passes=0)


def _tail_defect(c, plan: Plan, t: float, x: np.ndarray, goal: np.ndarray) -> float:
    """End-state error of ``plan``'s part ahead of ``t`` from ``x`` in ``c``'s model."""
    k0, w, z = plan.tail(t)
    xe = tail_end(z, w, 1, x, c.model_attach, c.model_mass, c.geom.g, c.force,
                  np.zeros((6, len(z))), False)
    return float(np.max(np.abs(xe - goal)))


@pytest.mark.parametrize("pull, t", [(0.05, 0.6), (0.2, 0.84)])
def test_a_pulled_correction_that_cannot_reach_the_goal_falls_back_to_the_plan(seed, pull, t):
    """The arrival pull must not cost the end state: when the correction toward the earlier
    arrival cannot reach the goal, the correction toward the plan's arrival (which can) is
    taken, never a compromise farther from the goal than the plan it replaces."""
    c = ReplanController(seed, arrival_pull=pull)
    for k in range(-8, 0):
        c.observe(k * 0.0625 + 0.02, _meas(k * 0.0625, TARGET))
    c.plan_throw(-0.0425)
    tt, xs = c.plan.states(np.asarray(throw_state(c.alpha0, c.geom)), 0.0, c.geom)
    x = np.array([np.interp(t, tt, xs[:, j]) for j in range(6)])  # off the plan by mm
    plan = c.plan
    d = c.decide(t, x, _meas(t - 0.02, TARGET))
    goal = np.r_[d.aim, d.velocity]
    before = _tail_defect(c, plan, t, x, goal)
    assert before > 1e-3  # the interpolated state is off the plan: a correction is needed
    assert d.status & S.SOLVED, d.detail
    assert _tail_defect(c, c.plan, t, x, goal) <= c.ctol
    delay = max(c.max_delay, c.max_delay_fraction * plan.remaining(t))
    assert c.plan.arrival <= plan.arrival + delay + 1e-12


def test_a_compromise_postpones_the_arrival_by_at_most_the_stall_bound(seed):
    """A correction that cannot reach the goal (a state 1 cm off the plan, 0.35 s before the
    arrival) is a compromise the next decisions redo: it may postpone the arrival by
    ``max(max_delay, stall_delay_fraction * time left)`` (5 ms here), not by the 2 % a
    correction that reaches the goal may take, and it is closer to the goal than the plan."""
    c = _thrown(seed)
    tt, xs = c.plan.states(np.asarray(throw_state(c.alpha0, c.geom)), 0.0, c.geom)
    k = int(np.searchsorted(tt, 0.78))
    t, x = float(tt[k]), xs[k] + np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    plan = c.plan
    d = c.decide(t, x, _meas(t - 0.02, TARGET))
    assert d.status & S.STALLED, d.detail
    goal = np.r_[d.aim, d.velocity]
    assert _tail_defect(c, c.plan, t, x, goal) < _tail_defect(c, plan, t, x, goal)
    stall = max(c.max_delay, c.stall_delay_fraction * plan.remaining(t))
    full = max(c.max_delay, c.max_delay_fraction * plan.remaining(t))
    assert stall < full
    assert c.plan.arrival - plan.arrival <= stall + 1e-12
