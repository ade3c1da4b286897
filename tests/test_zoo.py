"""rl-baselines3-zoo trains on the shipped recipes from agents/hyperparams/zoo/ppo.yml."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from agents.config import DEFAULT_HYPERPARAMS, load_config
from agents.zoo import ZOO_FILE, env_kwargs_argument, zoo_command, zoo_entry

ROOT = Path(__file__).resolve().parents[1]


def test_the_zoo_file_is_written_from_ppo_yml_and_current():
    result = subprocess.run([sys.executable, "-m", "agents.zoo", "--check"], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    zoo = yaml.safe_load(ZOO_FILE.read_text())
    assert set(zoo) == set(yaml.safe_load(DEFAULT_HYPERPARAMS.read_text()))
    leo = load_config("orbit_env/PaperLEO-v0")
    entry = zoo["orbit_env/PaperLEO-v0"]
    assert entry == zoo_entry(leo)
    # The strings the zoo evaluates hold the recipe's values.
    assert eval(entry["policy_kwargs"], {"dict": dict}) == {"net_arch": leo["net_arch"], "log_std_init": leo["log_std_init"]}
    assert eval(entry["normalize"], {}) == {"norm_obs": True, "norm_reward": False}
    assert entry["learning_rate"] == f"lin_{leo['learning_rate']!r}"
    assert env_kwargs_argument(leo) == ["control_step:30.0", "terminal_weight:0.1"]


def test_the_zoo_trains_the_geo_recipe(tmp_path):
    config = load_config("orbit_env/PaperGEO-v0")
    command = zoo_command("orbit_env/PaperGEO-v0", config) + [
        "-n", "512", "--hyperparams", "n_envs:2", "n_steps:256", "batch_size:256", "n_epochs:1",
        "-f", str(tmp_path), "--eval-freq", "-1", "--seed", "0", "--device", "cpu", "--verbose", "0"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    run = tmp_path / "ppo" / "orbit_env-PaperGEO-v0_1"
    assert (run / "orbit_env-PaperGEO-v0" / "vecnormalize.pkl").is_file()
    from stable_baselines3 import PPO

    model = PPO.load(run / "orbit_env-PaperGEO-v0.zip", device="cpu")  # the zoo's own files, made here
    assert model.observation_space.shape == (16,)  # the 12 entries + the 4 error features of the recipe
    assert model.num_timesteps == 512
