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
