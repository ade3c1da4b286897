"""A model folder is data, never code: planted pickles in a model archive, its tensors or its
normalization statistics run nothing through any loader (the marker file must not appear)."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.errors import ModelLoadError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_GEO = ROOT / "agents" / "models" / "orbit_env__PaperGEO-v0"


class _Payload:
    """Unpickling this opens (creates) the marker file: what a planted payload would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _poisoned_archive(source: Path, target: Path, marker: Path) -> None:
    """``source`` with every ``:serialized:`` entry of its data replaced by the payload (as SB3
    would unpickle them with ``PPO.load``)."""
    payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    for value in data.values():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = payload
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)


@pytest.fixture()
def marker(tmp_path):
    path = tmp_path / "PAYLOAD_RAN"
    yield path
    assert not path.exists(), "a planted payload ran"


@pytest.fixture()
def poisoned_data(tmp_path, marker):
    """A copy of the shipped paper-geo model whose archive's serialized entries are payloads."""
    folder = tmp_path / "handed-over"
    shutil.copytree(SHIPPED_GEO, folder)
    _poisoned_archive(SHIPPED_GEO / "model.zip", folder / "model.zip", marker)
    return folder


def test_sb3s_own_load_would_run_the_payload(poisoned_data, marker):
    """The case is real: stable-baselines3's PPO.load unpickles the entries (so the marker appears)."""
    from stable_baselines3 import PPO

    with pytest.raises(Exception):
        PPO.load(poisoned_data / "model.zip", device="cpu")
    assert marker.exists()
    marker.unlink()


def test_the_policy_loads_and_flies_without_running_the_payload(poisoned_data, marker):
    from agents.ppo import PPOPolicy
    from baselines.harness import run_episode

    policy = PPOPolicy.from_path(poisoned_data, "paper-geo")
    result = run_episode(policy, policy.scenario)
    assert result.success  # the shipped model's tensors, in a network rebuilt from its config


def test_agents_load_does_not_run_the_payload(poisoned_data, marker):
    import agents

    model, env = agents.load(poisoned_data)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (1, 2)


def test_evaluate_model_does_not_run_the_payload(poisoned_data, marker, capsys):
    from baselines.evaluate import main as evaluate_main

    # One method beside the model: the loading is what is tested, not the methods' flights.
    assert evaluate_main(["--scenario", "paper-geo", "--method", "impulsive", "--model", str(poisoned_data)]) == 0
    assert "model:" in capsys.readouterr().out


def test_a_trained_agent_start_does_not_run_the_payload(poisoned_data, marker, tmp_path):
    from agents.train import main

    assert main(["--env", "orbit_env/PaperGEO-v0", "--log-dir", str(tmp_path / "run"), "--timesteps", "64",
                 "--no-progress-bar", "--trained-agent", str(poisoned_data), "--n-envs", "1", "--checkpoint-freq",
                 "64", "--hyperparams", "n_steps=64", "batch_size=64", "n_epochs=1"]) == 0


def test_pickled_statistics_are_refused_with_the_conversion_command(tmp_path, marker):
    from agents.ppo import PPOPolicy

    folder = tmp_path / "old-run"
    shutil.copytree(SHIPPED_GEO, folder)
    (folder / "vecnormalize.npz").unlink()
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ModelLoadError, match=r"as a pickle.*python -m agents\.archive convert"):
        PPOPolicy.from_path(folder, "paper-geo")
    import agents

    with pytest.raises(ModelLoadError, match="python -m agents.archive convert"):
        agents.load(folder)


def test_planted_tensors_are_refused(tmp_path, marker):
    import torch

    from agents.archive import read_model

    folder = tmp_path / "tensors"
    folder.mkdir()
    with zipfile.ZipFile(SHIPPED_GEO / "model.zip") as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    planted = folder / "policy.pth"
    torch.save({"weight": _Payload(marker)}, planted)
    entries["policy.pth"] = planted.read_bytes()
    with zipfile.ZipFile(folder / "model.zip", "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    with pytest.raises(ModelLoadError, match="something other than tensors"):
        read_model(folder / "model.zip", {"net_arch": [64, 64]})


def test_converting_a_trusted_folder_gives_the_same_statistics(tmp_path):
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.archive import main, read_statistics

    trusted = VecNormalize.__new__(VecNormalize)
    rms = RunningMeanStd(shape=(3,))
    rms.mean, rms.var, rms.count = np.array([1.0, 2.0, 3.0]), np.array([0.5, 1.5, 2.5]), 42.0
    trusted.__dict__.update(obs_rms=rms, ret_rms=RunningMeanStd(shape=()), clip_obs=10.0, clip_reward=10.0,
                            gamma=1.0, epsilon=1e-8, norm_obs=True, norm_reward=False, venv=None,
                            class_attributes={}, returns=np.zeros(1), observation_space=None)
    (tmp_path / "checkpoints").mkdir()
    with open(tmp_path / "checkpoints" / "step_5_vecnormalize.pkl", "wb") as fh:
        pickle.dump(trusted, fh)
    assert main(["convert", str(tmp_path)]) == 0
    converted = read_statistics(tmp_path / "checkpoints" / "step_5_vecnormalize.npz")
    assert np.array_equal(converted.obs_rms.mean, rms.mean) and np.array_equal(converted.obs_rms.var, rms.var)
    assert converted.obs_rms.count == 42.0 and converted.norm_obs and not converted.norm_reward
    obs = np.array([[2.0, 2.0, 2.0]], dtype=np.float32)
    assert np.array_equal(converted.normalize_obs(obs), np.clip((obs - rms.mean) / np.sqrt(rms.var + 1e-8), -10, 10)
                          .astype(np.float32))


@pytest.mark.parametrize("content", [b"", b"not an npz", None])
def test_malformed_statistics_are_a_clear_error(tmp_path, content):
    from agents.archive import read_statistics

    path = tmp_path / "vecnormalize.npz"
    if content is None:
        np.savez(path, obs_mean=np.array([np.nan]))
    else:
        path.write_bytes(content)
    with pytest.raises(ModelLoadError, match="normalization statistics"):
        read_statistics(path)


def test_converting_something_else_is_a_clear_error(tmp_path):
    from agents.archive import convert_folder

    (tmp_path / "vecnormalize.pkl").write_bytes(pickle.dumps({"not": "statistics"}))
    with pytest.raises(ModelLoadError, match="holds a dict, not SB3's VecNormalize"):
        convert_folder(tmp_path)
    (tmp_path / "vecnormalize.pkl").write_bytes(b"garbage")
    with pytest.raises(ModelLoadError, match="cannot convert"):
        convert_folder(tmp_path)
