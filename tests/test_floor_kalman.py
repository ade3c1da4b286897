"""The floor tracked on a Kalman filter's estimate (``floor_tracking_kf``, :mod:`baselines.floor_kalman`).

Checked by what it must be: on the nominal flight it is the floor; each error it estimates
converges to the value the environment drew (a thruster magnitude bias, a pointing bias, the J2
acceleration, checked against the formula in :mod:`orbit_env.perturbations`), and once known
the error costs (almost) nothing; a missed-thrust window is taken as missed thrust, step for step,
and not as a weak thruster; the command never exceeds the bound; seeded flights repeat.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from baselines.floor_kalman import FloorKalmanController
from baselines.floor_plan import FloorTrackingController, throttle
from baselines.fuel_optimal import fuel_optimal_solution
from baselines.harness import run_episode
from orbit_env import SCENARIOS
from orbit_env.constants import G0
from orbit_env.perturbations import PerturbationConfig, PerturbedOrbitTransferEnv, j2_radial_acceleration

#: The paper scenarios at their registered steps: their floors are cached, so nothing is solved here.
GEO, LEO = SCENARIOS["paper-geo"], SCENARIOS["paper-leo"]


def _fly(scenario, config, seed, controller_type=FloorKalmanController):
    """One episode under ``config``: the result, the controller, the env."""
    controller = controller_type(scenario)
    env = PerturbedOrbitTransferEnv(scenario, perturbations=config)
    result = run_episode(controller, scenario, env=env, seed=seed, plan_from_nominal=True)
    return result, controller, env


def _estimate(controller):
    """The filter's estimate at the end of the controller's (one) episode: mean (8,), missed steps."""
    bank = controller.filters
    return SimpleNamespace(mean=bank.mean[0], missed_steps=int(bank.missed_steps[0]))


@pytest.mark.parametrize("scenario", [LEO, GEO], ids=["paper-leo", "paper-geo"])
def test_nominal_flight_is_the_floor(scenario):
    result = run_episode(FloorKalmanController(scenario), scenario)
    assert result.success
    # float32 actions put the flight metres off the plan; the filter's answer costs nothing measurable
    assert result.delta_v_km_s == pytest.approx(fuel_optimal_solution(scenario).delta_v, rel=1e-5)


def test_a_magnitude_bias_is_estimated_and_compensated():
    # seed 0 draws b_m = +4.3 % (sigma 3 %): the thruster is strong, so the compensated command
    # (c / (1 + eta)) stays within the bound and the floor's acceleration is delivered.
    config = PerturbationConfig(thrust_magnitude_bias_pct=3.0)
    result, controller, env = _fly(GEO, config, seed=0)
    memory = _estimate(controller)
    bias = env.episode_draws.magnitude_bias
    assert bias > 0.03
    assert memory.mean[6] == pytest.approx(bias, abs=1e-4)
    floor = fuel_optimal_solution(GEO).delta_v
    assert result.success
    assert result.delta_v_km_s == pytest.approx(floor, rel=1e-4)
    # the plain tracking, which only reacts, pays for the same bias (measured 1.010 x)
    tracked, _, _ = _fly(GEO, config, seed=0, controller_type=FloorTrackingController)
    assert tracked.delta_v_km_s > 1.005 * floor


def test_a_pointing_bias_is_estimated():
    config = PerturbationConfig(pointing_bias_deg=2.0)
    result, controller, env = _fly(GEO, config, seed=1)
    memory = _estimate(controller)
    bias = env.episode_draws.pointing_bias_rad
    assert abs(bias) > math.radians(0.5)  # not vacuous
    assert memory.mean[7] == pytest.approx(bias, abs=math.radians(0.01))
    assert result.success


def test_the_j2_acceleration_is_estimated_within_the_range_the_orbit_spans():
    # paper-leo raises the orbit, so J2 ~ 1/r^4 changes by the flight; the filter's constant d_r
    # must land between J2 at the lowest and the highest radius, in units of thrust_limit.
    result, controller, _ = _fly(LEO, PerturbationConfig(j2=True), seed=0)
    memory = _estimate(controller)
    radii = result.states[:, 0]
    strongest = j2_radial_acceleration(float(radii.min()), LEO.mu) / LEO.thrust_limit
    weakest = j2_radial_acceleration(float(radii.max()), LEO.mu) / LEO.thrust_limit
    assert strongest < memory.mean[4] < weakest < 0.0
    assert abs(memory.mean[5]) < 0.01 * abs(weakest)  # no circumferential part
    assert result.success
    # knowing it is cheaper than answering it: the tracking pays ~10 % for J2 alone (docs/perturbations.md)
    floor = fuel_optimal_solution(LEO).delta_v
    tracked, _, _ = _fly(LEO, PerturbationConfig(j2=True), seed=0, controller_type=FloorTrackingController)
    assert result.delta_v_km_s < 1.05 * floor < tracked.delta_v_km_s


def test_a_finite_propellant_s_rising_acceleration_is_estimated_by_the_rocket_equation():
    # A constant force on a spacecraft losing mass: the acceleration rises by (1 + eta)^2 kappa |c|
    # per second, kappa = thrust_limit / (I_sp g0), 1.6 x over paper-geo's burn at 300 s. On the
    # 1 s grid, with the magnitude error alone as a random walk, the filter lagged a step behind
    # and the burn over-delivered by ~4 m/s (0 of 10 draws); with kappa estimated it delivers the plan.
    scenario = GEO.replace(control_step=1.0)
    config = PerturbationConfig(specific_impulse_s=300.0, propellant_budget=1.5)
    result, controller, env = _fly(scenario, config, seed=0)
    memory = _estimate(controller)
    kappa = GEO.thrust_limit / (300.0 * G0)
    assert memory.mean[8] == pytest.approx(kappa, rel=0.05)
    # the acceleration factor at the end: m_0 / m of the environment's rocket equation
    assert 1.0 + memory.mean[6] == pytest.approx(1.0 / env._model.mass_ratio, rel=0.01)
    assert 1.0 / env._model.mass_ratio > 1.5
    assert result.success
    assert result.delta_v_km_s == pytest.approx(fuel_optimal_solution(scenario).delta_v, rel=2e-4)


def test_a_missed_thrust_window_is_taken_as_missed_thrust_not_as_a_weak_thruster():
    # seed 16 puts a 14 s window (0.5 % of t_f) inside paper-leo's first burn
    config = PerturbationConfig(missed_thrust_probability=1.0, missed_thrust_duration=(0.005, 0.005))
    result, controller, env = _fly(LEO, config, seed=16)
    memory = _estimate(controller)
    start, end = env.episode_draws.missed_thrust_window
    plan = controller.plan
    midpoints = 0.5 * (plan.times[:-1] + plan.times[1:])
    burning_missed = int(np.sum((throttle(plan.thrust) > 0.5) & (midpoints >= start) & (midpoints < end)))
    assert burning_missed >= 10
    assert abs(memory.missed_steps - burning_missed) <= 1
    assert abs(memory.mean[6]) < 1e-3  # the magnitude estimate is untouched


class _Recording(FloorKalmanController):
    """The controller, keeping every action it commands (units of thrust_limit)."""

    def __init__(self, scenario):
        super().__init__(scenario)
        self.commands = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = super().predict(observation, state, episode_start, deterministic)
        self.commands.append(np.asarray(action, dtype=np.float64))
        return action, state


def test_the_command_never_exceeds_the_bound_and_a_seeded_flight_repeats():
    runs = []
    for _ in range(2):
        result, controller, _ = _fly(GEO, "realistic", seed=5, controller_type=_Recording)
        assert len(controller.commands) == len(result.thrusts) + 1  # and the discarded planning call
        assert np.max(np.hypot(*np.array(controller.commands).T)) <= 1.0 + 1e-7  # float32
        runs.append((result.delta_v_km_s, _estimate(controller).mean.tolist()))
    assert runs[0] == runs[1]


@pytest.mark.parametrize("scenario_id", ["paper-leo", "paper-geo"])
def test_each_shipped_robust_model_meets_the_robustness_aim_under_realistic(scenario_id):
    # The robustness issue's aim for the robust PPO: >= 95 % of the draws of `realistic` within
    # 5 % of the floor's ΔV (measured on 100 draws: docs/perturbations.md). Here 20 draws of
    # another root seed, so the test is not the table it checks: at most one miss (a 95 % method
    # misses two or more of 20 with probability 0.26; 99-100 % as measured, 0.017 or 0).
    pytest.importorskip("stable_baselines3")
    from agents.ppo import shipped_robust_policy
    from baselines.monte_carlo import monte_carlo

    scenario = shipped_robust_policy.scenario_for_protocol(SCENARIOS[scenario_id], "strict")
    result = monte_carlo("ppo_robust", scenario, "realistic", draws=20, seed=7)
    assert result.success_rate >= 19 / 20, result.line()
    assert result.delta_v_median_km_s <= 1.05 * fuel_optimal_solution(SCENARIOS[scenario_id]).delta_v, result.line()
