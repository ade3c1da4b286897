"""BatchedVecNormalize: SB3's VecNormalize bit for bit, faster, saved as a plain VecNormalize."""


import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("numba")

from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402
from stable_baselines3.common.vec_env.base_vec_env import VecEnv  # noqa: E402

import agents.normalization as normalization  # noqa: E402
from agents.normalization import BatchedVecNormalize, compiled_normalization  # noqa: E402
from orbit_env.array_forms import njit_chain  # noqa: E402


class RandomSteps(VecEnv):
    """Observations of very different scales, float32 rewards, a few episodes ending each step."""

    def __init__(self, n: int, d: int, seed: int = 1):
        super().__init__(n, gym.spaces.Box(-np.inf, np.inf, (d,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32))
        self.rng = np.random.default_rng(seed)

    def _obs(self):
        n, d = self.num_envs, self.observation_space.shape[0]
        return (self.rng.normal(size=(n, d)) * np.geomspace(1e-3, 1e3, d) + 5.0).astype(np.float32)

    def reset(self):
        return self._obs()

    def step_async(self, actions):
        pass

    def step_wait(self):
        obs = self._obs()
        dones = self.rng.uniform(size=self.num_envs) < 0.05
        infos = [{"terminal_observation": 2.0 * obs[i]} if dones[i] else {} for i in range(self.num_envs)]
        return obs, self.rng.normal(size=self.num_envs).astype(np.float32), dones, infos

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [None] * self.num_envs

    def set_attr(self, attr_name, value, indices=None):
        pass

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def test_numpys_pairwise_summation_is_reproduced_exactly():
    pairwise = njit_chain(vars(normalization), ("_block_sum", "_first_half", "_pairwise_sum"), cache=False)["_pairwise_sum"]
    rng = np.random.default_rng(0)
    for n in [*range(1, 260), 511, 1000, 4097]:
        values = rng.normal(size=n) * 10.0 ** rng.uniform(-4, 4, n)
        assert pairwise(values, 0, n) == np.add.reduce(values), n


@pytest.mark.parametrize("n, d, norm_reward", [(256, 20, False), (100, 16, True), (8, 3, False), (1, 4, True)])
def test_the_training_step_equals_vecnormalize_bit_for_bit(n, d, norm_reward):
    plain = VecNormalize(RandomSteps(n, d), norm_reward=norm_reward, gamma=0.99)
    fast = BatchedVecNormalize(RandomSteps(n, d), norm_reward=norm_reward, gamma=0.99)
    assert np.array_equal(plain.reset(), fast.reset())
    for _ in range(60):
        obs_a, rew_a, done_a, info_a = plain.step(np.zeros((n, 2)))
        obs_b, rew_b, done_b, info_b = fast.step(np.zeros((n, 2)))
        assert obs_b.dtype == np.float32 and rew_b.dtype == rew_a.dtype
        assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b) and np.array_equal(done_a, done_b)
        for i in np.flatnonzero(done_a):
            assert np.array_equal(info_a[i]["terminal_observation"], info_b[i]["terminal_observation"])
    for name in ("obs_rms", "ret_rms"):
        a, b = getattr(plain, name), getattr(fast, name)
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.var, b.var) and a.count == b.count
    assert np.array_equal(plain.returns, fast.returns)


def test_evaluation_mode_is_vecnormalizes_own_step():
    fast = BatchedVecNormalize(RandomSteps(16, 5))
    fast.reset()
    fast.step(np.zeros((16, 2)))
    fast.training = False
    count = fast.obs_rms.count
    fast.step(np.zeros((16, 2)))
    assert fast.obs_rms.count == count


def test_it_saves_as_plain_arrays_and_resumes_compiled(tmp_path):
    from agents.archive import read_statistics, save_statistics

    fast = BatchedVecNormalize(RandomSteps(32, 6), norm_reward=True, gamma=0.97)
    fast.reset()
    for _ in range(5):
        fast.step(np.zeros((32, 2)))
    path = tmp_path / "vecnormalize.npz"
    save_statistics(fast, path)
    with np.load(path, allow_pickle=False) as data:  # plain arrays: nothing there needs unpickling
        assert all(data[name].dtype != object for name in data.files)
    loaded = read_statistics(path, RandomSteps(32, 6))
    assert type(loaded) is VecNormalize and not loaded.training
    for mine, theirs in ((loaded.obs_rms, fast.obs_rms), (loaded.ret_rms, fast.ret_rms)):
        assert np.array_equal(mine.mean, theirs.mean) and np.array_equal(mine.var, theirs.var) and mine.count == theirs.count
    assert (loaded.gamma, loaded.norm_reward, loaded.clip_obs, loaded.epsilon) == (0.97, True, fast.clip_obs, fast.epsilon)
    loaded.training = True
    resumed = compiled_normalization(loaded)
    assert isinstance(resumed, BatchedVecNormalize) and resumed.venv is loaded.venv
    resumed.step(np.zeros((32, 2)))
    assert resumed.obs_rms.count == fast.obs_rms.count + 32
