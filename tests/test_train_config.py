"""Every bad config value is a clear error naming the key, the value and what is allowed.

In Python a ConfigError / ModelLoadError (both ValueError); on the command line exit status 2.
"""

import math
import shutil
import zipfile

import pytest

pytest.importorskip("stable_baselines3")

from agents.config import ConfigError, apply_overrides, load_config, read_run_config  # noqa: E402
from agents.errors import ModelLoadError  # noqa: E402
from agents.ppo import MODELS_DIR, PPOPolicy  # noqa: E402
from agents.archive import learning_rate  # noqa: E402
from agents.train import main  # noqa: E402

GEO_ID = "orbit_env/PaperGEO-v0"
SHIPPED_GEO = MODELS_DIR / "orbit_env__PaperGEO-v0"

#: (override, what the message must say): each names the key, the value and what is allowed.
BAD_OVERRIDES = [
    ("checkpoint_freq=0", "checkpoint_freq must be an integer in [1, 10000000000], got 0"),
    ("checkpoint_freq=-5", "checkpoint_freq must be an integer in [1, 10000000000], got -5"),
    ("n_envs=0", "n_envs must be an integer in [1, 4096], got 0"),
    ("learning_rate=.nan", "learning_rate must be a number in (0, 1], got nan"),
    ("learning_rate=0", "learning_rate must be a number in (0, 1], got 0"),
    ("gamma=2", "gamma must be a number in [0.0, 1.0], got 2"),
    ("gae_lambda=-0.1", "gae_lambda must be a number in [0.0, 1.0], got -0.1"),
    ("n_timesteps=-1", "n_timesteps must be a whole number in [1, 1e+10]"),
    ("n_timesteps=1000.5", "n_timesteps must be a whole number in [1, 1e+10]"),
    ("batch_size=1", "batch_size must be an integer in [2, 4194304], got 1"),
    ("env_kwargs=5", "env_kwargs must be a mapping of ['control_step', 'perturbations', 'scenario', 'terminal_weight']"),
    ("env_kwargs={control_step: -1}", "env_kwargs must be a mapping"),
    ("env_kwargs={dt: 1}", "env_kwargs must be a mapping"),
    ("net_arch=[64, 0]", "net_arch must be a list of 1 to 16 integers in [1, 4096]"),
    ("normalize_rewards=1", "normalize_rewards must be true or false, got 1"),
    ("n_steps=true", "n_steps must be an integer in [1, 4194304], got True (a boolean)"),
    ("policy=CnnPolicy", "policy must be one of ('MlpPolicy',), got 'CnnPolicy'"),
    ("learning_rate_schedule=cosine", "learning_rate_schedule must be one of ('constant', 'linear')"),
]


@pytest.mark.parametrize("override, message", BAD_OVERRIDES, ids=[o for o, _ in BAD_OVERRIDES])
def test_a_bad_override_is_a_clear_value_error(override, message):
    with pytest.raises(ConfigError) as caught:
        apply_overrides(load_config(GEO_ID), [override])
    assert isinstance(caught.value, ValueError)
    assert message in str(caught.value)


def test_cross_key_checks():
    with pytest.raises(ConfigError, match=r"n_steps \* n_envs must be at least 2"):
        apply_overrides(load_config(GEO_ID), ["n_steps=1", "n_envs=1"])
    with pytest.raises(ConfigError, match="needs error_features"):
        apply_overrides(load_config(GEO_ID), ["error_features=false", "predicted_miss_features=true"])


def test_training_under_a_perturbation_preset_is_a_checked_env_kwarg():
    base = load_config("orbit_env/PaperGEO-v0")
    config = apply_overrides(base, ["env_kwargs={control_step: 1.0, perturbations: realistic}"])
    assert config["env_kwargs"]["perturbations"] == "realistic"
    with pytest.raises(ConfigError, match="perturbation preset"):
        apply_overrides(base, ["env_kwargs={perturbations: stormy}"])
    # The batched environment flies the presets too (tests/test_perturbations.py).
    batched = apply_overrides(base, ["vec_env=batched", "env_kwargs={perturbations: harsh}"])
    assert batched["env_kwargs"]["perturbations"] == "harsh"


def test_checkpoint_evaluations_fly_the_preset_a_run_trains_under():
    from agents.provenance import trained_on_for_env
    from agents.train import EvaluationTask

    base = load_config("orbit_env/PaperGEO-v0")
    perturbed = apply_overrides(base, ["env_kwargs={control_step: 1.0, perturbations: realistic}"])
    for config, preset in ((base, None), (perturbed, "realistic")):
        task = EvaluationTask.for_run("orbit_env/PaperGEO-v0", config,
                                      trained_on_for_env("orbit_env/PaperGEO-v0", config["env_kwargs"]))
        assert task.perturbations == preset and task.scenario.name == "paper-geo"


def test_exponent_numbers_in_a_yaml_file_are_strings_and_the_error_says_so(tmp_path):
    path = tmp_path / "ppo.yml"
    path.write_text(f"{GEO_ID}:\n  n_timesteps: 1e5\n")
    with pytest.raises(ConfigError) as caught:
        load_config(GEO_ID, path)
    message = str(caught.value)
    assert "n_timesteps must be a whole number in [1, 1e+10]" in message and "got '1e5'" in message
    assert "this is the string '1e5'" in message and "write it as 1.0e+5 (or 100000)" in message
    path.write_text(f"{GEO_ID}:\n  n_timesteps: 1.0e5\n")
    with pytest.raises(ConfigError, match=r"this is the string '1.0e5'.*write it as 1.0e\+5"):
        load_config(GEO_ID, path)
    path.write_text(f"{GEO_ID}:\n  n_timesteps: 1.0e+5\n  learning_rate: 3.0e-4\n")
    assert load_config(GEO_ID, path) == {"n_timesteps": 100000, "learning_rate": 3e-4}


def test_exponent_numbers_on_the_command_line_are_numbers():
    # The README's own example: --hyperparams learning_rate=1e-4.
    config = apply_overrides(load_config(GEO_ID), ["learning_rate=1e-4", "n_timesteps=2e5"])
    assert config["learning_rate"] == 1e-4 and config["n_timesteps"] == 200000
    assert isinstance(config["n_timesteps"], int)
    with pytest.raises(ConfigError, match=r"learning_rate must be a number in \(0, 1\], got 'nan'$"):
        apply_overrides(load_config(GEO_ID), ["learning_rate=nan"])


def test_a_malformed_yaml_file_is_a_config_error(tmp_path):
    path = tmp_path / "ppo.yml"
    path.write_text(f"{GEO_ID}:\n  n_envs: [1, 2\n")
    with pytest.raises(ConfigError, match="is not valid YAML"):
        load_config(GEO_ID, path)
    with pytest.raises(ConfigError, match="cannot read hyperparameters"):
        load_config(GEO_ID, tmp_path / "missing.yml")


@pytest.mark.parametrize("argv, message", [
    (["--timesteps", "-1"], "argument --timesteps: expected an integer in [1, 10000000000], got -1"),
    (["--timesteps", "0"], "argument --timesteps: expected an integer in [1, 10000000000], got 0"),
    (["--n-envs", "0"], "argument --n-envs: expected an integer in [1, 4096], got 0"),
    (["--checkpoint-freq", "0"], "argument --checkpoint-freq: expected an integer in [1, 10000000000], got 0"),
    (["--seed", "-3"], "argument --seed: expected an integer in [0, 4294967295], got -3"),
    (["--hyperparams", "checkpoint_freq=0"], "checkpoint_freq must be an integer in [1, 10000000000], got 0"),
    (["--hyperparams", "learning_rate=.nan"], "learning_rate must be a number in (0, 1], got nan"),
    (["--hyperparams", "gamma=2"], "gamma must be a number in [0.0, 1.0], got 2"),
    (["--hyperparams", "env_kwargs=5"], "env_kwargs must be a mapping"),
    (["--hyperparams", "env_kwargs={control_step: 500}"], "control_step (500.0 s) exceeds t_f"),
    (["--hyperparams", "learning_rat=1"], "unknown key 'learning_rat'"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_command_line_exits_2_with_the_reason_and_writes_nothing(tmp_path, capsys, argv, message):
    run = tmp_path / "run"
    with pytest.raises(SystemExit) as caught:
        main(["--env", GEO_ID, "--log-dir", str(run), "--no-progress-bar", *argv])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not run.exists()


# -- run folders ------------------------------------------------------------------------------------


@pytest.fixture
def run_copy(tmp_path):
    """A copy of the shipped GEO run folder to damage."""
    folder = tmp_path / "geo"
    shutil.copytree(SHIPPED_GEO, folder)
    return folder


def test_a_malformed_run_config_is_a_clear_error(run_copy):
    (run_copy / "config.yml").write_text("env_id: orbit_env/PaperGEO-v0\nseed: [0\n")
    with pytest.raises(ConfigError, match="is not valid YAML"):
        read_run_config(run_copy)
    with pytest.raises(ModelLoadError, match="is not valid YAML"):
        PPOPolicy.from_run_folder(run_copy, "paper-geo")


@pytest.mark.parametrize("edit, message", [
    (("env_kwargs:\n  control_step: 1.0\n  terminal_weight: 0.1\n", "env_kwargs: 5\n"), "env_kwargs must be a mapping"),
    (("seed: 0\n", "seed: zero\n"), "seed must be an integer in [0, 4294967295], got 'zero'"),
    (("n_envs: 8\n", "n_envs: 0\n"), "n_envs must be an integer in [1, 4096], got 0"),
    (("n_timesteps: 1000000\n", "n_timesteps: 1e6\n"), "this is the string '1e6'"),
])
def test_a_bad_value_in_a_run_config_is_a_clear_error(run_copy, edit, message):
    text = (run_copy / "config.yml").read_text()
    assert edit[0] in text
    (run_copy / "config.yml").write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(ConfigError, match="config.yml") as caught:
        read_run_config(run_copy)
    assert message in str(caught.value)
    with pytest.raises(ModelLoadError):
        PPOPolicy.from_run_folder(run_copy, "paper-geo")


@pytest.mark.parametrize("damage", ["half", "tail", "no data entry"])
def test_a_truncated_or_incomplete_model_archive_is_a_model_load_error(run_copy, damage):
    model = run_copy / "model.zip"
    data = model.read_bytes()
    if damage == "half":
        model.write_bytes(data[: len(data) // 2])
    elif damage == "tail":
        model.write_bytes(data[:-100])
    else:
        with zipfile.ZipFile(SHIPPED_GEO / "model.zip") as source, zipfile.ZipFile(model, "w") as target:
            for name in source.namelist():
                if name != "data":
                    target.writestr(name, source.read(name))
    # SB3 itself raises a bare AssertionError ("No data found in the saved file") for these.
    with pytest.raises(ModelLoadError, match="cannot load the PPO model"):
        PPOPolicy.from_run_folder(run_copy, "paper-geo")


def test_a_truncated_checkpoint_makes_resume_exit_2(tmp_path, capsys):
    import json

    run = tmp_path / "geo"
    shutil.copytree(SHIPPED_GEO, run)
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "step_10.zip").write_bytes((SHIPPED_GEO / "model.zip").read_bytes()[:5000])
    (run / "checkpoints" / "latest.json").write_text(json.dumps({"num_timesteps": 10, "model": "step_10.zip"}))
    with pytest.raises(SystemExit) as caught:
        main(["--log-dir", str(run), "--resume", "--timesteps", "20", "--no-progress-bar"])
    assert caught.value.code == 2
    assert "cannot load the PPO model" in capsys.readouterr().err
    # Refused before anything was written: no new line in command.txt, config.yml unchanged.
    assert (run / "command.txt").read_text() == (SHIPPED_GEO / "command.txt").read_text()
    assert (run / "config.yml").read_text() == (SHIPPED_GEO / "config.yml").read_text()


def test_the_linear_schedule_ends_at_its_end_value():
    from stable_baselines3.common.utils import LinearSchedule as SB3LinearSchedule

    schedule = learning_rate({"learning_rate": 3e-4, "learning_rate_schedule": "linear"})
    assert isinstance(schedule, SB3LinearSchedule)
    assert schedule(1.0) == pytest.approx(3e-4) and schedule(0.5) == pytest.approx(1.5e-4)
    # PPO's last rollout overshoots n_timesteps, so its update runs at progress remaining < 0.
    assert schedule(0.0) == 0.0 and schedule(-0.0099) == 0.0
    assert learning_rate({"learning_rate": 1e-3}) == 1e-3
    assert not math.isnan(schedule(-1.0))
