"""The Gymnasium environment: API conventions, determinism, bounds, bad input, rendering."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import orbit_env  # noqa: F401  (registers the ids)
from orbit_env import ENV_IDS, SCENARIOS, OrbitTransferEnv, decode_observation

ALL_IDS = ["orbit_env/OrbitTransfer-v0", *ENV_IDS.values()]
SEED = 1234


def test_every_registered_scenario_has_an_id():
    assert set(ENV_IDS) == set(SCENARIOS)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_check_env(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    sb3_env_checker.check_env(env.unwrapped, warn=True)
    env.close()


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    trace = [obs]
    rewards = []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(trace), np.array(rewards), info


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_determinism(env_id):
    actions = np.random.default_rng(SEED).uniform(-1, 1, size=(300, 2))
    a = _rollout(gym.make(env_id), SEED, actions)
    b = _rollout(gym.make(env_id), SEED, actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_family_draws_depend_on_the_seed():
    env = gym.make("orbit_env/RandomLEO-v0")
    env.reset(seed=1)
    first = env.unwrapped.scenario
    env.reset(seed=2)
    assert env.unwrapped.scenario != first
    env.reset(seed=1)
    assert env.unwrapped.scenario == first


@pytest.mark.parametrize("env_id", ENV_IDS.values())
def test_thrust_bound_never_exceeded_and_observations_stay_in_the_box(env_id):
    env = gym.make(env_id)
    rng = np.random.default_rng(SEED)
    env.reset(seed=SEED)
    limit = env.unwrapped.scenario.thrust_limit
    huge = [(1e30, 1e30), (-1e300, 5.0), (1e308, -1e308), (0.0, -7.0)]
    for k in range(400):
        action = huge[k % 4] if k % 5 == 0 else rng.uniform(-1.0, 1.0, 2) * rng.choice([1, 10, 1e6])
        obs, _, terminated, _, info = env.step(np.asarray(action))
        assert math.hypot(*info["thrust"]) <= limit * (1.0 + 1e-12)
        assert env.observation_space.contains(obs)
        if terminated:
            env.reset()


@pytest.mark.parametrize(
    "action",
    [np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.zeros(3), np.zeros((1, 2)), 0.5, [[0.1, 0.2]]],
    ids=["nan", "inf", "shape3", "shape1x2", "scalar", "nested"],
)
def test_bad_actions_raise(action):
    env = OrbitTransferEnv("paper-leo")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(action)


def test_step_before_reset_and_after_end_raise():
    env = OrbitTransferEnv("paper-geo")
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2))
    env.reset()
    terminated = False
    while not terminated:
        _, _, terminated, _, _ = env.step(np.zeros(2))
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2))


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="unknown scenario"):
        OrbitTransferEnv("nowhere")
    with pytest.raises(ValueError, match="render_mode"):
        OrbitTransferEnv("paper-leo", render_mode="ascii")
    with pytest.raises(ValueError, match="terminal_weight"):
        OrbitTransferEnv("paper-leo", terminal_weight=float("nan"))
    with pytest.raises(ValueError, match="control_step"):
        OrbitTransferEnv("paper-leo", control_step=-1.0)
    env = OrbitTransferEnv("paper-leo")
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"initial_sate": (7000.0, 0.0, 0.0, 1e-3)})
    with pytest.raises(ValueError, match="Earth's surface"):
        env.reset(options={"initial_state": (6000.0, 0.0, 0.0, 1e-3)})


@pytest.mark.parametrize("scenario_id", ["paper-leo", "paper-geo"])
def test_zero_thrust_episode_ends_exactly_at_t_f(scenario_id):
    env = OrbitTransferEnv(scenario_id)
    obs, info = env.reset(seed=0)
    scenario = env.scenario
    steps = 0
    terminated = False
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(np.zeros(2))
        assert not truncated
        steps += 1
    assert info["t"] == scenario.t_f
    assert steps == math.ceil(scenario.t_f / scenario.control_step - 1e-9)
    assert info["delta_v"] == 0.0 and info["end_reason"] == "final_time"
    assert not info["success"]  # coasting never reaches another orbit
    assert reward == info["reward_terminal"] < 0.0
    # The coast is exact Kepler motion: compare with the closed form.
    exact = orbit_env.kepler_propagate(scenario.initial_state, scenario.t_f)
    np.testing.assert_allclose(info["state"], exact, rtol=1e-10, atol=1e-12)


def test_delta_v_accounting_under_full_thrust():
    env = OrbitTransferEnv("paper-geo")
    env.reset(seed=0)
    total_fuel_reward = 0.0
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.array([0.0, 1.0]))
        total_fuel_reward += info["reward_fuel"]
    limit, t_f = env.scenario.thrust_limit, env.scenario.t_f
    assert info["delta_v"] == pytest.approx(limit * t_f, rel=1e-12)
    assert total_fuel_reward == pytest.approx(-info["delta_v"] / env.reference.impulsive_delta_v, rel=1e-12)


def test_crash_terminates_with_reason():
    env = OrbitTransferEnv("paper-leo")
    env.reset(seed=0, options={"initial_state": (6500.0, 0.0, -1.0, 1.0e-3)})
    terminated = False
    while not terminated:
        obs, _, terminated, _, info = env.step(np.array([-1.0, -1.0]))
    assert info["end_reason"] == "crash" and not info["success"]
    assert info["t"] < env.scenario.t_f
    assert env.observation_space.contains(obs)


def test_reset_option_sets_the_initial_state():
    env = OrbitTransferEnv("paper-leo")
    start = (6800.0, 0.1, 0.01, 1.12e-3)
    _, info = env.reset(options={"initial_state": start})
    np.testing.assert_array_equal(info["state"], start)
    assert env.reference.state(0.0)[0] == pytest.approx(6800.0)
    # The next plain reset goes back to the scenario's own start.
    _, info = env.reset()
    np.testing.assert_array_equal(info["state"], SCENARIOS["paper-leo"].initial_state)


@pytest.mark.parametrize("scenario_id, control_step", [("paper-leo", 10.0), ("paper-geo", 1.5), ("random-leo", None)])
def test_a_start_part_way_continues_the_full_episode_bit_for_bit(scenario_id, control_step):
    """reset(options={"initial_time": t, "initial_state": x}) with the (t, x) a full episode passed
    through flies that episode's remaining steps exactly: observations, rewards, end."""
    env = OrbitTransferEnv(scenario_id, control_step=control_step)
    env.reset(seed=2)
    actions = np.random.default_rng(0).uniform(-1, 1, (5000, 2)).astype(np.float32)
    history = []
    for action in actions:
        obs, reward, terminated, _, info = env.step(action)
        history.append((obs, reward, info))
        if terminated:
            break
    assert terminated
    for k in (1, len(history) // 3, len(history) - 1):  # enter after step k
        _, _, at = history[k - 1]
        entered = OrbitTransferEnv(scenario_id, control_step=control_step)
        obs, info = entered.reset(seed=2, options={"initial_time": at["t"], "initial_state": at["state"]})
        np.testing.assert_array_equal(obs, history[k - 1][0])
        assert info["t"] == at["t"] and entered.scenario == env.scenario
        for j in range(k, len(history)):
            obs, reward, terminated, _, info = entered.step(actions[j])
            np.testing.assert_array_equal(obs, history[j][0])
            assert reward == history[j][1] and terminated == (j == len(history) - 1)
        assert info["terminal_error"] == history[-1][2]["terminal_error"]
        # The episode's own delta-V counts from the start it was given.
        assert info["delta_v"] == pytest.approx(history[-1][2]["delta_v"] - at["delta_v"], rel=1e-9, abs=1e-12)


def test_a_start_part_way_defaults_to_the_reference_and_checks_the_time():
    env = OrbitTransferEnv("paper-leo", control_step=10.0)
    _, info = env.reset(options={"initial_time": 1234.5})
    np.testing.assert_array_equal(info["state"], env.reference.state(1234.5))
    assert info["t"] == 1234.5
    # Off the grid: the first step ends at the next grid time.
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["t"] == 1240.0
    t_f = env.scenario.t_f
    for bad in (-1.0, t_f, t_f + 5.0, math.nan, "soon", None):
        with pytest.raises(ValueError, match=r"initial_time"):
            env.reset(options={"initial_time": bad})


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_observation_decodes_to_the_physical_state(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=3)
    for _ in range(50):
        obs, _, _, _, info = env.step(np.array([0.3, 0.8]))
    unwrapped = env.unwrapped
    decoded = decode_observation(obs, unwrapped.observation_scale)
    state, target = info["state"], np.array(unwrapped.scenario.target_state)
    # float32 keeps ~7 significant digits: well under a metre and a mm/s here.
    np.testing.assert_allclose(decoded.state, state, rtol=2e-7, atol=1e-9)
    np.testing.assert_allclose(decoded.target, target, rtol=2e-6, atol=1e-9)
    assert decoded.t == pytest.approx(info["t"], rel=1e-6)
    assert decoded.t_f == pytest.approx(unwrapped.scenario.t_f, rel=1e-6)
    # Batched decoding has the same content.
    batch = decode_observation(np.stack([obs, obs]), unwrapped.observation_scale)
    np.testing.assert_array_equal(batch.state[1], decoded.state)


def test_decode_rejects_wrong_size():
    env = OrbitTransferEnv("paper-leo")
    with pytest.raises(ValueError, match="12 entries"):
        decode_observation(np.zeros(5), env.observation_scale)


def test_control_step_override_changes_the_grid():
    env = gym.make("orbit_env/PaperLEO-v0", control_step=10.0)
    env.reset(seed=0)
    steps = 0
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(2))
        steps += 1
    assert steps == 279 and info["t"] == env.unwrapped.scenario.t_f


def test_overrun_extends_the_episode_with_a_step_at_t_f():
    scenario = SCENARIOS["paper-geo"].replace(overrun=25.05)
    env = OrbitTransferEnv(scenario)
    env.reset()
    times = []
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(2))
        times.append(info["t"])
    assert scenario.t_f in times
    assert times[-1] == pytest.approx(scenario.t_end)


@pytest.mark.parametrize("env_id", ENV_IDS.values())
def test_rgb_array_render(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([0.0, 1.0]))
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    # Earth, orbits, path and spacecraft colours are all present.
    colours = {tuple(c) for c in frame.reshape(-1, 3)[::7]}
    assert len(colours) >= 5
    env.close()


def test_human_render_draws_in_a_window(monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")  # no screen here: the window machinery runs on the off-screen backend
    import matplotlib.pyplot as plt

    env = gym.make("orbit_env/PaperGEO-v0", render_mode="human")
    monkeypatch.setattr(plt, "pause", lambda interval: None)
    before = set(plt.get_fignums())
    env.reset(seed=0)
    env.step(np.array([0.0, 1.0]))
    assert len(set(plt.get_fignums()) - before) == 1  # one window, drawn at each step
    env.close()
    assert set(plt.get_fignums()) - before == set()  # close() closes it
