"""OrbitVecEnv as SB3 expects a VecEnv: Monitor's episode entries, rgb_array frames; agents.load."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from agents.vec_env import OrbitVecEnv  # noqa: E402
from orbit_env import OrbitTransferEnv  # noqa: E402

N = 3


def _single(render_mode=None):
    return lambda: Monitor(OrbitTransferEnv("paper-geo", control_step=5.0, render_mode=render_mode))


def test_episode_entries_are_what_sb3s_monitor_writes():
    ours = OrbitVecEnv("paper-geo", N, control_step=5.0)
    reference = DummyVecEnv([_single() for _ in range(N)])
    ours.seed(2)
    reference.seed(2)
    ours.reset()
    reference.reset()
    rng = np.random.default_rng(2)
    seen = 0
    for step in range(85):  # 40 steps an episode: two episodes each, and part of a third
        actions = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
        _, _, dones, infos = ours.step(actions)
        _, _, r_dones, r_infos = reference.step(actions)
        np.testing.assert_array_equal(dones, r_dones)
        for i in range(N):
            assert ("episode" in infos[i]) == bool(dones[i]) == ("episode" in r_infos[i])
            if dones[i]:
                seen += 1
                episode, expected = infos[i]["episode"], r_infos[i]["episode"]
                assert set(episode) == {"r", "l", "t"} and episode["l"] == expected["l"] == 40
                assert episode["r"] == pytest.approx(expected["r"], rel=1e-6, abs=1e-6)
                assert 0.0 <= episode["t"] <= expected["t"] + 60.0
    assert seen == 2 * N
    # A reset starts the counts again.
    ours.reset()
    for _ in range(40):
        _, _, dones, infos = ours.step(np.zeros((N, 2), np.float32))
    assert all(info["episode"]["l"] == 40 for info in infos) and dones.all()


def test_ppo_logs_episode_returns_from_the_adapter_alone():
    from stable_baselines3 import PPO

    env = OrbitVecEnv("paper-geo", 4, control_step=5.0)
    model = PPO("MlpPolicy", env, n_steps=48, batch_size=64, n_epochs=1, device="cpu", seed=0)
    model.learn(total_timesteps=4 * 48)
    # Without "episode" in the infos SB3's buffer of episode statistics stays empty.
    assert len(model.ep_info_buffer) == 4 and all(info["l"] == 40 for info in model.ep_info_buffer)


def test_rgb_array_frames_are_the_single_environments():
    ours = OrbitVecEnv("paper-geo", 2, control_step=5.0, render_mode="rgb_array")
    reference = DummyVecEnv([_single("rgb_array") for _ in range(2)])
    assert ours.render_mode == reference.render_mode == "rgb_array"
    ours.seed(0)
    reference.seed(0)
    ours.reset()
    reference.reset()
    first, expected = ours.get_images(), reference.get_images()
    assert len(first) == 2 and first[0].shape == expected[0].shape and first[0].dtype == np.uint8
    np.testing.assert_array_equal(first[0], expected[0])
    actions = np.tile(np.array([[0.3, 1.0]], np.float32), (2, 1))
    for _ in range(12):
        ours.step(actions)
        reference.step(actions)
    frames, expected = ours.get_images(), reference.get_images()
    assert not np.array_equal(frames[0], first[0])  # the path and the thrust are drawn
    for frame, other in zip(frames, expected):
        np.testing.assert_array_equal(frame, other)
    assert ours.render().shape[2] == 3  # SB3 tiles the copies' frames
    assert OrbitVecEnv("paper-geo", 2).get_images() == [None, None]
    with pytest.raises(ValueError, match="render_mode must be one of"):
        OrbitVecEnv("paper-geo", 2, render_mode="human")


# -- agents.load --------------------------------------------------------------------------------


def test_agents_load_gives_plain_sb3_the_model_and_its_environment_stack():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecNormalize

    import agents
    from agents.ppo import shipped_policy
    from baselines.harness import run_episode
    from orbit_env import SCENARIOS

    model, env = agents.load("paper-geo")
    assert isinstance(env, VecNormalize) and not env.training and not env.norm_reward
    assert env.observation_space.shape == (16,) and model.observation_space == env.observation_space
    obs = env.reset()
    done, info = False, {}
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, dones, infos = env.step(action)
        done, info = bool(dones[0]), infos[0]
    # The same episode the evaluation harness flies with the shipped policy.
    flown = shipped_policy.scenario_for_protocol(SCENARIOS["paper-geo"], "strict")
    expected = run_episode(shipped_policy(flown), flown)
    assert info["success"] and expected.success
    assert info["delta_v"] == pytest.approx(expected.delta_v_km_s, rel=1e-9)
    mean, _ = evaluate_policy(model, env, n_eval_episodes=1, deterministic=True)
    assert np.isfinite(mean) and info["episode"]["r"] == pytest.approx(mean, rel=1e-6)
    same_model, _ = agents.load("orbit_env/PaperGEO-v0")
    assert same_model.num_timesteps == model.num_timesteps


def test_agents_load_refuses_what_it_cannot_load_or_was_not_trained_on(monkeypatch):
    import agents
    from agents.errors import ModelLoadError, ScenarioMismatchError
    from orbit_env import G0, SCENARIOS

    with pytest.raises(ModelLoadError, match="neither a run folder nor"):
        agents.load("nowhere")
    with pytest.raises(ModelLoadError, match="no shipped PPO model"):
        agents.load("random-leo")
    # The id now builds another scenario than the one the model learned: the shipped model's pin
    # catches it (its config.yml predates the recorded trained_on).
    monkeypatch.setitem(SCENARIOS, "paper-geo", SCENARIOS["paper-geo"].replace(thrust_limit=0.5 * G0))
    # (The shipped GEO model's config records what it was trained on: the message names the difference.)
    with pytest.raises(ScenarioMismatchError, match="trained on scenario 'paper-geo'.*differs in thrust_limit"):
        agents.load("paper-geo")


def test_agents_load_refuses_a_run_whose_environment_now_builds_another_scenario(tmp_path, monkeypatch):
    import agents
    from agents.errors import ScenarioMismatchError
    from agents.train import main
    from orbit_env import G0, SCENARIOS

    run = tmp_path / "run"
    assert main(["--env", "orbit_env/PaperGEO-v0", "--log-dir", str(run), "--timesteps", "64", "--n-envs", "2",
                 "--no-progress-bar", "--checkpoint-freq", "64",
                 "--hyperparams", "n_steps=32", "batch_size=64", "n_epochs=1"]) == 0
    model, env = agents.load(run, n_envs=2)
    assert env.num_envs == 2 and model.num_timesteps == 64
    monkeypatch.setitem(SCENARIOS, "paper-geo", SCENARIOS["paper-geo"].replace(thrust_limit=0.5 * G0))
    with pytest.raises(ScenarioMismatchError, match="differs in thrust_limit"):
        agents.load(run)


def test_make_vec_renders_each_copy_as_the_single_environment():
    """gym.make_vec(id, render_mode="rgb_array"): the core batched env draws one frame per copy."""
    ours = gym.make_vec("orbit_env/PaperGEO-v0", num_envs=2, render_mode="rgb_array", control_step=5.0)
    single = gym.make("orbit_env/PaperGEO-v0", render_mode="rgb_array", control_step=5.0)
    ours.reset(seed=0)
    single.reset(seed=0)
    action = np.array([0.3, 1.0], np.float32)
    for _ in range(7):
        ours.step(np.stack([action, action]))
        single.step(action)
    frames = ours.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    np.testing.assert_array_equal(frames[0], single.render())
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        gym.make_vec("orbit_env/PaperGEO-v0", num_envs=2, render_mode="human")
