"""Physics invariants of the integrator and the exact Kepler propagation."""

import math

import numpy as np
import pytest

from orbit_env import MU_EARTH, SCENARIOS, Scenario, circular_state
from orbit_env.dynamics import (
    angular_momentum,
    control_matrix,
    gravity_terms,
    limit_thrust,
    propagate,
    rk4_zoh,
    specific_energy,
    state_derivative,
    substeps_for,
)
from orbit_env.kepler import (
    cartesian_to_polar,
    elements_from_polar,
    kepler_propagate,
    polar_from_elements,
    polar_to_cartesian,
)

#: Issue #2: with zero thrust over one full orbit at the default step, energy and angular
#: momentum may drift by at most this, relative.
INVARIANT_DRIFT = 1e-10
#: ... and the position may differ from exact Kepler propagation by at most 1 m.
KEPLER_POSITION_ERROR_KM = 1e-3

PAPER_SCENARIOS = [s for s in SCENARIOS.values() if isinstance(s, Scenario)]


def _coast_one_orbit(scenario: Scenario, state):
    """Zero-thrust flight over one period on the scenario's default time grid, as the env steps."""
    period = elements_from_polar(state, scenario.mu).period
    dt = scenario.control_step
    n_steps = round(period / dt)
    dt = period / n_steps  # a whole number of steps spans the period exactly
    x = tuple(state)
    substeps = substeps_for(dt, scenario.max_integration_step)
    for _ in range(n_steps):
        x = rk4_zoh(*x, 0.0, 0.0, dt, substeps, scenario.mu)
    return np.array(x), period


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS, ids=lambda s: s.name)
@pytest.mark.parametrize("which", ["initial", "target", "eccentric"])
def test_zero_thrust_orbit_conserves_invariants(scenario, which):
    if which == "initial":
        state = scenario.initial_state
    elif which == "target":
        state = scenario.target_state
    else:  # an eccentric orbit through the initial point (e ~ 0.2): a harder case than circles
        r, theta, _, rate = scenario.initial_state
        state = (r, theta, 0.3, rate * 1.1)
    end, period = _coast_one_orbit(scenario, state)
    energy0, energy1 = specific_energy(state, scenario.mu), specific_energy(end, scenario.mu)
    h0, h1 = angular_momentum(state), angular_momentum(end)
    assert abs(energy1 / energy0 - 1.0) < INVARIANT_DRIFT
    assert abs(h1 / h0 - 1.0) < INVARIANT_DRIFT
    exact = kepler_propagate(state, period, scenario.mu)
    p_int, _ = polar_to_cartesian(end)
    p_exact, _ = polar_to_cartesian(exact)
    assert np.linalg.norm(p_int - p_exact) < KEPLER_POSITION_ERROR_KM
    # After one period the polar angle has advanced by exactly 2 pi.
    assert exact[1] == pytest.approx(state[1] + 2 * math.pi, abs=1e-9)


def test_equations_of_motion_match_the_paper_form():
    state = np.array([7000.0, 0.4, 0.2, 1.05e-3])
    thrust = np.array([3e-4, -5e-4])
    f = gravity_terms(state)
    B = control_matrix(state)
    xdot = state_derivative(state, thrust)
    np.testing.assert_allclose(xdot[:2], state[2:])
    np.testing.assert_allclose(xdot[2:], f + B @ thrust, rtol=1e-14)
    # Eq. (1): r_ddot - r theta_dot^2 = -mu/r^2 + u_r;  Eq. (2): r theta_ddot + 2 r_dot theta_dot = u_theta
    r, _, r_dot, theta_dot = state
    assert xdot[2] - r * theta_dot**2 == pytest.approx(-MU_EARTH / r**2 + thrust[0], rel=1e-12)
    assert r * xdot[3] + 2 * r_dot * theta_dot == pytest.approx(thrust[1], rel=1e-12)


def test_constant_tangential_thrust_changes_energy_by_the_work_done():
    # d(energy)/dt = u . v: integrate that along the RK4 path and compare with the energy change.
    state = circular_state(7000.0)
    u_theta = 5e-4
    x = np.array(state)
    work = 0.0
    for _ in range(600):
        v_before = x[0] * x[3]
        nxt = propagate(x, (0.0, u_theta), 1.0, 1.0)
        work += u_theta * 0.5 * (v_before + nxt[0] * nxt[3])  # trapezoid of u . v over 1 s
        x = nxt
    assert specific_energy(x) - specific_energy(state) == pytest.approx(work, rel=1e-6)


def test_kepler_matches_independent_numerical_integration():
    from scipy.integrate import solve_ivp

    state = np.array([7200.0, 1.0, -0.8, 1.2e-3])
    times = np.array([0.0, 500.0, 3000.0, 9000.0])

    def rhs(_t, y):
        return state_derivative(y, (0.0, 0.0))

    sol = solve_ivp(rhs, (0.0, times[-1]), state, method="DOP853", rtol=1e-13, atol=1e-12, t_eval=times)
    exact = kepler_propagate(state, times)
    np.testing.assert_allclose(exact, sol.y.T, rtol=1e-9, atol=1e-9)


def test_kepler_hyperbolic_and_retrograde():
    from scipy.integrate import solve_ivp

    for state in ([7000.0, 0.0, 1.0, 1.6e-3], [8000.0, 2.0, 0.3, -1.0e-3]):
        state = np.array(state)
        sol = solve_ivp(lambda _t, y: state_derivative(y, (0.0, 0.0)), (0.0, 2000.0), state,
                        method="DOP853", rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(kepler_propagate(state, 2000.0), sol.y[:, -1], rtol=1e-9, atol=1e-9)


def test_polar_cartesian_round_trip():
    state = np.array([7000.0, 2.5 + 4 * math.pi, 0.3, 1.1e-3])
    position, velocity = polar_to_cartesian(state)
    back = cartesian_to_polar(position, velocity, theta_near=state[1])
    np.testing.assert_allclose(back, state, rtol=1e-13)


@pytest.mark.parametrize("state", [[7000.0, 0.7, 0.4, 1.1e-3], [9000.0, -2.0, -1.5, -9e-4], [7000.0, 3.0, 2.0, 1.6e-3]])
def test_elements_round_trip(state):
    elements = elements_from_polar(state)
    np.testing.assert_allclose(polar_from_elements(elements), state, rtol=1e-12)
    # Energy and angular momentum of the elements are those of the state.
    assert elements.energy == pytest.approx(specific_energy(state), rel=1e-13)
    assert elements.p == pytest.approx(angular_momentum(state) ** 2 / MU_EARTH, rel=1e-13)


def test_elements_of_a_circular_orbit():
    elements = elements_from_polar(circular_state(7000.0))
    assert elements.e == pytest.approx(0.0, abs=1e-14)
    assert elements.a == pytest.approx(7000.0, rel=1e-13)
    assert elements.period == pytest.approx(2 * math.pi * math.sqrt(7000.0**3 / MU_EARTH), rel=1e-13)


@pytest.mark.parametrize("request_", [(1.0, 0.0), (3.0, 4.0), (1e300, -1e300), (-1e308, 1e308), (0.0, 0.0)])
def test_thrust_limit_bounds_the_magnitude(request_):
    u = limit_thrust(*request_, thrust_limit=2.5e-3)
    assert math.hypot(*u) <= 2.5e-3 * (1 + 1e-15)
    if math.hypot(*request_) > 0:
        # Direction is kept.
        assert math.atan2(u[1], u[0]) == pytest.approx(math.atan2(request_[1], request_[0]))


def test_equations_of_motion_serve_floats_arrays_and_casadi_symbols_alike():
    """The one home of Eqs. (1)-(2): the same numbers from floats, from arrays element-wise, and
    from a CasADi expression evaluated at the same point (the floor's NLP builds on it)."""
    import casadi as ca

    from orbit_env import equations_of_motion

    states = np.array([[6778.0, 0.3, 0.2, 1.1e-3], [42164.0, 3.0, -0.1, 7.3e-5]])
    thrusts = np.array([[1e-4, -5e-4], [0.0, 9.8e-3]])
    scalar = np.array([equations_of_motion(*x, *u, MU_EARTH) for x, u in zip(states, thrusts)])
    arrays = np.array(equations_of_motion(*states.T, *thrusts.T, MU_EARTH)).T
    assert np.array_equal(scalar, arrays)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    symbolic = ca.Function("f", [x, u], [ca.vertcat(*equations_of_motion(x[0], x[1], x[2], x[3], u[0], u[1], MU_EARTH))])
    for state, thrust, expected in zip(states, thrusts, scalar):
        assert np.allclose(np.array(symbolic(state, thrust)).ravel(), expected, rtol=1e-15, atol=0.0)
    # With zero thrust it is f(X) of Eq. (43), gravity_terms' figure.
    assert np.array_equal(equations_of_motion(*states[0], 0.0, 0.0, MU_EARTH)[2:], gravity_terms(states[0]))


def test_feedback_linearizing_thrust_inverts_the_equations_of_motion():
    from orbit_env import equations_of_motion, feedback_linearizing_thrust

    r, r_dot, theta_dot = 7000.0, 0.05, 1.07e-3
    wanted = (2e-4, -3e-8)
    u_r, u_theta = feedback_linearizing_thrust(r, r_dot, theta_dot, *wanted, MU_EARTH)
    _, _, r_ddot, theta_ddot = equations_of_motion(r, 0.0, r_dot, theta_dot, u_r, u_theta, MU_EARTH)
    assert r_ddot == pytest.approx(wanted[0], rel=1e-9) and theta_ddot == pytest.approx(wanted[1], rel=1e-9)
