"""Perturbation models: each does what its docstring states, seeded, and off means bit-identical."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import baselines.harness
from orbit_env import MU_EARTH, R_EARTH, OrbitEnvInputError, OrbitTransferEnv, get_scenario
from orbit_env.constants import G0
from orbit_env.dynamics import rk4_zoh, state_derivative
from orbit_env.env import fuel_reference
from orbit_env.kepler import polar_to_cartesian
from orbit_env.perturbations import (
    J2_EARTH,
    PRESETS,
    PerturbationConfig,
    PerturbedOrbitTransferEnv,
    j2_radial_acceleration,
    perturbed_state_derivative,
    rk4_zoh_j2,
)

#: Relative tolerance of a sample standard deviation against its sigma: with n >= 2000 samples
#: the standard error of a sample std is sigma / sqrt(2 n) <= 1.6 %, so 8 % is five of them.
STD_RTOL = 0.08
#: Fixed action sequence seed (the test's, not drawn inside the env).
ACTION_SEED = 12345


def _actions(n: int) -> np.ndarray:
    return np.random.default_rng(ACTION_SEED).uniform(-1.0, 1.0, size=(n, 2)).astype(np.float32)


def _fly(env, actions, seed=0):
    """Observations, rewards and infos of one episode (or len(actions) steps)."""
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


# -- off means off ---------------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["paper-leo", "paper-geo"])
@pytest.mark.parametrize("perturbations", [
    "none",
    # Active (the perturbed step runs) but without effect: a window of zero length misses no step.
    PerturbationConfig(missed_thrust_probability=1.0, missed_thrust_duration=(0.0, 0.0)),
])
def test_without_effect_bit_identical_to_unperturbed(scenario, perturbations):
    actions = _actions(3000)  # longer than either episode
    base = _fly(OrbitTransferEnv(scenario), actions, seed=3)
    perturbed = _fly(PerturbedOrbitTransferEnv(scenario, perturbations=perturbations), actions, seed=3)
    assert len(base[0]) == len(perturbed[0])
    for a, b in zip(base[0], perturbed[0]):
        assert a.tobytes() == b.tobytes()
    assert base[1] == perturbed[1]
    for a, b in zip(base[2], perturbed[2]):
        for key, value in a.items():
            if isinstance(value, np.ndarray):
                assert value.tobytes() == b[key].tobytes(), key
            else:
                assert value == b[key], key


def test_presets_and_defaults_are_off():
    assert not PerturbationConfig().active
    assert PRESETS["none"] == PerturbationConfig()
    assert PRESETS["realistic"].active and PRESETS["harsh"].active


# -- J2 --------------------------------------------------------------------------------------------
def test_j2_adds_the_stated_radial_acceleration():
    state = [7000.0, 0.3, 0.1, 1.1e-3]
    thrust = [1e-5, -2e-5]
    expected = -1.5 * 1.08263e-3 * MU_EARTH * R_EARTH**2 / 7000.0**4  # km/s^2, about -1.07e-5
    difference = perturbed_state_derivative(state, thrust, MU_EARTH) - state_derivative(state, thrust, MU_EARTH)
    assert difference[2] == pytest.approx(expected, rel=1e-12)
    assert difference[[0, 1, 3]].tolist() == [0.0, 0.0, 0.0]
    assert j2_radial_acceleration(7000.0, MU_EARTH) == pytest.approx(expected, rel=1e-12)
    assert J2_EARTH == 1.08263e-3


def test_rk4_j2_with_zero_coefficient_is_rk4_bit_for_bit():
    args = (7000.0, 0.3, 0.1, 1.1e-3, 1e-5, -2e-5, 10.0, 10, MU_EARTH)
    assert rk4_zoh_j2(*args, j2=0.0) == rk4_zoh(*args)


def test_j2_integration_conserves_the_j2_energy():
    """With J2 the conserved energy is v^2/2 - mu/r - J2 mu R^2 / (2 r^3); the Kepler one is not."""
    x = (7000.0, 0.0, 0.5, math.sqrt(MU_EARTH / 7000.0**3))

    def energies(x):
        r, _, r_dot, theta_dot = x
        kepler = 0.5 * (r_dot**2 + (r * theta_dot) ** 2) - MU_EARTH / r
        return kepler, kepler - 0.5 * J2_EARTH * MU_EARTH * R_EARTH**2 / r**3

    start = energies(x)
    kepler_drift = 0.0
    for _ in range(600):  # 6000 s, about one orbit
        x = rk4_zoh_j2(*x, 0.0, 0.0, 10.0, 10, MU_EARTH)
        kepler, total = energies(x)
        kepler_drift = max(kepler_drift, abs(kepler - start[0]))
        assert abs(total - start[1]) < 1e-10 * abs(start[1])
    assert kepler_drift > 1e-4 * abs(start[0])  # the J2 term is O(1e-3) of the energy


def test_j2_env_first_step_moves_by_half_a_t_squared():
    # paper-leo's 1 s step: the J2 displacement (~7e-6 km) is far above float64 rounding at r.
    scenario = get_scenario("paper-leo")
    base = OrbitTransferEnv(scenario)
    env = PerturbedOrbitTransferEnv(scenario, perturbations=PerturbationConfig(j2=True))
    base.reset(seed=0)
    env.reset(seed=0)
    _, _, _, _, b = base.step(np.zeros(2))
    _, _, _, _, p = env.step(np.zeros(2))
    dt = scenario.control_step
    expected = 0.5 * j2_radial_acceleration(scenario.initial_state[0], scenario.mu) * dt**2
    assert p["state"][0] - b["state"][0] == pytest.approx(expected, rel=1e-3)


# -- actuator errors -------------------------------------------------------------------------------
def _applied_over_commanded(config, steps=2500, scenario="paper-leo", seed=0):
    env = PerturbedOrbitTransferEnv(scenario, perturbations=config)
    env.reset(seed=seed)
    factors, angles = [], []
    action = np.array([0.6, 0.0])  # radial, below the bound, so angles are atan2(u_theta, u_r)
    for _ in range(steps):
        _, _, terminated, _, info = env.step(action)
        u, c = info["thrust"], info["commanded_thrust"]
        factors.append(np.hypot(*u) / np.hypot(*c))
        angles.append(math.atan2(u[1], u[0]) - math.atan2(c[1], c[0]))
        if terminated:
            break
    return np.array(factors), np.array(angles), env


def test_magnitude_and_pointing_noise_have_the_stated_statistics():
    config = PerturbationConfig(thrust_magnitude_noise_pct=2.0, pointing_noise_deg=1.0)
    factors, angles, _ = _applied_over_commanded(config)
    assert abs(factors.mean() - 1.0) < 5 * 0.02 / math.sqrt(len(factors))
    assert factors.std() == pytest.approx(0.02, rel=STD_RTOL)
    assert abs(angles.mean()) < 5 * math.radians(1.0) / math.sqrt(len(angles))
    assert angles.std() == pytest.approx(math.radians(1.0), rel=STD_RTOL)


def test_biases_are_per_episode_constants_with_the_stated_sigma():
    config = PerturbationConfig(thrust_magnitude_bias_pct=3.0, pointing_bias_deg=2.0)
    factors, angles, env = _applied_over_commanded(config, steps=50)
    draws = env.episode_draws
    np.testing.assert_allclose(factors, 1.0 + draws.magnitude_bias, rtol=1e-12)
    np.testing.assert_allclose(angles, draws.pointing_bias_rad, atol=1e-12)
    biases = []
    for seed in range(2000):
        env.reset(seed=seed)
        biases.append((env.episode_draws.magnitude_bias, env.episode_draws.pointing_bias_rad))
    biases = np.array(biases)
    assert biases[:, 0].std() == pytest.approx(0.03, rel=STD_RTOL)
    assert biases[:, 1].std() == pytest.approx(math.radians(2.0), rel=STD_RTOL)


def test_magnitude_error_may_exceed_the_bound_but_the_command_never_does():
    config = PerturbationConfig(thrust_magnitude_noise_pct=5.0)
    env = PerturbedOrbitTransferEnv("paper-geo", perturbations=config)
    env.reset(seed=0)
    limit = get_scenario("paper-geo").thrust_limit
    applied = []
    for _ in range(300):
        _, _, _, _, info = env.step(np.array([1.0, 1.0]))
        assert np.hypot(*info["commanded_thrust"]) <= limit * (1 + 1e-12)
        applied.append(np.hypot(*info["thrust"]))
    assert max(applied) > limit  # documented choice: the delivered thrust is not clipped


# -- missed thrust ---------------------------------------------------------------------------------
def test_missed_thrust_window_applies_zero_thrust():
    config = PerturbationConfig(missed_thrust_probability=1.0, missed_thrust_duration=(0.1, 0.1))
    env = PerturbedOrbitTransferEnv("paper-leo", perturbations=config)
    env.reset(seed=7)
    start, end = env.episode_draws.missed_thrust_window
    t_f = env.scenario.t_f
    assert end - start == pytest.approx(0.1 * t_f) and 0.0 <= start and end <= t_f
    t, missed_steps, delta_v = 0.0, 0, 0.0
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.array([0.0, 1.0]))
        midpoint = 0.5 * (t + info["t"])
        inside = start <= midpoint < end
        assert info["missed_thrust"] == inside
        if inside:
            missed_steps += 1
            assert info["thrust"].tolist() == [0.0, 0.0]
        else:
            assert np.hypot(*info["thrust"]) == pytest.approx(env.scenario.thrust_limit, rel=1e-12)
        delta_v += np.hypot(*info["thrust"]) * (info["t"] - t)
        t = info["t"]
    assert missed_steps == pytest.approx(0.1 * t_f / env.scenario.control_step, abs=1)
    assert info["delta_v"] == pytest.approx(delta_v, rel=1e-12)


def test_missed_thrust_probability_per_episode():
    env = PerturbedOrbitTransferEnv("paper-geo", perturbations=PerturbationConfig(
        missed_thrust_probability=0.3, missed_thrust_duration=(0.01, 0.05)))
    hits = 0
    for seed in range(1000):
        env.reset(seed=seed)
        window = env.episode_draws.missed_thrust_window
        if window is not None:
            hits += 1
            assert 0.01 * 200.0 - 1e-9 <= window[1] - window[0] <= 0.05 * 200.0 + 1e-9
    assert hits / 1000 == pytest.approx(0.3, abs=5 * math.sqrt(0.3 * 0.7 / 1000))


# -- navigation error ------------------------------------------------------------------------------
def test_navigation_noise_leaves_the_true_state_untouched():
    config = PerturbationConfig(position_noise_m=1000.0, velocity_noise_mm_s=500.0)
    actions = _actions(3000)
    base = _fly(OrbitTransferEnv("paper-leo"), actions, seed=5)
    noisy = _fly(PerturbedOrbitTransferEnv("paper-leo", perturbations=config), actions, seed=5)
    # The true state (and so the rewards) is the unperturbed one bit for bit; only what the
    # policy observes differs.
    for a, b in zip(base[2], noisy[2]):
        assert a["state"].tobytes() == b["state"].tobytes()
    assert base[1] == noisy[1]
    assert all(a.tobytes() != b.tobytes() for a, b in zip(base[0], noisy[0]))
    true = np.array([info["state"] for info in noisy[2]])
    seen = np.array([info["navigation_state"] for info in noisy[2]])
    p_true, v_true = polar_to_cartesian(true)
    p_seen, v_seen = polar_to_cartesian(seen)
    position_error_m = (p_seen - p_true).ravel() * 1e3
    velocity_error_mm_s = (v_seen - v_true).ravel() * 1e6
    assert position_error_m.std() == pytest.approx(1000.0, rel=STD_RTOL)
    assert velocity_error_mm_s.std() == pytest.approx(500.0, rel=STD_RTOL)
    assert abs(position_error_m.mean()) < 5 * 1000.0 / math.sqrt(position_error_m.size)


# -- finite propellant -----------------------------------------------------------------------------
def test_propellant_mass_follows_the_rocket_equation():
    isp = 300.0
    config = PerturbationConfig(specific_impulse_s=isp, propellant_budget=10.0)
    env = PerturbedOrbitTransferEnv("paper-geo", perturbations=config)
    _, info = env.reset(seed=0)
    scenario = env.scenario
    assert info["thrust_limit"] == scenario.thrust_limit  # u_max(t = 0) is the scenario's bound
    ve = isp * G0
    mass, t = 1.0, 0.0
    for k in range(500):
        _, _, _, _, info = env.step(np.array([0.0, 1.0]))
        dt = info["t"] - t
        # Full throttle: u_max(t_k) = F / m_k = thrust_limit / mass ratio before the step.
        assert info["thrust_limit"] == pytest.approx(scenario.thrust_limit / mass, rel=1e-12)
        assert np.hypot(*info["thrust"]) == pytest.approx(scenario.thrust_limit / mass, rel=1e-12)
        mass *= math.exp(-np.hypot(*info["thrust"]) * dt / ve)
        assert info["mass_ratio"] == pytest.approx(mass, rel=1e-12)
        t = info["t"]
    # Rocket equation over the whole burn: delta-V = ve ln(m_0 / m).
    assert info["delta_v"] == pytest.approx(ve * math.log(1.0 / info["mass_ratio"]), rel=1e-9)


def test_propellant_runs_out_at_the_budget():
    config = PerturbationConfig(specific_impulse_s=300.0, propellant_budget=0.5)
    env = PerturbedOrbitTransferEnv("paper-geo", perturbations=config)
    env.reset(seed=0)
    budget = 0.5 * fuel_reference(env.scenario)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0]))
    assert info["delta_v"] == pytest.approx(budget, rel=1e-12)
    assert info["mass_ratio"] == pytest.approx(env.episode_draws.dry_mass_ratio, rel=1e-12)
    assert info["thrust"].tolist() == [0.0, 0.0]


# -- control delay ---------------------------------------------------------------------------------
def test_delay_shifts_actions_by_one_step():
    actions = _actions(2100)
    delayed = _fly(PerturbedOrbitTransferEnv("paper-geo", perturbations=PerturbationConfig(control_delay_steps=1)),
                   actions, seed=0)
    shifted = _fly(OrbitTransferEnv("paper-geo"), np.vstack([np.zeros((1, 2), np.float32), actions]), seed=0)
    assert delayed[2][1]["thrust"].tolist() == [0.0, 0.0]
    for a, b in zip(delayed[2][1:], shifted[2][1:]):
        assert a["thrust"].tobytes() == b["thrust"].tobytes()
        assert a["state"].tobytes() == b["state"].tobytes()


# -- seeding and validation ------------------------------------------------------------------------
def test_seed_determines_every_draw():
    actions = _actions(600)
    first = _fly(PerturbedOrbitTransferEnv("paper-geo", perturbations="harsh"), actions, seed=11)
    env = PerturbedOrbitTransferEnv("paper-geo", perturbations="harsh")
    _fly(env, actions, seed=99)
    again = _fly(env, actions, seed=11)  # reseeding the same env reproduces the first run
    other = _fly(PerturbedOrbitTransferEnv("paper-geo", perturbations="harsh"), actions, seed=12)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(first[0], again[0]))
    assert first[1] == again[1]
    assert any(a.tobytes() != b.tobytes() for a, b in zip(first[0], other[0]))


def test_streams_are_independent_per_perturbation():
    actuator = PerturbationConfig(thrust_magnitude_bias_pct=1.0, pointing_bias_deg=1.0,
                                  missed_thrust_probability=0.5, missed_thrust_duration=(0.1, 0.2))
    env_a = PerturbedOrbitTransferEnv("paper-leo", perturbations=actuator)
    env_b = PerturbedOrbitTransferEnv("paper-leo", perturbations=actuator.replace(position_noise_m=10.0))
    for seed in range(20):
        env_a.reset(seed=seed)
        env_b.reset(seed=seed)
        assert env_a.episode_draws == env_b.episode_draws


@pytest.mark.parametrize("changes, name", [
    ({"thrust_magnitude_noise_pct": -1.0}, "thrust_magnitude_noise_pct"),
    ({"pointing_bias_deg": math.nan}, "pointing_bias_deg"),
    ({"missed_thrust_probability": 1.5}, "missed_thrust_probability"),
    ({"missed_thrust_duration": (0.2, 0.1)}, "missed_thrust_duration[1]"),
    ({"missed_thrust_duration": 0.1}, "missed_thrust_duration"),
    ({"specific_impulse_s": 0.0}, "specific_impulse_s"),
    ({"propellant_budget": -1.0}, "propellant_budget"),
    ({"control_delay_steps": 1.5}, "control_delay_steps"),
    ({"j2": "yes"}, "j2"),
])
def test_invalid_fields_raise_the_error_family(changes, name):
    with pytest.raises(OrbitEnvInputError, match=re.escape(name)):
        PerturbationConfig(**changes)


def test_unknown_preset_and_field_raise():
    with pytest.raises(OrbitEnvInputError, match="perturbations"):
        PerturbedOrbitTransferEnv("paper-leo", perturbations="mild")
    with pytest.raises(OrbitEnvInputError, match="unknown perturbation fields"):
        PRESETS["none"].replace(drag=True)


@pytest.mark.parametrize("preset", ["realistic", "harsh"])
def test_check_env(preset):
    check_env(PerturbedOrbitTransferEnv("paper-geo", perturbations=preset), skip_render_check=True)


# -- the reference controllers through the one harness ---------------------------------------------
# The controllers plan from their first observation: under navigation error that is another
# initial state, so they re-plan (paper-leo: a new Lambert reference, fine; paper-geo's
# 'final_orbit' reference cannot be rebuilt off the target radius and raises, and fuel_optimal
# would re-solve its NLP). So the closed-loop case flies paper-leo under the full preset and the
# open-loop plan paper-geo under the preset without navigation error.
@pytest.mark.parametrize("method, scenario_id, perturbations", [
    ("sliding_mode_strict", "paper-leo", PRESETS["realistic"]),
    ("fuel_optimal", "paper-geo", PRESETS["realistic"].replace(position_noise_m=0.0, velocity_noise_mm_s=0.0)),
])
def test_reference_controllers_run_through_the_harness(method, scenario_id, perturbations):
    """The one harness flies a perturbed environment through its ``env`` argument."""
    from baselines.methods import load_method

    scenario = get_scenario(scenario_id)
    env = PerturbedOrbitTransferEnv(scenario, perturbations=perturbations)
    result = baselines.harness.run_episode(load_method(method)(scenario), scenario, seed=4, env=env)
    assert result.end_reason == "final_time"
    assert np.isfinite(result.delta_v_km_s) and result.delta_v_km_s > 0.5 * fuel_reference(scenario)
    assert np.isfinite(result.states).all()


# -- Monte Carlo -----------------------------------------------------------------------------------
def test_monte_carlo_statistics_and_reproducibility():
    from baselines.monte_carlo import monte_carlo

    first = monte_carlo("fuel_optimal", "paper-geo", "harsh", draws=2, seed=1)
    again = monte_carlo("fuel_optimal", "paper-geo", "harsh", draws=2, seed=1)
    assert first.draws == 2 and first.errors == 0 and len(first.delta_v_km_s) == 2
    assert first.delta_v_median_km_s == pytest.approx(float(np.median(first.delta_v_km_s)))
    assert 0.0 <= first.success_rate <= 1.0 and first.wall_time_s > 0.0
    assert first.delta_v_km_s == again.delta_v_km_s and first.seeds == again.seeds
    assert first.delta_v_km_s[0] != first.delta_v_km_s[1]  # independent draws


def test_the_registered_ids_fly_a_preset_when_asked():
    import gymnasium as gym

    import orbit_env  # noqa: F401  (registers the ids)

    plain = gym.make("orbit_env/PaperGEO-v0")
    perturbed = gym.make("orbit_env/PaperGEO-v0", perturbations="realistic")
    assert type(plain.unwrapped) is OrbitTransferEnv
    assert isinstance(perturbed.unwrapped, PerturbedOrbitTransferEnv)
    assert perturbed.unwrapped.perturbations == PRESETS["realistic"]
    with pytest.raises(OrbitEnvInputError, match="perturbations must be"):
        gym.make("orbit_env/PaperGEO-v0", perturbations="stormy")


# -- the batched environment flies the same perturbations ------------------------------------------
#: Perturbed entries of the single environment's info, compared copy by copy.
_PERTURBED_INFO = ("state", "thrust", "delta_v", "commanded_thrust", "thrust_limit", "mass_ratio",
                   "navigation_state", "missed_thrust")


@pytest.mark.parametrize("scenario, preset", [
    # paper-geo's 200 one-second steps cost ~4 s a case: one preset there, every one on random-leo.
    ("paper-geo", "harsh"),
    ("random-leo", "realistic"),
    ("random-leo", "harsh"),
    ("random-leo", PRESETS["harsh"].replace(j2=False, position_noise_m=0.0)),
])
def test_batched_copies_fly_the_single_perturbed_env_bit_for_bit(scenario, preset):
    from orbit_env.vector import BatchedOrbitTransferEnv

    n, seed = 3, 11
    batched = BatchedOrbitTransferEnv(scenario, n, perturbations=preset)
    singles = [PerturbedOrbitTransferEnv(scenario, perturbations=preset) for _ in range(n)]
    observations, info = batched.reset(seed=seed)
    for i, env in enumerate(singles):
        obs, single_info = env.reset(seed=seed + i)
        assert np.array_equal(observations[i], obs)
        assert single_info["mass_ratio"] == info["mass_ratio"][i] == 1.0
    # Past every copy's first episode (autoreset in the batch, a plain reset for the single one);
    # the actions overshoot the unit disc so the bound's scaling is in the path.
    steps = max(len(env.scenario.step_end_times()) for env in singles) + 20
    actions = 1.2 * np.random.default_rng(ACTION_SEED).uniform(-1.0, 1.0, size=(steps, n, 2)).astype(np.float32)
    ended = 0
    for action in actions:
        observations, rewards, terminated, _, info = batched.step(action)
        for i, env in enumerate(singles):
            obs, reward, single_terminated, _, single_info = env.step(action[i])
            assert reward == rewards[i] and single_terminated == terminated[i]
            for key in _PERTURBED_INFO:
                assert np.array_equal(np.asarray(single_info[key]), np.asarray(info[key][i])), key
            if single_terminated:
                ended += 1
                assert np.array_equal(info["final_obs"][i], obs)
                obs, _ = env.reset()
            assert np.array_equal(observations[i], obs)
    assert ended >= n  # every copy went through an automatic reset
    assert info["mass_ratio"].min() < 1.0  # propellant was spent


def test_batched_without_perturbation_is_the_plain_batched_env():
    from orbit_env.vector import BatchedOrbitTransferEnv

    plain = BatchedOrbitTransferEnv("paper-leo", 4)
    none = BatchedOrbitTransferEnv("paper-leo", 4, perturbations="none")
    first = [plain.reset(seed=2), none.reset(seed=2)]
    assert np.array_equal(first[0][0], first[1][0]) and set(first[0][1]) == set(first[1][1])
    for action in _actions(50).reshape(25, 2, 2).repeat(2, axis=1):
        a, b = plain.step(action), none.step(action)
        assert all(np.array_equal(x, y) for x, y in zip(a[:4], b[:4]))
        assert set(a[4]) == set(b[4])


def test_batched_perturbations_train_through_the_batched_stack():
    pytest.importorskip("stable_baselines3")
    from agents.batched_wrappers import batched_training_env
    from agents.config import apply_overrides, load_config
    from agents.vec_env import OrbitVecEnv

    config = apply_overrides(load_config("orbit_env/PaperGEO-v0"), [
        "vec_env=batched", "env_kwargs={control_step: 1.0, terminal_weight: 0.1, perturbations: realistic}"])
    venv = batched_training_env("paper-geo", config, 4)
    assert venv.get_attr("perturbations") == [PRESETS["realistic"]] * 4
    venv.seed(0)
    venv.reset()
    for _ in range(3):
        venv.step_async(np.zeros((4, 2), dtype=np.float32))
        _, rewards, _, _ = venv.step_wait()
        assert np.isfinite(rewards).all()
    # SB3's face passes the perturbed entries on: propellant spent, a navigation solution that is
    # not the true state.
    plain = OrbitVecEnv("paper-geo", 2, perturbations="realistic", full_info=True)
    plain.seed(0)
    plain.reset()
    plain.step_async(np.array([[0.0, 1.0], [0.0, 1.0]], dtype=np.float32))
    _, _, _, infos = plain.step_wait()
    for info in infos:
        assert info["mass_ratio"] < 1.0 and isinstance(info["missed_thrust"], bool)
        assert not np.array_equal(info["navigation_state"], info["state"])


def test_make_vec_builds_the_batched_env_under_a_preset():
    import gymnasium as gym

    import orbit_env  # noqa: F401  (registers the ids)

    envs = gym.make_vec("orbit_env/PaperGEO-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        perturbations="realistic")
    assert envs.unwrapped.perturbations == PRESETS["realistic"]
    envs.reset(seed=0)
    info = envs.step(np.zeros((2, 2), dtype=np.float32))[4]
    assert info["mass_ratio"].shape == (2,) and info["navigation_state"].shape == (2, 4)
