"""The floor flown with feedback (``floor_tracking``, :class:`baselines.floor_plan.FloorTrackingController`).

Checked by what it must be: on the floor's own trajectory it is the floor (no correction); its
gains are the minimum-norm correction of linear systems (the corrections it plans cancel the
predicted miss, by the control sensitivity, which is checked against the environment flying a
changed thrust); off the trajectory it steers back where the open-loop floor misses; under a
finite propellant it cuts the burn instead of braking after it; the bound always holds.
"""

import numpy as np
import pytest

from baselines.floor_plan import (COAST_AUTHORITY, TRACKING_REGULARIZATION, FloorTrackingController, floor_plan,
                                  terminal_scales, throttle)
from baselines.fuel_optimal import FuelOptimalController, fuel_optimal_solution
from baselines.harness import run_episode
from baselines.monte_carlo import monte_carlo
from orbit_env import SCENARIOS, OrbitTransferEnv
from orbit_env.perturbations import PerturbationConfig, PerturbedOrbitTransferEnv

#: paper-geo at its registered 0.1 s step: its floor is cached, so nothing is solved here.
GEO = SCENARIOS["paper-geo"]


def test_on_the_floor_s_trajectory_the_tracking_flies_the_floor():
    plan = floor_plan(GEO)
    for k in (0, 700, 1999):
        np.testing.assert_array_equal(plan.tracking_thrust(plan.states[k], plan.times[k]), plan.thrust[k])
    tracked = run_episode(FloorTrackingController(GEO), GEO)
    floor = fuel_optimal_solution(GEO)
    assert tracked.success
    # The float32 actions put the flight a few metres off the plan; the feedback's answer to that
    # costs nothing measurable.
    assert tracked.delta_v_km_s == pytest.approx(floor.delta_v, rel=1e-5)


def test_control_sensitivity_is_the_environment_flying_a_changed_thrust():
    # Second method: change one step's thrust and fly the rest of the plan through the environment.
    plan = floor_plan(GEO)
    # a cut of a full burn (an increase would be clipped by the bound) and a thrust in a coast
    for k, change in ((100, -0.3 * plan.thrust[100]), (1500, np.array([0.0, -0.03]))):
        assert throttle(plan.thrust[100]) == pytest.approx(1.0) and throttle(plan.thrust[1500]) == 0.0
        env = OrbitTransferEnv(GEO)
        env.reset(options={"initial_state": plan.states[k].tolist(), "initial_time": float(plan.times[k])})
        step, done = k, False
        while not done:
            thrust = plan.thrust[step] + (change if step == k else 0.0)
            _, _, done, _, info = env.step(thrust.astype(np.float64))
            step += 1
        moved = np.asarray(info["state"]) - plan.states[-1]
        predicted = plan.control_sensitivity[k] @ change
        # the change moved the arrival by more than a metre or a mm/s: the check is not vacuous
        assert np.max(np.abs(moved) / np.array([1e-3, 1e-3 / 42164.0, 1e-6, 1e-6 / 42164.0])) > 1.0
        # first order: the thrust changes the gravity terms only at second order over a step
        assert np.all(np.abs(moved - predicted) <= 2e-3 * np.abs(predicted) + np.array([1e-5, 1e-9, 1e-8, 1e-12])), (
            moved, predicted)


def test_the_gains_are_the_least_squares_correction_that_cancels_the_predicted_miss():
    # The open-loop correction sequence du_j = -a_j (D C_j)^T (W_k + rho I)^-1 m, summed through the
    # control sensitivities, must leave the miss rho (W_k + rho I)^-1 m; the gain's row for step k
    # is its first element.
    plan = floor_plan(GEO)
    scale = 1.0 / terminal_scales(GEO, plan.states[-1])
    assert scale[1] == 0.0  # paper-geo leaves the polar angle free
    weighted = scale[None, :, None] * plan.control_sensitivity
    authority = np.maximum(throttle(plan.thrust), COAST_AUTHORITY)
    k = 1200
    deviation = np.array([0.5, 0.0, 2e-4, 1e-8])
    miss = scale * (plan.sensitivity[k] @ deviation)
    gramian = np.einsum("j,jab,jcb->ac", authority[k:], weighted[k:], weighted[k:])
    solved = np.linalg.solve(gramian + TRACKING_REGULARIZATION * np.eye(4), miss)
    corrections = -authority[k:, None] * np.einsum("jab,a->jb", weighted[k:], solved)
    left = miss + np.einsum("jab,jb->a", weighted[k:], corrections)
    np.testing.assert_allclose(left, TRACKING_REGULARIZATION * np.linalg.solve(gramian + TRACKING_REGULARIZATION * np.eye(4), miss),
                               atol=1e-9)
    assert np.linalg.norm(left) < 0.1 * np.linalg.norm(miss)  # the regularization leaves a few per cent
    np.testing.assert_allclose(-plan.tracking_gain[k] @ deviation, corrections[0], rtol=1e-9, atol=1e-15)


def test_off_the_trajectory_the_tracking_steers_back_where_the_open_loop_plan_misses():
    # 3 m/s outwards at the start (paper-geo's reference needs the start on its initial circle's radius)
    plan = floor_plan(GEO)
    start = np.asarray(GEO.initial_state) + np.array([0.0, 0.0, 3e-3, 0.0])
    tracker = FloorTrackingController(GEO)
    results = {}
    for name in ("open loop", "tracking"):
        env = OrbitTransferEnv(GEO)
        obs, _ = env.reset(options={"initial_state": start.tolist(), "initial_time": 0.0})
        done, step, largest = False, 0, 0.0
        while not done:
            if name == "tracking":
                action, _ = tracker.predict(obs, episode_start=np.array([step == 0]))
            else:
                action = plan.thrust[step]
            largest = max(largest, float(throttle(action)))
            obs, _, done, _, info = env.step(action)
            step += 1
        results[name] = info
        assert largest <= 1.0 + 1e-7  # float32 actions
    assert not results["open loop"]["success"]
    assert results["tracking"]["success"], results["tracking"]["terminal_error"]


def test_under_a_finite_propellant_the_burn_is_cut_not_braked_afterwards():
    # The thrust is a force: as mass is spent the acceleration rises (1.6 x by the end of paper-geo's
    # burn at 300 s of specific impulse). Flown open-loop the plan over-burns by a third; the
    # tracking must arrive, within 10 % of the floor (measured 1.075 x with these gains; with
    # equal authority in burns and coasts it arrived at 1.32 x).
    propellant = PerturbationConfig(specific_impulse_s=300.0, propellant_budget=1.5)
    floor = fuel_optimal_solution(GEO).delta_v
    for method, ok, ratio in (("fuel_optimal", False, 1.2), ("floor_tracking", True, 1.10)):
        result = monte_carlo(method, GEO, propellant, draws=1, seed=0)
        assert (result.success_rate == 1.0) is ok, (method, result.line())
        if ok:
            assert result.delta_v_median_km_s <= ratio * floor, result.line()
        else:
            assert result.delta_v_median_km_s >= ratio * floor, result.line()


def test_tracking_is_deterministic_under_a_seeded_perturbation():
    runs = []
    for _ in range(2):
        env = PerturbedOrbitTransferEnv(GEO, perturbations="realistic")
        result = run_episode(FloorTrackingController(GEO), GEO, env=env, seed=3, plan_from_nominal=True)
        runs.append((result.delta_v_km_s, result.terminal_error["position_km"]))
    assert runs[0] == runs[1]
