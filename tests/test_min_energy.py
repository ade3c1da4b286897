"""The minimum-energy (NL) comparison point: optimality conditions, the BVP, open-loop playback."""

import functools

import numpy as np
import pytest

from baselines.harness import run_episode
from baselines.min_energy import (
    MinimumEnergyController,
    MinimumEnergyError,
    costate_derivative,
    hamiltonian,
    optimal_thrust,
    solve_minimum_energy,
    state_costate_derivative,
)
from baselines.paper import PRINTED_DELTA_V
from orbit_env import MU_EARTH, SCENARIOS, OrbitTransferEnv, circular_state, state_derivative
from orbit_env.scenarios import circle_to_circle_time

PAPER_LEO = SCENARIOS["paper-leo"]
SEED = 20240611

#: Table 3's NL value is matched within 0.5 %. Ours, from first principles, is
#: 0.488709 km/s, 0.114 % below the printed 0.489265 km/s and stable to 1e-9 km/s under mesh
#: refinement; the printed rounding of Table 1 and t_f moves it by under 0.005 %. The paper does
#: not say how its TPBVP was solved or to what accuracy, which is the likely rest of the gap.
PAPER_RELATIVE_TOLERANCE = 5e-3
#: Step-averaged zero-order hold changes int |u| dt only at second order in the 1 s step.
FLOWN_DELTA_V_RELATIVE = 1e-6
#: Open-loop playback lands within 0.3 m and 0.2 mm/s of the target; the success criterion is 1 km
#: and 1 m/s. Point values of u(t) instead of step means would miss by 1.5 km and 1.6 m/s.
PLAYBACK_POSITION_KM = 0.01
PLAYBACK_VELOCITY_KM_S = 1e-5
#: Relative accuracy of central differences with step 1e-6 on O(1) nondimensional arguments.
FINITE_DIFFERENCE_RELATIVE = 1e-7


@functools.cache
def controller_for(scenario):
    return MinimumEnergyController(scenario)


@functools.cache
def episode_for(scenario):
    controller = controller_for(scenario)
    controller.reset()
    return run_episode(controller, scenario)


def other_angle_scenario():
    """Example 1's radii over 2.5 rad, with the paper's time rule."""
    return PAPER_LEO.replace(
        target_state=circular_state(7378.0, 2.5),
        t_f=circle_to_circle_time(6778.0, 2.5, r_final=7378.0),
    )


def longer_transfer_scenario():
    """Example 1 with 10 % more time to the same point: the Lambert arc is far from circular and
    the unbounded minimum-energy thrust exceeds 0.1 g."""
    return PAPER_LEO.replace(t_f=1.1 * PAPER_LEO.t_f)


# -- optimality conditions ---------------------------------------------------------------------
def _random_state_costate(rng):
    # Nondimensional (mu = 1, r ~ 1): central differences are accurate at every component.
    state = np.array([rng.uniform(0.8, 1.5), rng.uniform(-3, 3), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.2)])
    costate = rng.uniform(-1.0, 1.0, size=4)
    return state, costate


def test_costate_equations_are_minus_the_gradient_of_the_hamiltonian():
    rng = np.random.default_rng(SEED)
    h = 1e-6
    for _ in range(20):
        state, costate = _random_state_costate(rng)
        thrust = optimal_thrust(state, costate)
        numeric = np.empty(4)
        for i in range(4):
            step = np.zeros(4)
            step[i] = h
            numeric[i] = -(hamiltonian(state + step, costate, thrust, 1.0)
                           - hamiltonian(state - step, costate, thrust, 1.0)) / (2 * h)
        np.testing.assert_allclose(costate_derivative(state, costate, 1.0), numeric,
                                   rtol=FINITE_DIFFERENCE_RELATIVE, atol=FINITE_DIFFERENCE_RELATIVE)


def test_optimal_thrust_is_stationary_and_the_costate_gradient_is_the_dynamics():
    rng = np.random.default_rng(SEED + 1)
    h = 1e-6
    for _ in range(20):
        state, costate = _random_state_costate(rng)
        thrust = optimal_thrust(state, costate)
        for i in range(2):
            step = np.zeros(2)
            step[i] = h
            dh_du = (hamiltonian(state, costate, thrust + step, 1.0)
                     - hamiltonian(state, costate, thrust - step, 1.0)) / (2 * h)
            assert abs(dh_du) < FINITE_DIFFERENCE_RELATIVE
        # dH/dlambda must be the project's equations of motion under that thrust.
        dh_dlambda = [
            (hamiltonian(state, costate + h * e, thrust, 1.0) - hamiltonian(state, costate - h * e, thrust, 1.0)) / (2 * h)
            for e in np.eye(4)
        ]
        np.testing.assert_allclose(dh_dlambda, state_derivative(state, thrust, mu=1.0),
                                   rtol=FINITE_DIFFERENCE_RELATIVE, atol=FINITE_DIFFERENCE_RELATIVE)
        # The solver's right-hand side is exactly these two pieces.
        rhs = state_costate_derivative(np.concatenate([state, costate]), 1.0)
        np.testing.assert_allclose(rhs[:4], state_derivative(state, thrust, mu=1.0), rtol=1e-14, atol=1e-15)
        np.testing.assert_array_equal(rhs[4:], costate_derivative(state, costate, 1.0))


# -- the boundary-value problem ----------------------------------------------------------------
def test_bvp_converges_for_paper_leo_and_meets_its_boundary_conditions():
    controller = controller_for(PAPER_LEO)
    solution = controller.solution
    assert solution.max_residual <= controller.tol
    np.testing.assert_allclose(solution.state(0.0), PAPER_LEO.initial_state, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(solution.state(PAPER_LEO.t_f), PAPER_LEO.target_state, rtol=1e-9, atol=1e-12)
    assert solution.cost > 0.0 and solution.delta_v > PAPER_LEO.reference_trajectory.impulsive_delta_v


def test_solution_obeys_pontryagin_in_physical_units():
    solution = controller_for(PAPER_LEO).solution
    t = np.linspace(0.0, PAPER_LEO.t_f, 57)
    state, costate, thrust = solution.state(t), solution.costate(t), solution.thrust(t)
    np.testing.assert_allclose(thrust, optimal_thrust(state.T, costate.T).T, rtol=1e-12, atol=0.0)
    # Autonomous system: H is constant along an extremal (checks the unit conversions too).
    h = hamiltonian(state.T, costate.T, thrust.T, MU_EARTH)
    scale = np.max(np.abs(costate * np.concatenate([state[:, 2:], thrust], axis=1)))
    assert np.ptp(h) < 1e-9 * scale


def test_bvp_cost_is_symmetric_under_time_reversal():
    # Flying Example 1 backwards in time and mirrored is the 7378 -> 6778 km transfer over the
    # same angle and time; J and int |u| dt are invariant under that map.
    down = PAPER_LEO.replace(initial_state=circular_state(7378.0), target_state=circular_state(6778.0, 2.9496))
    up, reverse = controller_for(PAPER_LEO).solution, solve_minimum_energy(down)
    assert reverse.cost == pytest.approx(up.cost, rel=1e-7)
    assert reverse.delta_v == pytest.approx(up.delta_v, rel=1e-7)


def test_table3_nonlinear_optimal_delta_v():
    printed = PRINTED_DELTA_V["paper-leo"]["min_energy"]  # Table 3, "Nonlinear optimal control, NL"
    assert controller_for(PAPER_LEO).solution.delta_v == pytest.approx(printed, rel=PAPER_RELATIVE_TOLERANCE)


def test_solver_failure_is_a_value_error_with_the_solvers_message():
    with pytest.raises(MinimumEnergyError, match="maximum number of mesh nodes") as info:
        MinimumEnergyController(PAPER_LEO, tol=1e-12, max_nodes=110)
    assert isinstance(info.value, ValueError)


# -- playback through the environment ----------------------------------------------------------
def test_flown_delta_v_matches_the_bvp():
    solution = controller_for(PAPER_LEO).solution
    result = episode_for(PAPER_LEO)
    assert result.method == "min_energy"
    # |mean u| <= mean |u| on every step, so the flown value cannot exceed the continuous one.
    assert result.delta_v_km_s <= solution.delta_v * (1.0 + 1e-12)
    assert result.delta_v_km_s == pytest.approx(solution.delta_v, rel=FLOWN_DELTA_V_RELATIVE)


def test_open_loop_playback_reaches_the_target():
    result = episode_for(PAPER_LEO)
    assert result.end_reason == "final_time"
    assert result.success
    assert result.terminal_error["position_km"] < PLAYBACK_POSITION_KM
    assert result.terminal_error["velocity_km_s"] < PLAYBACK_VELOCITY_KM_S
    # One precomputed thrust per environment step.
    assert result.thrusts.shape == controller_for(PAPER_LEO).step_thrusts.shape
    np.testing.assert_allclose(result.thrusts, controller_for(PAPER_LEO).step_thrusts, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("make_scenario", [lambda: PAPER_LEO, longer_transfer_scenario], ids=["paper-leo", "longer"])
def test_flown_thrust_never_exceeds_the_bound(make_scenario):
    scenario = make_scenario()
    result = episode_for(scenario)
    assert np.max(np.hypot(*result.thrusts.T)) <= scenario.thrust_limit * (1.0 + 1e-12)
    if scenario is not PAPER_LEO:
        # The clipping really is exercised here (Example 1 itself peaks at 43 % of the bound).
        assert controller_for(scenario).solution.peak_thrust > scenario.thrust_limit


def test_another_transfer_converges_and_flies():
    scenario = other_angle_scenario()
    solution = controller_for(scenario).solution
    result = episode_for(scenario)
    assert solution.peak_thrust < scenario.thrust_limit
    assert result.success
    assert result.delta_v_km_s == pytest.approx(solution.delta_v, rel=FLOWN_DELTA_V_RELATIVE)


def test_free_final_angle_gets_the_transversality_condition():
    # Example 2 leaves theta(t_f) free: lambda_theta(t_f) = 0, and theta is cyclic, so
    # lambda_theta vanishes throughout; the other three final components are met.
    scenario = SCENARIOS["paper-geo"]
    solution = controller_for(scenario).solution
    t = np.linspace(0.0, scenario.t_f, 11)
    state, costate, thrust = solution.state(t), solution.costate(t), solution.thrust(t)
    # Compared as terms of H, which share one unit: lambda_theta theta_dot against the others.
    terms = np.abs(costate * np.concatenate([state[:, 2:], thrust], axis=1))
    assert np.max(terms[:, 1]) <= 1e-12 * np.max(terms)
    result = episode_for(scenario)
    assert result.success
    assert solution.delta_v > scenario.reference_trajectory.impulsive_delta_v


def test_predict_single_batched_and_on_episode_start():
    controller = controller_for(PAPER_LEO)
    controller.reset()
    limit = PAPER_LEO.thrust_limit
    env = OrbitTransferEnv(PAPER_LEO)
    obs, _ = env.reset(seed=SEED)
    observations = [obs]
    for _ in range(7):
        action, _ = controller.predict(obs)
        obs, *_ = env.step(action)
        observations.append(obs)

    action, state = controller.predict(observations[0], episode_start=True)
    assert action.shape == (2,) and action.dtype == np.float32 and state is None
    np.testing.assert_allclose(action, controller.step_thrusts[0] / limit, rtol=1e-6)

    steps = [0, 3, 7]
    batch = np.stack([observations[k] for k in steps])
    actions, _ = controller.predict(batch, episode_start=np.ones(3, dtype=bool))
    assert actions.shape == (3, 2)
    np.testing.assert_allclose(actions, controller.step_thrusts[steps] / limit, rtol=1e-6)

    # A new episode from another initial state gets its own plan; the next start drops it again.
    moved, _ = env.reset(seed=SEED, options={"initial_state": circular_state(6790.0)})
    own, _ = controller.predict(moved[None], episode_start=np.array([True]))
    assert not np.allclose(own[0], controller.step_thrusts[0] / limit, rtol=1e-3)
    kept, _ = controller.predict(moved[None], episode_start=np.array([False]))
    np.testing.assert_array_equal(kept, own)
    back, _ = controller.predict(observations[0][None], episode_start=np.array([True]))
    np.testing.assert_allclose(back[0], controller.step_thrusts[0] / limit, rtol=1e-6)
    env.close()
