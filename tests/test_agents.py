"""PPO training end to end: train.py in a subprocess, atomic checkpoints, resume, loading errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.config import ConfigError, apply_overrides, load_config  # noqa: E402
from agents.ppo import MODELS_DIR, ModelLoadError, PPOPolicy, shipped_policy  # noqa: E402
from orbit_env import SCENARIOS, OrbitTransferEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--hyperparams", "n_steps=64", "batch_size=64", "n_epochs=1", "--no-progress-bar", "--n-envs", "2"]


def _train(log_dir: Path, *extra: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    command = [sys.executable, str(ROOT / "train.py"), "--env", "orbit_env/PaperGEO-v0", "--log-dir", str(log_dir), *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_tiny_training_run_produces_a_model_that_loads_and_acts(tmp_path):
    result = _train(tmp_path / "run", "--timesteps", "256", "--seed", "3", *TINY)
    assert result.returncode == 0, result.stderr
    run = tmp_path / "run"
    for name in ("config.yml", "command.txt", "model.zip", "vecnormalize.npz", "evaluations.csv",
                 "best/model.zip", "best/vecnormalize.npz", "best/evaluation.json"):
        assert (run / name).is_file(), name
    assert "train.py" in (run / "command.txt").read_text()
    # The final evaluation is the last row: a deterministic episode of the true (unshaped) task.
    header, *rows = (run / "evaluations.csv").read_text().splitlines()
    assert header.startswith("num_timesteps,delta_v_km_s") and rows
    last = dict(zip(header.split(","), rows[-1].split(",")))
    assert float(last["delta_v_km_s"]) >= 0.0 and last["success"] in ("True", "False")
    # A scenario id is flown at the control step the run trained on; the registered Scenario
    # itself (0.1 s steps) is not what the policy was trained on.
    policy = PPOPolicy.from_run_folder(run, "paper-geo")
    assert policy.control_step == 1.0 and policy.feature_scenario is not None
    assert policy.scenario == SCENARIOS["paper-geo"].replace(control_step=1.0)
    with pytest.raises(ModelLoadError, match="control_step"):
        PPOPolicy.from_run_folder(run, SCENARIOS["paper-geo"])
    env = OrbitTransferEnv("paper-geo", control_step=1.0)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (2,) and np.all(np.isfinite(action))
    batch, _ = policy.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 2)
    # The seed-table report flies the final and the best model through the harness.
    from agents.report import markdown, summarize
    from baselines.evaluate import fuel_optimal_floor

    floor = fuel_optimal_floor(SCENARIOS["paper-geo"])
    for best in (False, True):
        (row,) = summarize([run], best=best)
        assert row["seed"] == 3 and row["steps"] >= 256 and row["delta_v_km_s"] >= 0.0
        assert row["ratio_to_floor"] == pytest.approx(row["delta_v_km_s"] / floor, rel=1e-12)
    assert "| 3 |" in markdown([row]) and "success 0/1" in markdown([dict(row, success=False)])
    assert "±" not in markdown([row])  # one run: no spread printed
    two = markdown([row, dict(row, seed=4, delta_v_km_s=row["delta_v_km_s"] + 0.002)])
    assert "ΔV over 2 runs" in two and "± 0.001414 km/s" in two


def test_a_killed_run_resumes_with_its_step_count(tmp_path):
    run = tmp_path / "run"
    command = [sys.executable, str(ROOT / "train.py"), "--env", "orbit_env/PaperGEO-v0", "--log-dir", str(run),
               "--timesteps", "100000", "--checkpoint-freq", "256", *TINY]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    manifest = run / "checkpoints" / "latest.json"
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline and not manifest.exists():
            time.sleep(0.2)
        assert manifest.exists(), "no checkpoint was written"
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    saved, saved_seconds = (json.loads(manifest.read_text())[key] for key in ("num_timesteps", "wall_time_s"))
    assert saved >= 256 and saved_seconds > 0.0
    target = saved + 256
    result = _train(run, "--resume", "--timesteps", str(target), "--no-progress-bar")
    assert result.returncode == 0, result.stderr
    assert f"resuming {run} from step {saved}" in result.stdout
    final = json.loads(manifest.read_text())["num_timesteps"]
    assert target <= final < target + 256  # PPO finishes its rollout: at most one more of 2 x 64 steps
    assert len((run / "command.txt").read_text().splitlines()) == 2
    # The killed invocation's time up to its last checkpoint counts in the run's wall time.
    from agents.train import read_training_time

    steps, seconds = read_training_time(run)
    assert steps == final and seconds > saved_seconds


def test_bad_config_key_and_value_give_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'learning_rat'"):
        apply_overrides(load_config("orbit_env/PaperGEO-v0"), ["learning_rat=1e-3"])
    with pytest.raises(ConfigError, match="n_steps must be"):
        apply_overrides(load_config("orbit_env/PaperGEO-v0"), ["n_steps=[1, 2]"])
    bad = tmp_path / "bad.yml"
    bad.write_text("orbit_env/PaperGEO-v0:\n  n_envz: 4\n")
    with pytest.raises(ConfigError, match="unknown key 'n_envz'"):
        load_config("orbit_env/PaperGEO-v0", bad)
    with pytest.raises(ConfigError, match="no entry"):
        load_config("orbit_env/Nowhere-v0")
    with pytest.raises(ConfigError, match="action_mode must be one of"):
        apply_overrides(load_config("orbit_env/PaperGEO-v0"), ["action_mode=polar"])
    with pytest.raises(ConfigError, match="needs error_features"):
        apply_overrides(load_config("orbit_env/PaperGEO-v0"), ["error_features=false", "predicted_miss_features=true"])
    result = _train(tmp_path / "run", "--config", str(bad), "--timesteps", "64")
    assert result.returncode == 2 and "unknown key 'n_envz'" in result.stderr
    result = _train(tmp_path / "fresh", "--resume")
    assert result.returncode == 2 and "no checkpoint" in result.stderr


def test_missing_or_corrupt_model_files_give_clear_errors(tmp_path):
    with pytest.raises(ModelLoadError, match="no model file"):
        PPOPolicy(tmp_path / "nothing.zip")
    corrupt = tmp_path / "model.zip"
    corrupt.write_bytes(b"this is not a zip file")
    with pytest.raises(ModelLoadError, match="cannot load the PPO model"):
        PPOPolicy(corrupt)




def _shipped_ids():
    from agents.ppo import shipped_model_dir

    return [sid for sid in SCENARIOS if (shipped_model_dir(sid) / "model.zip").is_file()]


#: The scenarios the README says have a shipped model.
SHIPPED = ("paper-leo", "paper-geo")


def test_the_shipped_models_are_the_ones_the_readme_lists():
    assert tuple(sorted(_shipped_ids())) == tuple(sorted(SHIPPED))


@pytest.mark.parametrize("scenario_id", SHIPPED)
def test_each_shipped_model_meets_the_success_criterion(scenario_id):
    from baselines.harness import run_episode

    scenario = shipped_policy.scenario_for_protocol(SCENARIOS[scenario_id], "strict")
    result = run_episode(shipped_policy(scenario), scenario)
    assert result.success, result.terminal_error


def test_no_shipped_model_is_a_clear_error_for_the_harness(tmp_path, monkeypatch):
    import agents.ppo

    monkeypatch.setattr(agents.ppo, "MODELS_DIR", tmp_path)  # a package that ships no model
    with pytest.raises(ModelLoadError, match="no shipped PPO model"):
        shipped_policy(SCENARIOS["paper-geo"])


@pytest.mark.parametrize("towards, scale", [("target", "linear"), ("reference", "linear"), ("coast", "linear"),
                                           ("lambert", "linear"), ("coast_lambert", "linear"), ("coast", "log"),
                                           ("coast_lambert", "log")])
def test_shaping_is_potential_based_and_telescopes(towards, scale):
    from agents.wrappers import TargetDistanceShaping

    env = TargetDistanceShaping(OrbitTransferEnv("paper-leo", control_step=10.0), gamma=1.0, towards=towards,
                                scale=scale)
    _, info = env.reset(seed=0)
    start_potential = env.potential
    total, terminated = 0.0, False
    rng = np.random.default_rng(0)
    while not terminated:
        _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 2))
        total += info["reward_shaping"]
    # With gamma = 1 the shaping terms add up to Phi(terminal) - Phi(s0) = -Phi(s0).
    assert total == pytest.approx(-start_potential, rel=1e-9)
    with pytest.raises(ValueError, match="towards"):
        TargetDistanceShaping(OrbitTransferEnv("paper-leo"), towards="moon")
    with pytest.raises(ValueError, match="scale must be one of"):
        TargetDistanceShaping(OrbitTransferEnv("paper-leo"), towards="coast", scale="cubic")


def test_the_log_potential_credits_each_halving_of_the_miss_alike():
    from agents.wrappers import penalty_potential

    linear = penalty_potential(np.array([1000.0, 2000.0]), 1.0, 0.1)
    assert linear[0] - linear[1] == pytest.approx(100.0)  # the terminal reward's slope, 0.1 per tolerance
    log = penalty_potential(np.array([1.0, 3.0, 4999.0, 9999.0]), 2.0, 0.1, "log")
    # Halving 1 + p earns 2 log 2 whether the miss is 2 tolerances or 5,000.
    assert log[0] - log[1] == pytest.approx(log[2] - log[3], rel=1e-4) == pytest.approx(2.0 * np.log(2.0), rel=1e-4)


def test_error_features_extend_the_space_and_resolve_the_tolerance():
    from agents.features import ErrorFeatures, error_features, n_features

    env = ErrorFeatures(OrbitTransferEnv("paper-geo", control_step=1.0))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12 + n_features(False),) and env.observation_space.contains(obs)
    base = env.unwrapped
    # At the target every feature is 0; one tolerance off radially reads log(2).
    target = np.array(base.scenario.target_state)
    from orbit_env import encode_observation

    at_target = encode_observation(target, target, 0.0, base.scenario.t_f, base.observation_scale)
    np.testing.assert_allclose(error_features(at_target, base.observation_scale, base.scenario), 0.0, atol=1e-6)
    off = target + [base.scenario.position_tolerance, 0.0, 0.0, 0.0]
    features = error_features(encode_observation(off, target, 0.0, base.scenario.t_f, base.observation_scale),
                              base.observation_scale, base.scenario)
    assert features[0] == pytest.approx(np.log(2.0), rel=1e-3)


def test_coast_potential_is_the_terminal_error_of_the_coasted_state():
    from agents.wrappers import TargetDistanceShaping

    env = TargetDistanceShaping(OrbitTransferEnv("paper-geo", control_step=1.0), gamma=1.0, towards="coast")
    env.reset(seed=0)
    base = env.unwrapped
    start = env.potential
    # Coasting leaves the predicted miss where it is: no shaping reward for an idle engine.
    for _ in range(20):
        _, _, _, _, info = env.step(np.zeros(2))
        assert info["reward_shaping"] == pytest.approx(0.0, abs=1e-9 * abs(start))
    # Thrusting towards the target's speed lowers the predicted miss: a positive shaping reward.
    _, _, _, _, info = env.step(np.array([0.0, 1.0]))
    assert info["reward_shaping"] > 0.0
    # Flown to t_f with the engine off, the potential one step before the end predicts the
    # environment's terminal penalty (one idle step is what is left to coast).
    steps_in_episode = len(base.scenario.step_end_times())
    for _ in range(steps_in_episode - 1 - 21):  # 21 steps flown above
        env.step(np.zeros(2))
    predicted = env.potential
    _, reward, terminated, _, info = env.step(np.zeros(2))
    assert terminated and info["reward_terminal"] == pytest.approx(predicted, rel=1e-6)


def test_predicted_miss_features_are_the_coasted_errors():
    from agents.features import ErrorFeatures, n_features
    from orbit_env.kepler import coast

    env = ErrorFeatures(OrbitTransferEnv("paper-leo", control_step=10.0), predicted=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12 + n_features(True),) and env.observation_space.contains(obs)
    scenario = env.unwrapped.scenario
    coasted = coast(scenario.initial_state, scenario.t_f, scenario)
    expected_radial = (coasted[0] - scenario.target_state[0]) / scenario.position_tolerance
    assert obs[12 + 4] == pytest.approx(np.sign(expected_radial) * np.log1p(abs(expected_radial)), rel=1e-5)
    # At t_f there is nothing left to coast: the predicted errors are the current ones.
    while True:
        obs, _, terminated, _, _ = env.step(np.zeros(2))
        if terminated:
            break
    np.testing.assert_allclose(obs[12:16], obs[16:20], rtol=1e-5, atol=1e-5)


def test_throttle_steering_actions_map_to_bounded_thrust():
    from agents.wrappers import ThrottleSteeringActions, throttle_steering_to_thrust

    # Off, full prograde, full radial outward, half retrograde; out-of-range inputs are clipped.
    thrust = throttle_steering_to_thrust([[-1.0, 0.3], [1.0, 0.0], [1.0, 0.5], [0.0, 1.0], [5.0, -0.5]])
    np.testing.assert_allclose(thrust, [[0, 0], [0, 1], [1, 0], [0, -0.5], [-1, 0]], atol=1e-7)
    rng = np.random.default_rng(1)
    norms = np.linalg.norm(throttle_steering_to_thrust(rng.uniform(-3, 3, (1000, 2))), axis=-1)
    assert norms.max() <= 1.0 + 1e-6
    env = ThrottleSteeringActions(OrbitTransferEnv("paper-geo", control_step=1.0))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    np.testing.assert_allclose(info["thrust"], [0.0, env.unwrapped.scenario.thrust_limit], atol=1e-12)


def test_a_missing_variant_model_is_a_clear_error_naming_the_variant(tmp_path, monkeypatch):
    import agents.ppo

    monkeypatch.setattr(agents.ppo, "MODELS_DIR", tmp_path)
    with pytest.raises(ModelLoadError, match="no shipped realistic PPO model for 'paper-geo'"):
        agents.ppo.shipped_realistic_policy("paper-geo")
    assert agents.ppo.shipped_realistic_policy.name == "ppo_realistic"


def test_lambert_potential_is_the_impulsive_cost_to_go():
    from agents.wrappers import LAMBERT_COST_CAP, TargetDistanceShaping
    from orbit_env.lambert import lambert, two_impulse_delta_v
    from orbit_env.kepler import polar_to_cartesian
    from orbit_env.reference import reference_for_scenario

    # At the start it is minus the impulsive reference's delta-V over dv_ref, which is that delta-V: -1.
    env = TargetDistanceShaping(OrbitTransferEnv("paper-leo", control_step=10.0), gamma=1.0, towards="lambert")
    env.reset(seed=0)
    assert env.potential == pytest.approx(-1.0, rel=1e-9)
    scenario = env.unwrapped.scenario
    # A second method: a state part-way, its cost by the scalar solver and the two velocity differences.
    state = np.array([6900.0, 1.0, 0.05, 0.00105])
    r1, v1 = polar_to_cartesian(state)
    r2, v2 = polar_to_cartesian(np.array(scenario.target_state))
    arc = lambert(r1, r2, 1500.0, scenario.mu)
    expected = np.linalg.norm(arc.v1 - v1) + np.linalg.norm(v2 - arc.v2)
    cost = two_impulse_delta_v(state[None], np.array([scenario.target_state]), np.array([1500.0]), scenario.mu, 10.0)
    assert cost[0] == pytest.approx(expected, rel=1e-9)
    assert reference_for_scenario(scenario).impulsive_delta_v == pytest.approx(
        two_impulse_delta_v(np.array([scenario.initial_state]), np.array([scenario.target_state]),
                            np.array([scenario.t_f]), scenario.mu, 10.0)[0], rel=1e-9)
    # No arc (no time left, a non-finite state, collinear with the focus) or a cost beyond it: the cap.
    bad = np.array([scenario.initial_state, [np.nan, 0, 0, 0.001], [7000.0, scenario.target_state[1] + np.pi, 0, 0.001]])
    capped = two_impulse_delta_v(bad, np.array([scenario.target_state] * 3), np.array([0.0, 100.0, 100.0]),
                                 scenario.mu, LAMBERT_COST_CAP)
    np.testing.assert_array_equal(capped, LAMBERT_COST_CAP)


def test_lambert_shaping_needs_a_fixed_target_point():
    from agents.wrappers import TargetDistanceShaping

    with pytest.raises(ValueError, match="lambert.*enforced"):
        TargetDistanceShaping(OrbitTransferEnv("paper-geo"), towards="lambert")


@pytest.mark.parametrize("towards, scale", [("lambert", "linear"), ("coast_lambert", "linear"),
                                           ("coast_lambert", "log"), ("coast", "log")])
def test_batched_lambert_shaping_equals_the_per_copy_wrapper(towards, scale):
    from agents.train import make_env, make_vec_env

    config = dict(shaping_weight=1.0, shaping_towards=towards, shaping_scale=scale, error_features=True,
                  predicted_miss_features=True, gamma=1.0, env_kwargs=dict(control_step=10.0, terminal_weight=0.1))
    batched = make_vec_env("orbit_env/PaperLEO-v0", dict(config, vec_env="batched"), 2, 0)
    single = make_env("orbit_env/PaperLEO-v0", dict(config, vec_env="dummy"))
    batched.reset()
    single.reset(seed=0)
    rng = np.random.default_rng(3)
    for _ in range(30):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        _, rewards, _, _ = batched.step(np.stack([action, action]))
        _, reward, _, _, _ = single.step(action)
        assert rewards[0] == pytest.approx(reward, rel=1e-6, abs=1e-7) and rewards[1] == rewards[0]


def test_action_deadzone_coasts_inside_and_keeps_the_direction_and_full_range():
    from agents.wrappers import DeadzoneActions, deadzone_to_thrust

    thrust = deadzone_to_thrust([[0.0, 0.0], [0.03, -0.03], [0.1, 0.0], [0.6, 0.8], [3.0, 4.0]], 0.05)
    np.testing.assert_array_equal(thrust[:2], 0.0)  # inside the zone: exactly off
    assert thrust[2, 0] == pytest.approx(0.05 / 0.95) and thrust[2, 1] == 0.0
    np.testing.assert_allclose(thrust[3], [0.6, 0.8], rtol=1e-6)  # the unit circle stays full thrust
    np.testing.assert_allclose(thrust[4] / np.linalg.norm(thrust[4]), [0.6, 0.8], rtol=1e-6)
    rng = np.random.default_rng(2)
    a = rng.normal(size=(1000, 2))
    out = deadzone_to_thrust(a, 0.2)
    outside = np.linalg.norm(a, axis=-1) > 0.2
    # Same direction, magnitude (|a| - d) / (1 - d): continuous and monotone in |a|.
    np.testing.assert_allclose(np.linalg.norm(out[outside], axis=-1),
                               (np.linalg.norm(a[outside], axis=-1) - 0.2) / 0.8, rtol=1e-5)
    env = DeadzoneActions(OrbitTransferEnv("paper-leo", control_step=10.0), 0.05)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.04, 0.0], np.float32))
    assert info["delta_v"] == 0.0
    with pytest.raises(ValueError, match="action_deadzone"):
        DeadzoneActions(OrbitTransferEnv("paper-leo"), 0.7)


def test_action_deadzone_is_the_same_on_the_per_copy_and_batched_stacks():
    from agents.config import check_config
    from agents.train import make_env, make_vec_env

    config = dict(shaping_weight=1.0, shaping_towards="coast", error_features=True, gamma=1.0, action_deadzone=0.1,
                  env_kwargs=dict(control_step=10.0, terminal_weight=0.1))
    batched = make_vec_env("orbit_env/PaperLEO-v0", dict(config, vec_env="batched"), 2, 0)
    single = make_env("orbit_env/PaperLEO-v0", dict(config, vec_env="dummy"))
    batched.reset()
    single.reset(seed=0)
    for action in ([0.05, 0.05], [0.3, -0.2], [0.0, 2.0]):
        action = np.array(action, np.float32)
        _, rewards, _, _ = batched.step(np.stack([action, action]))
        _, reward, _, _, _ = single.step(action)
        assert rewards[0] == pytest.approx(reward, rel=1e-6, abs=1e-9)  # the fuel term is in both
    with pytest.raises(ConfigError, match="action_deadzone .* needs action_mode: cartesian"):
        check_config(dict(config, action_mode="throttle_steering"), "test")
