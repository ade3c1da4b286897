"""The batched environment: agreement with the single one, auto-reset, seeding, bad input, SB3."""

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
from gymnasium.vector import AutoresetMode
import numpy as np
import pytest

import orbit_env  # noqa: F401  (registers the ids)
from orbit_env import ENV_IDS, SCENARIOS, OrbitTransferEnv
from orbit_env.errors import OrbitEnvInputError
from orbit_env.vector import (
    END_REASONS,
    BatchedOrbitTransferEnv,
    limit_thrust,
    numba_available,
    step_counts,
    step_end_times,
    thrust_magnitude,
)

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(not numba_available(), reason="numba not installed"))]
#: Agreement tolerance with the single environment, relative; in practice the two agree bit for bit.
RTOL = 0.0

#: Start states that end an episode early, one per reason (from paper-leo's 6778 km circle).
CRASHING = (6500.0, 0.0, -1.0, 1.0e-3)
ESCAPING = (7000.0, 0.0, 15.0, 1.1e-3)
TOO_FAST = (7000.0, 0.0, 40.0, 1.1e-3)  # beyond the speed bound: "out_of_bounds" at once

CASES = {
    # (scenario, control_step override, per-copy initial states or None)
    "paper-leo": ("paper-leo", 30.0, None),
    "paper-geo": ("paper-geo", 2.0, None),
    "random-leo": ("random-leo", None, None),
    "overrun": (SCENARIOS["paper-geo"].replace(overrun=25.05, control_step=1.5, max_integration_step=0.5), None, None),
    "early-ends": ("paper-leo", 30.0, [SCENARIOS["paper-leo"].initial_state, CRASHING, ESCAPING, TOO_FAST]),
    # Each member's last step before t_f is its own fraction of 7.3 s: copies with different RK4
    # sub-step counts in one call.
    "mixed-substeps": (dataclasses.replace(SCENARIOS["random-leo"], control_step=7.3, max_integration_step=1.0), None, None),
}


def _run_both(case, backend, num_envs, steps, seed=3):
    """Step a batched env and num_envs single envs with the same actions; yield both results."""
    scenario, control_step, initial_states = CASES[case]
    batched = BatchedOrbitTransferEnv(scenario, num_envs, control_step=control_step, backend=backend)
    singles = [OrbitTransferEnv(scenario, control_step=control_step) for _ in range(num_envs)]
    options = None if initial_states is None else {"initial_state": np.array(initial_states)}
    obs, info = batched.reset(seed=seed, options=options)
    single_obs = []
    for i, env in enumerate(singles):
        single_options = None if initial_states is None else {"initial_state": initial_states[i]}
        single_obs.append(env.reset(seed=seed + i, options=single_options)[0])
    np.testing.assert_array_equal(obs, np.array(single_obs))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        # Beyond the box on purpose: longer vectors are scaled to the bound in both.
        actions = rng.uniform(-1.5, 1.5, size=(num_envs, 2)).astype(np.float32)
        batch_result = batched.step(actions)
        single_results = []
        for i, env in enumerate(singles):
            result = env.step(actions[i])
            reset_obs = env.reset()[0] if result[2] else None
            single_results.append((result, reset_obs))
        yield batched, batch_result, single_results


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_batched_env_matches_the_single_env_step_by_step(case, backend):
    num_envs = 4
    reasons = set()
    episodes = 0
    for batched, (obs, rewards, terminated, truncated, info), singles in _run_both(case, backend, num_envs, 400):
        assert not truncated.any()
        for i, ((s_obs, s_reward, s_terminated, _, s_info), s_reset_obs) in enumerate(singles):
            assert terminated[i] == s_terminated
            np.testing.assert_allclose(info["state"][i], s_info["state"], rtol=RTOL, atol=0)
            assert info["t"][i] == pytest.approx(s_info["t"], rel=RTOL, abs=0)
            np.testing.assert_allclose(info["thrust"][i], s_info["thrust"], rtol=RTOL, atol=0)
            for key in ("delta_v", "reward_fuel", "reward_terminal"):
                assert info[key][i] == pytest.approx(s_info[key], rel=RTOL, abs=1e-300), key
            assert rewards[i] == pytest.approx(s_reward, rel=RTOL, abs=1e-300)
            if s_terminated:
                episodes += 1
                reasons.add(s_info["end_reason"])
                assert info["_final_obs"][i] and info["end_reason"][i] == s_info["end_reason"]
                np.testing.assert_allclose(info["final_obs"][i], s_obs, rtol=RTOL, atol=0)
                assert info["success"][i] == s_info["success"]
                for key, value in s_info["terminal_error"].items():
                    assert info["terminal_error"][key][i] == pytest.approx(value, rel=RTOL, abs=1e-300), key
                # Automatic reset: the returned observation starts the next episode.
                np.testing.assert_allclose(obs[i], s_reset_obs, rtol=RTOL, atol=0)
            else:
                np.testing.assert_allclose(obs[i], s_obs, rtol=RTOL, atol=0)
        assert batched.observation_space.contains(obs)
    assert episodes >= num_envs  # every copy finished at least one episode
    if case == "early-ends":
        assert {"crash", "escape", "out_of_bounds"} <= reasons
    else:
        assert "final_time" in reasons


def test_reset_info_and_spaces_follow_the_single_env():
    batched = BatchedOrbitTransferEnv("paper-leo", 3)
    single = OrbitTransferEnv("paper-leo")
    assert isinstance(batched, gym.vector.VectorEnv)
    assert batched.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert batched.single_observation_space == single.observation_space
    assert batched.single_action_space == single.action_space
    assert batched.observation_space.shape == (3, 12) and batched.action_space.shape == (3, 2)
    obs, info = batched.reset(seed=0)
    s_obs, s_info = single.reset(seed=0)
    np.testing.assert_array_equal(obs, np.tile(s_obs, (3, 1)))
    assert set(info) == set(s_info)
    np.testing.assert_array_equal(info["state"], np.tile(s_info["state"], (3, 1)))


def test_gymnasium_vector_wrappers_accept_it():
    env = gym.wrappers.vector.RecordEpisodeStatistics(BatchedOrbitTransferEnv("paper-geo", 2, control_step=5.0))
    env.reset(seed=0)
    for _ in range(40):
        _, rewards, terminated, _, info = env.step(np.ones((2, 2)))
    assert terminated.all() and info["_episode"].all() and info["episode"]["l"].tolist() == [40, 40]


def test_family_draws_are_seeded_per_copy():
    num_envs = 3
    batched = BatchedOrbitTransferEnv("random-leo", num_envs)
    batched.reset(seed=11)
    singles = [OrbitTransferEnv("random-leo") for _ in range(num_envs)]
    for i, env in enumerate(singles):
        env.reset(seed=11 + i)
        assert batched.scenarios[i] == env.scenario
    assert len({s.initial_state for s in batched.scenarios}) == num_envs  # each copy its own draw
    # After a finished episode each copy draws its next scenario from its own stream.
    first = list(batched.scenarios)
    finished = np.zeros(num_envs, dtype=bool)
    while not finished.all():
        _, _, terminated, _, _ = batched.step(np.zeros((num_envs, 2)))
        for i in np.flatnonzero(terminated & ~finished):
            singles[i].reset()
            assert batched.scenarios[i] == singles[i].scenario != first[i]
        finished |= terminated
    # The same seed draws the same scenarios again; another seed others.
    batched.reset(seed=11)
    assert batched.scenarios == first
    batched.reset(seed=12)
    assert batched.scenarios[0] != first[0]
    # A list of seeds seeds the copies one by one.
    batched.reset(seed=[11, 12, 13])
    assert batched.scenarios == first


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scenario_id, control_step, times", [
    ("paper-leo", 10.0, [0.0, 333.3, 2700.0]), ("random-leo", None, [5.0, 1000.0, 0.0]), ("paper-geo", 1.5, [199.0, 0.5, 60.0])])
def test_initial_time_enters_each_copy_as_the_single_env_does(scenario_id, control_step, times, backend):
    n = len(times)
    batched = BatchedOrbitTransferEnv(scenario_id, n, control_step=control_step, backend=backend)
    obs, info = batched.reset(seed=4, options={"initial_time": np.array(times)})
    singles = [OrbitTransferEnv(scenario_id, control_step=control_step) for _ in range(n)]
    single_obs = [env.reset(seed=4 + i, options={"initial_time": times[i]})[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array(single_obs))
    np.testing.assert_array_equal(info["t"], times)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(300):  # past the first ends: the automatic resets start at t = 0
        actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        obs, rewards, terminated, _, info = batched.step(actions)
        for i, env in enumerate(singles):
            s_obs, s_reward, s_terminated, _, _ = env.step(actions[i])
            if s_terminated:
                ended += 1
                s_obs = env.reset()[0]
            np.testing.assert_array_equal(obs[i], s_obs)
            assert rewards[i] == s_reward and terminated[i] == s_terminated
    assert ended >= 1
    with pytest.raises(ValueError, match=r"options\['initial_time'\]\[1\] must be in \[0.0, "):
        batched.reset(options={"initial_time": np.array([0.0, 1e9, 0.0])})
    with pytest.raises(ValueError, match="initial_time must be one number or have shape"):
        batched.reset(options={"initial_time": np.zeros(n + 1)})


def test_episode_starts_decide_where_every_episode_begins():
    def half_way_on_even_draws(scenario, rng):
        return (0.5 * scenario.t_f, None) if rng.random() < 0.5 else None

    def run():
        batched = BatchedOrbitTransferEnv("random-leo", 4, episode_starts=half_way_on_even_draws)
        obs, info = batched.reset(seed=7)
        starts = [info["t"].copy()]
        for _ in range(600):
            obs, _, terminated, _, info = batched.step(np.full((4, 2), 0.1))
            if terminated.any():  # the observations of the reset copies begin their next episodes
                decoded = orbit_env.decode_observation(obs[terminated], batched.observation_scale)
                starts.append(decoded.t)
        return batched, np.concatenate(starts)

    batched, starts = run()
    assert np.any(starts == 0.0) and np.any(starts > 100.0)  # both kinds of start occurred
    assert np.array_equal(starts, run()[1])  # seeded: the same starts again
    # Explicit start options take precedence over the sampler.
    _, info = batched.reset(options={"initial_time": 10.0})
    np.testing.assert_array_equal(info["t"], 10.0)

    late = BatchedOrbitTransferEnv("paper-leo", 2, episode_starts=lambda scenario, rng: (scenario.t_f + 1.0, None))
    with pytest.raises(ValueError, match="episode_starts' start time must be in"):
        late.reset(seed=0)
    with pytest.raises(ValueError, match="episode_starts must be callable"):
        BatchedOrbitTransferEnv("paper-leo", 2, episode_starts=3.0)


def test_reset_mask_resets_only_those_copies():
    batched = BatchedOrbitTransferEnv("paper-geo", 3, control_step=1.0)
    batched.reset(seed=0)
    for _ in range(5):
        batched.step(np.ones((3, 2)))
    obs, info = batched.reset(options={"reset_mask": np.array([True, False, True])})
    assert info["t"].tolist() == [0.0, 5.0, 0.0]
    assert info["delta_v"][0] == 0.0 < info["delta_v"][1]


@pytest.mark.parametrize(
    "actions",
    [np.full((2, 2), np.nan), np.array([[0.0, 0.0], [np.inf, 0.0]]), np.zeros((2, 3)), np.zeros((3, 2)),
     np.zeros(2), 0.5, [[[0.1, 0.2]] * 2]],
    ids=["nan", "inf", "shape2x3", "shape3x2", "shape2", "scalar", "nested"],
)
@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_actions_raise(actions, backend):
    batched = BatchedOrbitTransferEnv("paper-leo", 2, backend=backend)
    batched.reset(seed=0)
    with pytest.raises(ValueError):
        batched.step(actions)


def test_bad_arguments_raise():
    with pytest.raises(RuntimeError, match="reset"):
        BatchedOrbitTransferEnv("paper-leo", 2).step(np.zeros((2, 2)))
    for num_envs in (0, -1, 2.5):
        with pytest.raises(ValueError, match="num_envs"):
            BatchedOrbitTransferEnv("paper-leo", num_envs)
    with pytest.raises(ValueError, match="unknown scenario"):
        BatchedOrbitTransferEnv("nowhere", 2)
    with pytest.raises(ValueError, match="backend"):
        BatchedOrbitTransferEnv("paper-leo", 2, backend="fortran")
    batched = BatchedOrbitTransferEnv("paper-leo", 2)
    with pytest.raises(ValueError, match="reset options"):
        batched.reset(options={"initial_sate": (7000.0, 0.0, 0.0, 1e-3)})
    with pytest.raises(ValueError, match="first reset"):
        batched.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match="reset_mask"):
        batched.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="Earth's surface"):
        batched.reset(options={"initial_state": (6000.0, 0.0, 0.0, 1e-3)})
    with pytest.raises(ValueError, match="initial_state"):
        batched.reset(options={"initial_state": np.full((3, 4), 7000.0)})


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scenario_id", ["paper-leo", "paper-geo", "random-leo"])
def test_thrust_bound_never_exceeded_and_observations_stay_in_the_box(scenario_id, backend):
    num_envs = 5
    batched = BatchedOrbitTransferEnv(scenario_id, num_envs, backend=backend)
    batched.reset(seed=1)
    limit = batched.base_scenario.thrust_limit
    rng = np.random.default_rng(1)
    huge = np.array([(1e30, 1e30), (-1e300, 5.0), (1e308, -1e308), (0.0, -7.0), (5e-324, 0.0)])
    for k in range(300):
        actions = huge if k % 5 == 0 else rng.uniform(-1.0, 1.0, (num_envs, 2)) * rng.choice([1, 10, 1e6], (num_envs, 1))
        obs, _, _, _, info = batched.step(actions)
        assert np.all(np.hypot(info["thrust"][:, 0], info["thrust"][:, 1]) <= limit * (1.0 + 1e-12))
        assert batched.observation_space.contains(obs)


def test_thrust_magnitude_and_limit_give_the_scalar_codes_bits_on_arrays():
    """One formula: the array forms equal orbit_env.dynamics' scalar code bit for bit, huge and
    tiny requests included; checked against CPython's math.hypot (a second method) to 1 ulp."""
    from orbit_env import dynamics

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-2, 2, 20000), rng.uniform(-1e-3, 1e-3, 5000), np.exp(rng.uniform(-700, 700, 5000)),
                        [0.0, -0.0, 3.0, 1e308, 1.7e308, 2.2250738585072014e-308, 5e-324]])
    y = np.concatenate([rng.uniform(-2, 2, 20000), rng.uniform(-1e-3, 1e-3, 5000), -np.exp(rng.uniform(-700, 700, 5000)),
                        [0.0, 1.0, 4.0, -1e308, 1.7e308, 0.0, 0.0]])
    pairs = list(zip(x.tolist(), y.tolist()))
    with np.errstate(over="ignore"):
        magnitude = thrust_magnitude(x, y)
    np.testing.assert_array_equal(magnitude, [dynamics.thrust_magnitude(a, b) for a, b in pairs])
    reference = np.array([math.hypot(a, b) for a, b in pairs])
    in_range = (reference > 1e-150) & (reference < 1e150)  # where the squares neither underflow nor overflow
    assert in_range.sum() > 25000
    np.testing.assert_allclose(magnitude[in_range], reference[in_range], rtol=2.3e-16, atol=0)
    assert magnitude[-5] == 5.0  # (3, 4)

    a_r, a_theta = limit_thrust(x, y, 1.0)
    scalar = np.array([dynamics.limit_thrust(a, b, 1.0) for a, b in pairs])
    np.testing.assert_array_equal(a_r, scalar[:, 0])
    np.testing.assert_array_equal(a_theta, scalar[:, 1])
    assert np.all(np.hypot(a_r, a_theta) <= 1.0 + 1e-15)
    # Every request beyond the bound, however large, becomes a unit vector in its own direction.
    beyond = reference > 1.0
    np.testing.assert_allclose(np.hypot(a_r, a_theta)[beyond], 1.0, rtol=1e-15)
    np.testing.assert_allclose(np.arctan2(a_theta, a_r)[beyond], np.arctan2(y, x)[beyond], rtol=0, atol=1e-15)


def test_step_end_times_equal_the_scenario_grid():
    scenarios = [s for s in SCENARIOS.values() if hasattr(s, "step_end_times")]
    scenarios += [SCENARIOS["paper-geo"].replace(overrun=25.05, control_step=1.5),
                  SCENARIOS["paper-leo"].replace(control_step=7.3), SCENARIOS["paper-leo"].replace(control_step=13.0)]
    rng = np.random.default_rng(0)
    scenarios += [SCENARIOS["random-leo"].sample(rng) for _ in range(5)]
    for scenario in scenarios:
        expected = scenario.step_end_times()
        n_before, n_after = step_counts(scenario.control_step, scenario.t_f, scenario.t_end)
        assert n_before + n_after == len(expected)
        times = step_end_times(np.arange(len(expected)), scenario.control_step, scenario.t_f, scenario.t_end, n_before, n_after)
        assert times.tolist() == expected, scenario.name


@pytest.mark.skipif(not numba_available(), reason="numba not installed")
def test_numba_and_numpy_backends_agree_exactly_at_larger_n():
    results = {}
    for backend in ("numpy", "numba"):
        batched = BatchedOrbitTransferEnv("random-leo", 64, backend=backend)
        batched.reset(seed=5)
        rng = np.random.default_rng(5)
        trace = [batched.step(rng.uniform(-1.5, 1.5, (64, 2)))[:3] for _ in range(60)]
        results[backend] = trace
    for a, b in zip(results["numpy"], results["numba"]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_without_numba_the_numpy_fallback_runs():
    # A fresh interpreter where "import numba" fails: the package must import and step.
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from orbit_env.vector import BatchedOrbitTransferEnv, numba_available\n"
        "assert not numba_available()\n"
        "env = BatchedOrbitTransferEnv('paper-geo', 3)\n"
        "assert env.backend == 'numpy', env.backend\n"
        "env.reset(seed=0)\n"
        "obs = env.step(np.ones((3, 2)))[0]\n"
        "assert obs.shape == (3, 12)\n"
        "try:\n"
        "    BatchedOrbitTransferEnv('paper-geo', 3, backend='numba')\n"
        "except ValueError as error:\n"
        "    assert 'numba' in str(error)\n"
        "else:\n"
        "    raise AssertionError('backend=numba without numba must raise')\n"
        "print('fallback ok')\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0 and "fallback ok" in result.stdout, result.stdout + result.stderr


def test_end_reasons_are_the_single_env_names():
    assert set(END_REASONS) - {""} == {"final_time", "crash", "escape", "out_of_bounds"}


# --------------------------------------------------------------------------------------------
# The SB3 adapter
# --------------------------------------------------------------------------------------------


def test_sb3_adapter_matches_a_dummy_vec_env_of_single_envs():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.vec_env import OrbitVecEnv

    num_envs = 3
    ours = OrbitVecEnv("paper-geo", num_envs, control_step=2.0)
    reference = DummyVecEnv([lambda: OrbitTransferEnv("paper-geo", control_step=2.0) for _ in range(num_envs)])
    assert ours.observation_space == reference.observation_space
    assert ours.action_space == reference.action_space
    ours.seed(4)
    reference.seed(4)
    np.testing.assert_array_equal(ours.reset(), reference.reset())
    rng = np.random.default_rng(4)
    finished = 0
    for _ in range(230):
        actions = rng.uniform(-1.0, 1.0, (num_envs, 2)).astype(np.float32)
        obs, rewards, dones, infos = ours.step(actions)
        r_obs, r_rewards, r_dones, r_infos = reference.step(actions)
        np.testing.assert_array_equal(obs, r_obs)
        np.testing.assert_allclose(rewards, r_rewards, rtol=1e-6)
        np.testing.assert_array_equal(dones, r_dones)
        assert rewards.dtype == np.float32 and dones.dtype == bool
        assert isinstance(infos, list) and len(infos) == num_envs
        for i in np.flatnonzero(dones):
            finished += 1
            np.testing.assert_array_equal(infos[i]["terminal_observation"], r_infos[i]["terminal_observation"])
            for key in ("end_reason", "success", "TimeLimit.truncated"):
                assert infos[i][key] == r_infos[i][key], key
            assert infos[i]["is_success"] == r_infos[i]["success"]
            assert infos[i]["terminal_error"] == pytest.approx(r_infos[i]["terminal_error"], rel=RTOL)
            assert infos[i]["delta_v"] == pytest.approx(r_infos[i]["delta_v"], rel=RTOL)
    assert finished == 2 * num_envs  # 100 steps an episode


def test_sb3_adapter_protocol_and_wrappers():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

    from agents.vec_env import OrbitVecEnv

    env = OrbitVecEnv("random-leo", 4, full_info=True)
    assert isinstance(env, VecEnv) and env.num_envs == 4
    env.seed(0)
    obs = env.reset()
    assert obs.shape == (4, 12) and obs.dtype == np.float32
    assert len(env.reset_infos) == 4 and "state" in env.reset_infos[0]
    assert env.get_attr("scenario") == env.env.scenarios
    assert env.get_attr("terminal_weight", indices=[1, 2]) == [0.1, 0.1]
    assert env.env_is_wrapped(Monitor) == [False] * 4
    assert env.env_method("close_extras") == [None] * 4
    env.set_attr("terminal_weight", 0.2)
    assert env.env.terminal_weight == 0.2
    with pytest.raises(ValueError):
        env.set_attr("terminal_weight", 0.3, indices=[0])
    _, _, _, infos = env.step(np.zeros((4, 2), dtype=np.float32))
    assert all("delta_v" in info for info in infos)
    # Options given through SB3 reach the batched reset.
    env.set_options({"initial_state": (7000.0, 0.0, 0.0, 1.07e-3)})
    env.reset()
    assert all(s.initial_state == (7000.0, 0.0, 0.0, 1.07e-3) for s in env.env.scenarios)
    wrapped = VecNormalize(VecMonitor(OrbitVecEnv("paper-geo", 2, control_step=5.0)))
    wrapped.reset()
    episodes = []
    for _ in range(45):
        _, _, dones, infos = wrapped.step(np.ones((2, 2), dtype=np.float32))
        episodes += [info["episode"] for info, done in zip(infos, dones) if done]
    assert len(episodes) == 2 and episodes[0]["l"] == 40
    wrapped.close()


def test_ppo_learns_two_iterations_on_the_adapter():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from agents.vec_env import OrbitVecEnv

    env = OrbitVecEnv("paper-geo", 4, control_step=2.0)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, policy_kwargs={"net_arch": [64, 64]},
                device="cpu", seed=0)
    model.learn(total_timesteps=2 * 8 * 4)
    assert model.num_timesteps == 64
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (4, 2)


def test_sb3_adapter_keeps_the_float64_rewards_of_each_step():
    # agents.batched_wrappers adds the shaping to these, at the precision a DummyVecEnv adds it.
    pytest.importorskip("stable_baselines3")
    from agents.vec_env import OrbitVecEnv

    env = OrbitVecEnv("paper-geo", 2, control_step=2.0)
    env.reset()
    _, rewards, _, _ = env.step(np.ones((2, 2), dtype=np.float32))
    assert env.last_rewards.dtype == np.float64
    np.testing.assert_array_equal(env.last_rewards.astype(np.float32), rewards)
    assert np.all(env.last_rewards < 0.0)  # full thrust spends fuel


@pytest.mark.parametrize("env_id", sorted(ENV_IDS.values()))
def test_make_vec_builds_the_batched_env_that_steps_as_the_sync_one(env_id):
    """Every registered id has a vector entry point (Gymnasium's ``make_vec``): the batched env,
    seeded and stepped like SyncVectorEnv of the single env (copy i seeded with seed + i)."""
    batched = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    sync = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync")
    assert isinstance(batched, BatchedOrbitTransferEnv)
    assert batched.single_observation_space == sync.single_observation_space
    obs_b, _ = batched.reset(seed=5)
    obs_s, _ = sync.reset(seed=5)
    assert np.array_equal(obs_b, obs_s)
    actions = np.array([[0.3, 0.9], [-1.0, 0.2], [0.0, 0.0]], dtype=np.float32)
    step_b, step_s = batched.step(actions), sync.step(actions)
    assert np.array_equal(step_b[0], step_s[0]) and np.allclose(step_b[1], step_s[1], rtol=0, atol=1e-12)
    batched.close()
    sync.close()


# --------------------------------------------------------------------------------------------
# Next-step autoreset (Gymnasium's default): gym.make_vec's env, equal to SyncVectorEnv across
# episode ends, and Gymnasium's vector wrappers on it
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("env_id", "kwargs"), [
    ("orbit_env/PaperGEO-v0", {"control_step": 20.0}),  # 10 steps an episode: several ends per copy
    ("orbit_env/RandomLEO-v0", {"control_step": 300.0}),  # a new member drawn at every reset
    ("orbit_env/PaperGEO-v0", {"control_step": 20.0, "perturbations": "realistic"}),
])
def test_next_step_autoreset_equals_sync_vector_env_across_episode_ends(env_id, kwargs):
    batched = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync", **kwargs)
    assert batched.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert sync.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs_b, _ = batched.reset(seed=11)
    obs_s, _ = sync.reset(seed=11)
    np.testing.assert_array_equal(obs_b, obs_s)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(40):
        actions = rng.uniform(-1.0, 1.0, size=(3, 2)).astype(np.float32)
        obs_b, reward_b, terminated_b, truncated_b, info_b = batched.step(actions)
        obs_s, reward_s, terminated_s, truncated_s, _ = sync.step(actions)
        np.testing.assert_allclose(obs_b, obs_s, rtol=0, atol=1e-6)
        np.testing.assert_allclose(reward_b, reward_s, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(terminated_b, terminated_s)
        np.testing.assert_array_equal(truncated_b, truncated_s)
        ends += int(terminated_b.sum())
    assert ends >= 6  # the episodes ended, and the resets after them were compared too
    batched.close()
    sync.close()


def test_gymnasiums_vector_wrappers_take_the_next_step_env():
    from gymnasium.wrappers.vector import (NormalizeObservation, NormalizeReward, RecordEpisodeStatistics,
                                           RescaleObservation, TransformObservation)

    env = gym.make_vec("orbit_env/PaperGEO-v0", num_envs=2, vectorization_mode="vector_entry_point", control_step=20.0)
    env = RecordEpisodeStatistics(NormalizeReward(NormalizeObservation(
        TransformObservation(env, lambda o: 2.0 * o, env.observation_space))))
    env.reset(seed=0)
    recorded = []
    for _ in range(25):
        _, _, terminated, _, info = env.step(np.zeros((2, 2), dtype=np.float32))
        if terminated.any():
            recorded.append(info["episode"]["l"][terminated])
    assert len(recorded) >= 2 and all(np.all(lengths == 10) for lengths in recorded)  # 200 s / 20 s
    rescaled = RescaleObservation(gym.make_vec("orbit_env/PaperLEO-v0", num_envs=2, control_step=60.0), -1.0, 1.0)
    observations, _ = rescaled.reset(seed=0)
    assert observations.shape == (2, 12) and np.all(np.abs(observations) <= 1.0)


def test_the_same_step_mode_stays_the_constructors_default_and_a_bad_mode_is_refused():
    assert BatchedOrbitTransferEnv("paper-geo", 2).metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert BatchedOrbitTransferEnv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP  # the class's, untouched
    assert BatchedOrbitTransferEnv("paper-geo", 2, autoreset_mode="next_step").autoreset_mode is AutoresetMode.NEXT_STEP
    for bad in ("disabled", AutoresetMode.DISABLED, 1, None):
        with pytest.raises(OrbitEnvInputError, match="autoreset_mode"):
            BatchedOrbitTransferEnv("paper-geo", 2, autoreset_mode=bad)
