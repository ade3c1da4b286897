"""train.py's batched stack (``vec_env: batched``) computes what the per-copy wrappers compute.

The shaping rewards, error features (current and predicted at t_f) and terminal observations of
``agents.batched_wrappers.BatchedLearningAids`` on an OrbitVecEnv are checked against the
DummyVecEnv of single environments in ``TargetDistanceShaping`` / ``ErrorFeatures`` on the same
random actions; the array Kepler coast against ``orbit_env.kepler.kepler_propagate`` row by row.
"""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from orbit_env.kepler import coast, coast_batch, kepler_propagate_batch, kepler_propagate_rows  # noqa: E402
from agents.batched_wrappers import BatchedAidsError, BatchedLearningAids  # noqa: E402
from agents.config import ConfigError, apply_overrides, check_config, load_config  # noqa: E402
from agents.train import main, make_vec_env  # noqa: E402
from agents.vec_env import OrbitVecEnv  # noqa: E402
from orbit_env import MU_EARTH, SCENARIOS  # noqa: E402
from orbit_env.kepler import kepler_propagate  # noqa: E402

#: Agreement asked of the batched aids: relative to the size of the quantity (the shaping term is
#: a difference of potentials of ~1e3-1e5, so it is measured against the potential).
RTOL = 1e-9
#: Every implementation of the coast agrees with the scalar one to round-off.
KEPLER_RTOL = 1e-11
SEED = 20261215


def _random_states(rng, scenario_id: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Polar states around the scenario's start, a few of them on hyperbolas, and coast times (s)."""
    start = np.array(SCENARIOS[scenario_id].initial_state)
    states = start * (1.0 + rng.normal(0.0, [0.05, 0.0, 0.0, 0.05], (n, 4)))
    states[:, 1] = rng.uniform(-10.0, 10.0, n)
    states[:, 2] = rng.normal(0.0, 0.5, n)
    states[:8, 3] *= 1.6  # above escape speed
    return states, rng.uniform(-5000.0, 30000.0, n)


@pytest.mark.parametrize("scenario_id", ["paper-leo", "paper-geo"])
@pytest.mark.parametrize("propagate", [kepler_propagate_batch, kepler_propagate_rows])
def test_array_kepler_coast_matches_the_scalar_one_row_by_row(scenario_id, propagate):
    states, durations = _random_states(np.random.default_rng(SEED), scenario_id, 400)
    expected = np.array([kepler_propagate(x, dt, MU_EARTH) for x, dt in zip(states, durations)])
    coasted, ok = propagate(states, durations, MU_EARTH)
    assert ok.all()
    scale = np.abs(expected).max(axis=0)  # theta_dot and r_dot pass through 0: compare per column's size
    assert np.all(np.abs(coasted - expected) <= KEPLER_RTOL * np.maximum(np.abs(expected), 1e-3 * scale))


def _ellipses(rng, eccentricities, per: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Polar states on ellipses of each eccentricity (perigee 7000 km), prograde and retrograde,
    at random true anomalies, and coast times either way of 1 s to ~1e6 s (many revolutions)."""
    states, durations = [], []
    for e in eccentricities:
        p = 7000.0 * (1.0 + e)
        for k in range(per):
            nu = rng.uniform(-np.pi, np.pi)
            r = p / (1.0 + e * np.cos(nu))
            h = np.sqrt(MU_EARTH * p) * (1.0 if k % 2 else -1.0)
            states.append((r, rng.uniform(-5.0, 5.0), MU_EARTH / abs(h) * e * np.sin(nu), h / r**2))
            durations.append(rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(0.0, 6.0))
    return np.array(states), np.array(durations)


@pytest.mark.parametrize("propagate", [kepler_propagate_batch, kepler_propagate_rows])
def test_array_kepler_coast_matches_the_scalar_one_on_any_ellipse(propagate):
    # Circles (e = 0 exactly: no perigee to measure from), near-circles, the two sides of the
    # solver's starting-guess switch at e = 0.8, and up to e = 0.999, where round-off keeps
    # Newton's step above the tolerance and the scalar solver accepts by its error bound instead
    # (it refused one in five of these before); the row kernel's formulation
    # (orbit_env.kepler._coast_row) differs from the scalar one's, so this is a second method.
    states, durations = _ellipses(np.random.default_rng(SEED),
                                  (0.0, 1e-12, 1e-6, 0.01, 0.3, 0.79, 0.81, 0.9, 0.99, 0.995, 0.999))
    expected = np.array([kepler_propagate(x, dt, MU_EARTH) for x, dt in zip(states, durations)])
    coasted, ok = propagate(states, durations, MU_EARTH)
    assert ok.all()
    scale = np.abs(expected).max(axis=0)
    assert np.all(np.abs(coasted - expected) <= KEPLER_RTOL * np.maximum(np.abs(expected), 1e-3 * scale))


def test_row_kernel_coasts_conserve_the_orbit_and_return_to_their_start_near_a_parabola():
    # e = 0.995 and 0.999: the invariants of the coast and its round trip, a check that needs
    # neither of the other two solvers.
    states, durations = _ellipses(np.random.default_rng(SEED + 1), (0.995, 0.999))
    there, ok = kepler_propagate_rows(states, durations, MU_EARTH)
    back, ok_back = kepler_propagate_rows(there, -durations, MU_EARTH)
    assert ok.all() and ok_back.all()

    def energy_and_momentum(x):
        r, _, r_dot, theta_dot = x.T
        return 0.5 * (r_dot**2 + (r * theta_dot) ** 2) - MU_EARTH / r, r * r * theta_dot

    # Near a parabola the energy is a difference of terms ~a/r ~ 1/(1 - e) = 1000 times its size:
    # 1e-16 x 1e3, with a margin of 100 (the angular momentum has no such cancellation). The
    # round trip also passes Kepler's equation twice, whose dE/dM = 1/(1 - e cos E) reaches 1000.
    energy, momentum = energy_and_momentum(states)
    energy_there, momentum_there = energy_and_momentum(there)
    np.testing.assert_allclose(energy_there, energy, rtol=1e-11)
    np.testing.assert_allclose(momentum_there, momentum, rtol=1e-12)
    np.testing.assert_allclose(back[:, 0], states[:, 0], rtol=1e-9)
    np.testing.assert_allclose(back[:, 1], states[:, 1], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(back[:, 2:], states[:, 2:], rtol=1e-9, atol=1e-9 * np.abs(states[:, 2]).max())


def test_coast_batch_keeps_zero_durations_and_hands_rejected_rows_to_coast():
    scenario = SCENARIOS["paper-leo"]
    r = scenario.initial_state[0]
    escape = np.sqrt(2.0 * MU_EARTH / r) / r  # a parabola: Kepler's equations do not apply
    states = np.array([scenario.initial_state, (r, 0.3, 0.0, escape), scenario.initial_state])
    durations = np.array([0.0, 600.0, 1200.0])
    coasted = coast_batch(states, durations, MU_EARTH, [scenario])
    assert np.array_equal(coasted[0], states[0])
    for i in (1, 2):
        np.testing.assert_allclose(coasted[i], coast(states[i], durations[i], scenario), rtol=1e-12)
    assert not kepler_propagate_batch(states[1:2], durations[1:2], MU_EARTH)[1][0]
    assert not kepler_propagate_rows(states[1:2], durations[1:2], MU_EARTH)[1][0]


def _potentials(dummy) -> np.ndarray:
    return np.array([env.get_wrapper_attr("_potential") for env in dummy.envs])


def _compare_stacks(env_id: str, config: dict, n_envs: int, steps: int, seed: int = 0) -> int:
    """Step both stacks on the same random actions; returns how many episodes ended."""
    config = {**config, "normalize_observations": False, "normalize_rewards": False}
    dummy = make_vec_env(env_id, {**config, "vec_env": "dummy"}, n_envs, seed)
    batched = make_vec_env(env_id, {**config, "vec_env": "batched"}, n_envs, seed)
    assert isinstance(batched, BatchedLearningAids) and batched.observation_space == dummy.observation_space
    np.testing.assert_allclose(batched.reset(), dummy.reset(), rtol=RTOL, atol=0.0)
    rng = np.random.default_rng(SEED)
    ended = 0
    for _ in range(steps):
        # Mostly coasting with bursts of thrust: the shaping term is then mostly a cancellation.
        actions = (rng.uniform(-1.0, 1.0, (n_envs, 2)) * (rng.uniform(size=(n_envs, 1)) < 0.3)).astype(np.float32)
        before = _potentials(dummy)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        obs_b, rew_b, done_b, info_b = batched.step(actions)
        assert np.array_equal(done_b, done_d)
        assert np.all(np.abs(rew_b - rew_d) <= RTOL * np.maximum(np.abs(before), 1.0) + np.spacing(np.abs(rew_d)))
        np.testing.assert_allclose(obs_b, obs_d, rtol=RTOL, atol=1e-12)
        for i in np.flatnonzero(done_d).tolist():
            ended += 1
            np.testing.assert_allclose(info_b[i]["terminal_observation"], info_d[i]["terminal_observation"],
                                       rtol=RTOL, atol=1e-12)
            assert info_b[i]["episode"]["r"] == pytest.approx(info_d[i]["episode"]["r"], rel=RTOL)
            assert info_b[i]["success"] == info_d[i]["success"]
    return ended


def test_batched_stack_matches_the_per_copy_wrappers_on_paper_leo():
    # The LEO recipe (coast shaping, current and predicted-miss features); 300 steps > one episode.
    assert _compare_stacks("orbit_env/PaperLEO-v0", load_config("orbit_env/PaperLEO-v0"), 3, 300) >= 3


def test_batched_stack_matches_the_per_copy_wrappers_on_paper_geo():
    # The GEO recipe with the predicted-miss features added; 300 steps > one 200-step episode.
    config = {**load_config("orbit_env/PaperGEO-v0"), "predicted_miss_features": True}
    assert _compare_stacks("orbit_env/PaperGEO-v0", config, 3, 300) >= 3


def test_batched_stack_matches_with_target_shaping_and_throttle_steering_across_episodes():
    config = {**load_config("orbit_env/PaperGEO-v0"), "shaping_towards": "target", "action_mode": "throttle_steering",
              "action_deadzone": 0.0, "env_kwargs": {"control_step": 10.0, "terminal_weight": 0.1}}
    assert _compare_stacks("orbit_env/PaperGEO-v0", config, 2, 100) >= 8


def test_batched_stack_matches_on_a_family_where_each_copy_flies_its_own_draw():
    # Terminal observations carry the features of the scenario that ended, not of the next draw.
    config = {**load_config("orbit_env/RandomLEO-v0"), "env_kwargs": {"control_step": 200.0, "terminal_weight": 0.1}}
    assert _compare_stacks("orbit_env/RandomLEO-v0", config, 3, 60, seed=5) >= 3


def test_vec_env_switch_is_validated_and_the_paper_recipes_run_batched():
    config = load_config("orbit_env/PaperLEO-v0")
    assert config["vec_env"] == "batched"  # since 2026-12-22; the default of a config that omits it is dummy
    assert "vec_env" not in load_config("orbit_env/RandomLEO-v0")
    with pytest.raises(ConfigError, match=r"vec_env must be one of \('dummy', 'batched'\), got 'subproc'"):
        apply_overrides(config, ["vec_env=subproc"])
    with pytest.raises(ConfigError, match="shaping_towards 'reference' is not available with vec_env 'batched'"):
        check_config({**config, "vec_env": "batched", "shaping_towards": "reference"}, "test")
    with pytest.raises(BatchedAidsError, match="allowed: \\('target', 'coast', 'plan', 'lambert', 'coast_lambert'\\)"):
        BatchedLearningAids(OrbitVecEnv("paper-leo", 2), shaping_weight=1.0, towards="reference")
    assert isinstance(BatchedAidsError("x"), ValueError)


def test_train_py_trains_on_the_batched_stack(tmp_path):
    run = tmp_path / "run"
    assert main(["--env", "orbit_env/PaperLEO-v0", "--log-dir", str(run), "--timesteps", "128", "--n-envs", "8",
                 "--no-progress-bar", "--hyperparams", "vec_env=batched", "n_steps=16", "batch_size=64",
                 "n_epochs=1"]) == 0
    assert (run / "model.zip").is_file() and (run / "vecnormalize.npz").is_file()
    assert "vec_env: batched" in (run / "config.yml").read_text()


def test_part_way_starts_lie_on_the_floor_or_the_reference():
    from agents.curriculum import PartWayStarts
    from baselines.fuel_optimal import fuel_optimal_solution

    scenario = SCENARIOS["paper-leo"]
    floor = fuel_optimal_solution(scenario)  # cached
    rng = np.random.default_rng(0)
    assert all(PartWayStarts(0.0)(scenario, rng) is None for _ in range(50))
    on_floor = [PartWayStarts(1.0, "floor")(scenario, rng) for _ in range(50)]
    for t0, state in on_floor:
        k = int(np.flatnonzero(floor.times == t0)[0])  # one of the floor's grid times before t_f
        assert k < len(floor.times) - 1
        np.testing.assert_array_equal(state, floor.states[k])
    half = [PartWayStarts(0.5, "reference")(scenario, rng) for _ in range(400)]
    entered = [start for start in half if start is not None]
    assert 150 < len(entered) < 250
    assert all(0.0 <= t0 < scenario.t_f and state is None for t0, state in entered)
    for bad in ({"fraction": 1.5}, {"fraction": 0.5, "along": "lambert"}):
        with pytest.raises(ValueError, match=next(iter(bad)) if len(bad) == 1 else "along"):
            PartWayStarts(**bad)


def test_start_part_way_trains_on_batched_copies_that_enter_part_way():
    config = load_config("orbit_env/PaperLEO-v0")
    config = check_config({**config, "vec_env": "batched", "start_part_way": 1.0, "start_along": "reference"}, "test")
    venv = make_vec_env("orbit_env/PaperLEO-v0", config, 4, seed=0)
    venv.reset()
    from orbit_env import decode_observation

    # The environment's 12 entries lead the observation (the features follow), before normalization.
    decoded = decode_observation(venv.get_original_obs()[:, :12], venv.unwrapped.env.observation_scale)
    assert np.all(decoded.t > 1.0)  # every copy entered part-way
    with pytest.raises(ConfigError, match="start_part_way needs vec_env: batched"):
        check_config({**config, "vec_env": "dummy"}, "test")
    with pytest.raises(ConfigError, match="start_part_way must be"):
        check_config({**config, "start_part_way": 2.0}, "test")
    with pytest.raises(BatchedAidsError, match="start_along 'floor' needs a single scenario"):
        make_vec_env("orbit_env/RandomLEO-v0", {**config, "start_along": "floor"}, 2, seed=0)


_COMPILED_CASES = {
    "paper-leo recipe (coast shaping, predicted misses)": ("paper-leo", {"recipe": "orbit_env/PaperLEO-v0"}),
    "paper-geo, shaping towards the target": ("paper-geo", {"recipe": "orbit_env/PaperGEO-v0", "shaping_towards": "target"}),
    "paper-geo, features only": ("paper-geo", {"error_features": True}),
    "random-leo family, coast shaping": ("random-leo", {"error_features": True, "predicted_miss_features": True,
                                                         "shaping_weight": 1.0, "shaping_towards": "coast"}),
}


@pytest.mark.parametrize("case", list(_COMPILED_CASES))
def test_the_compiled_aids_equal_the_numpy_aids_bit_for_bit(case):
    pytest.importorskip("numba")
    from agents.batched_wrappers import batched_training_env

    scenario, options = _COMPILED_CASES[case]
    options = dict(options)
    recipe = options.pop("recipe", None)
    config = {**(load_config(recipe) if recipe else {}), **options}
    aids = batched_training_env(scenario, config, 32)
    aids.reset()
    rng = np.random.default_rng(SEED)
    compared = 0
    for _ in range(150):
        aids.step_async(rng.uniform(-1, 1, (32, 2)).astype(np.float32))
        observations, _, _, _ = aids.venv.step_wait()
        parameters = aids._parameters()
        compiled = aids._compiled_aids(observations, parameters)
        assert compiled is not None  # the kernel applies to every case here
        expected, _, potential = aids._numpy_aids(observations, parameters, None, None)
        assert np.array_equal(compiled[0], expected) and compiled[0].dtype == np.float32
        assert np.array_equal(compiled[1], potential)
        compared += 1
    assert compared == 150


def test_the_compiled_aids_hand_a_coast_kepler_refuses_to_the_numpy_path():
    pytest.importorskip("numba")
    from agents.batched_wrappers import batched_training_env

    # The coast potential (the one the kernel computes by Kepler) with the predicted-miss features.
    config = {**load_config("orbit_env/PaperLEO-v0"), "shaping_towards": "coast"}
    aids = batched_training_env("paper-leo", config, 4)
    observations = aids.reset()
    env = aids.batched
    # Copy 1 on a parabola (e = 1 to round-off): Kepler's equation is refused there, RK4 coasts it.
    r = env._x[0, 1]
    env._x[2, 1], env._x[3, 1] = 0.0, np.sqrt(2.0 * MU_EARTH / r) / r
    observations = env._observations()
    assert aids._compiled_aids(observations, aids._parameters()) is None
    with_features, _, potential = aids._aids(observations, aids._parameters(), None, None)
    assert np.isfinite(with_features).all() and np.isfinite(potential).all()
    assert aids.observation_space.contains(with_features[0]) and with_features.shape == (4, aids.observation_space.shape[0])


def test_the_compiled_aids_are_not_used_where_they_do_not_apply():
    from agents.batched_wrappers import batched_training_env

    config = {**load_config("orbit_env/PaperLEO-v0"), "shaping_towards": "plan", "plan_miss_features": True}
    aids = batched_training_env("paper-leo", config, 4)
    observations = aids.reset()
    assert aids._compiled_aids(observations, aids._parameters()) is None  # the plan's aids: NumPy only
    numpy_only = batched_training_env("paper-leo", load_config("orbit_env/PaperLEO-v0"), 4, backend="numpy")
    observations = numpy_only.reset()
    assert numpy_only._compiled_aids(observations, numpy_only._parameters()) is None
