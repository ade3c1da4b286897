"""The reference trajectory x_d(t): exact Kepler arcs joined by the impulsive burns."""

import numpy as np
import pytest

from orbit_env import SCENARIOS, Scenario, polar_to_cartesian

PAPER = [s for s in SCENARIOS.values() if isinstance(s, Scenario)]
#: The reference hits its end points to Lambert's and Kepler's precision: well under a metre.
END_POINT_KM = 1e-6


@pytest.mark.parametrize("scenario", PAPER, ids=lambda s: s.name)
def test_reference_starts_at_the_initial_position_and_reaches_the_target(scenario):
    ref = scenario.reference_trajectory
    start = ref.state(0.0)
    assert start[0] == pytest.approx(scenario.initial_state[0], abs=END_POINT_KM)
    assert start[1] == pytest.approx(scenario.initial_state[1], abs=1e-12)
    end = ref.state(scenario.t_f)
    p_end, _ = polar_to_cartesian(end)
    p_target, v_target = polar_to_cartesian(np.array(scenario.target_state))
    if scenario.enforced[1]:
        assert np.linalg.norm(p_end - p_target) < END_POINT_KM
    else:
        assert end[0] == pytest.approx(scenario.target_state[0], abs=END_POINT_KM)
    # Past t_f the reference is the final orbit: the target velocity.
    after = ref.state(scenario.t_f + 1e-9)
    assert after[2] == pytest.approx(scenario.target_state[2], abs=1e-9)
    assert after[3] == pytest.approx(scenario.target_state[3], rel=1e-9)


@pytest.mark.parametrize("scenario", PAPER, ids=lambda s: s.name)
def test_reference_derivatives_are_consistent(scenario):
    # Rates and accelerations are exact; central differences of the exact state must agree.
    ref = scenario.reference_trajectory
    t = np.linspace(0.1 * scenario.t_f, 0.9 * scenario.t_f, 7)
    h = 1e-2 * scenario.control_step
    x, xdd = ref(t)
    fd_rate = (ref.state(t + h) - ref.state(t - h)) / (2 * h)
    np.testing.assert_allclose(fd_rate[:, :2], x[:, 2:], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(fd_rate[:, 2:], xdd, rtol=1e-4, atol=1e-12)


def test_reference_theta_is_continuous_at_t_f():
    scenario = SCENARIOS["paper-leo"]
    ref = scenario.reference_trajectory
    before, after = ref.state(scenario.t_f - 1e-6), ref.state(scenario.t_f + 1e-6)
    assert after[1] - before[1] == pytest.approx(0.0, abs=1e-8)
    assert after[0] - before[0] == pytest.approx(0.0, abs=1e-6)


def test_impulsive_delta_v_of_the_final_orbit_reference():
    geo = SCENARIOS["paper-geo"]
    r = geo.initial_state[0]
    expected = r * (geo.target_state[3] - geo.initial_state[3])  # a purely tangential burn
    assert geo.reference_trajectory.impulsive_delta_v == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------------------------
# Many revolutions: theta_f means what it says (tests/many_revolutions.py)
# --------------------------------------------------------------------------------------------

from many_revolutions import REPRODUCERS, REVOLUTIONS  # noqa: E402

from orbit_env.lambert import REVOLUTION_BRANCHES, lambert  # noqa: E402
from orbit_env.reference import lambert_revolutions  # noqa: E402
from orbit_env.scenarios import hohmann_delta_v  # noqa: E402


@pytest.mark.parametrize("make", REPRODUCERS, ids=lambda make: make.__name__)
def test_reference_honours_the_target_angle_with_its_revolutions(make):
    scenario = make()
    ref = scenario.reference_trajectory
    assert ref.lambert_solution.revolutions == REVOLUTIONS[scenario.name]
    end = ref.state(scenario.t_f)
    # The angle itself, turns included (not moved onto one revolution), and the position.
    assert end[1] == pytest.approx(scenario.target_state[1], abs=1e-9)
    assert np.array_equal(scenario.unwrapped_target(), np.array(scenario.target_state))
    p_end, _ = polar_to_cartesian(end)
    p_target, _ = polar_to_cartesian(np.array(scenario.target_state))
    assert np.linalg.norm(p_end - p_target) < END_POINT_KM
    # Two impulses cannot beat Hohmann between two circles.
    assert ref.impulsive_delta_v >= hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0]) * (1 - 1e-12)


@pytest.mark.parametrize("make", [make for make in REPRODUCERS if REVOLUTIONS[make().name]], ids=lambda m: m.__name__)
def test_reference_takes_the_cheaper_branch_of_many_revolutions(make):
    scenario = make()
    r1, v0 = polar_to_cartesian(np.array(scenario.initial_state))
    r2, vf = polar_to_cartesian(np.array(scenario.target_state))
    costs = {}
    for branch in REVOLUTION_BRANCHES:
        arc = lambert(r1, r2, scenario.t_f, revolutions=REVOLUTIONS[scenario.name], branch=branch)
        costs[branch] = np.linalg.norm(arc.v1 - v0) + np.linalg.norm(vf - arc.v2)
    chosen = scenario.reference_trajectory
    assert chosen.lambert_solution.branch == min(costs, key=costs.get)
    assert chosen.impulsive_delta_v == pytest.approx(min(costs.values()), rel=1e-12)


@pytest.mark.parametrize(("theta_0", "theta_f", "theta_dot", "expected"), [
    (0.0, 2.9496, 1.0, 0), (0.0, 15.558, 1.0, 2), (0.0, 2 * np.pi + 0.3, 1.0, 1), (1.0, 0.5, 1.0, 0),
    (0.0, -15.558, -1.0, 2), (0.0, 0.5, -1.0, 0)])
def test_revolutions_are_counted_in_the_direction_of_motion(theta_0, theta_f, theta_dot, expected):
    assert lambert_revolutions((7000.0, theta_0, 0.0, theta_dot), (7400.0, theta_f, 0.0, theta_dot)) == expected
