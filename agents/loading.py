"""``agents.load``: a run's (or a shipped) model with the environment stack it was trained in.

For plain stable-baselines3 use: ``model, env = agents.load("paper-geo")`` gives the PPO model
and a VecEnv that builds the observation as training did (error features, action mapping,
VecNormalize statistics frozen), with the environment's own reward (no shaping), so
``evaluate_policy(model, env)`` or ``model.predict(env.reset())`` work as they would on the
training envs. Continue training with ``train.py --resume``, not with this model (its learning
rate schedule is not loaded).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from agents.errors import ModelLoadError

#: The most environment copies :func:`load` builds (each is a full environment stack).
MAX_LOAD_ENVS = 1024


def run_folder(run: str | Path) -> Path:
    """The folder ``run`` names: a ``train.py`` run folder, or the shipped model of a scenario id
    (``"paper-geo"``) or Gymnasium id (``"orbit_env/PaperGEO-v0"``)."""
    from orbit_env import ENV_IDS

    from agents.ppo import MODELS_DIR, _run_folder_name

    path = Path(run)
    if path.is_dir():
        return path
    name = str(run)
    if name in ENV_IDS:
        name = ENV_IDS[name]
    if name in ENV_IDS.values():
        folder = MODELS_DIR / _run_folder_name(name)
        if (folder / "model.zip").is_file():
            return folder
        raise ModelLoadError(f"no shipped PPO model for {run!r} (expected {folder / 'model.zip'})")
    raise ModelLoadError(f"{run!r} is neither a run folder nor a scenario or Gymnasium id with a shipped model "
                         f"(ids: {sorted(ENV_IDS)})")


def model_files(path: str | Path) -> tuple[Path, Path, Path | None]:
    """``(run folder, model .zip, statistics .npz or None)`` of a model ``path`` names: a
    ``train.py`` run folder (its final model), its ``best/`` folder, a checkpoint
    ``RUN/checkpoints/step_N.zip`` (statistics ``step_N_vecnormalize.npz`` beside it) or a
    ``model.zip`` of those. The statistics are None when there are none: a run that normalized its
    observations needs them (:func:`check_statistics`). A folder with SB3's pickled statistics
    (``vecnormalize.pkl``) instead is refused with the command that converts it (agents.archive)."""
    from agents.archive import refuse_pickled_statistics, statistics_path_for

    path = Path(path)
    if path.is_file() and path.suffix == ".zip":
        folder = path.parent
        if folder.name in ("checkpoints", "best") and not (folder / "config.yml").is_file():
            folder = folder.parent
        model = path
    elif path.is_dir():
        folder = path.parent if path.name == "best" and not (path / "config.yml").is_file() else path
        model = path / "model.zip"
    elif path.name == "best" and (path.parent / "config.yml").is_file():
        raise ModelLoadError(f"the run {str(path.parent)!r} has no best/ model yet (it is written at the first "
                             "checkpoint evaluation)")
    else:
        raise ModelLoadError(f"{str(path)!r} is not a run folder, a best/ folder or a model .zip "
                             "(e.g. runs/leo-seed0, runs/leo-seed0/best, runs/leo-seed0/checkpoints/step_100000.zip)")
    if not (folder / "config.yml").is_file():
        raise ModelLoadError(f"{str(path)!r}: no config.yml in {str(folder)!r}, so not from a train.py run folder")
    if not model.is_file():
        raise ModelLoadError(f"{str(path)!r}: no model at {str(model)!r} (has the run saved one yet?)")
    statistics = statistics_path_for(model)
    refuse_pickled_statistics(statistics)
    return folder, model, statistics if statistics.is_file() else None


def check_statistics(config: dict, model: Path, statistics: Path | None) -> None:
    """Raise :class:`ModelLoadError` when a run that normalized its observations has no statistics
    for ``model`` (the model would see raw observations it never saw in training)."""
    from agents.archive import statistics_path_for

    if config.get("normalize_observations") and statistics is None:
        raise ModelLoadError(f"{str(model)!r}: its run normalized the observations, but "
                             f"{str(statistics_path_for(model))!r} (the statistics the model was trained with) is missing")


def load(run: str | Path, *, best: bool = False, n_envs: int = 1, seed: int = 0,
         render_mode: str | None = None) -> tuple[Any, Any]:
    """``(model, vec_env)``: the PPO model of ``run`` and ``n_envs`` copies of its environment.

    Args:
        run: a run folder, or a scenario / Gymnasium id whose shipped model to load.
        best: the run's ``best/`` model instead of its final one.
        n_envs: number of environment copies (a DummyVecEnv of Monitor-wrapped envs).
        seed: seed of the copies (copy i gets ``seed + i``).
        render_mode: passed to each environment (``"rgb_array"`` or ``"human"``).

    Raises :class:`ModelLoadError` for a missing or unreadable run, and
    :class:`~agents.errors.ScenarioMismatchError` when the environment id now builds another
    scenario than the one the model was trained on.
    """
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.archive import read_model, read_statistics
    from agents.config import hyperparameters
    from agents.ppo import read_run
    from agents.train import make_vec_env

    if not isinstance(n_envs, int) or isinstance(n_envs, bool) or not 1 <= n_envs <= MAX_LOAD_ENVS:
        raise ModelLoadError(f"n_envs must be an integer in [1, {MAX_LOAD_ENVS}], got {n_envs!r}")
    folder = run_folder(run)
    config, trained_on = read_run(folder)
    env_id, hyper = config["env_id"], hyperparameters(config)
    _, model_path, statistics_path = model_files(folder / "best" if best else folder)
    probe = gym.make(env_id, **dict(hyper.get("env_kwargs") or {}))
    try:
        trained_on.check(probe.unwrapped.base_scenario, what=f"the PPO model {model_path}")
        from agents.config import uses_floor_plan

        if uses_floor_plan(hyper):
            from agents.floor_plan import preload_plan

            preload_plan(folder, probe.unwrapped.base_scenario)  # the run's saved plan: no floor solve
    finally:
        probe.close()
    # The environment's own reward: shaping is a training aid, not the task.
    # A DummyVecEnv whatever vec_env the run trained with: the same observations, and callers may
    # reach each copy's wrappers (venv.envs).
    venv = make_vec_env(env_id, {**hyper, "shaping_weight": 0.0, "vec_env": "dummy"}, n_envs, seed,
                        render_mode=render_mode)
    bare = venv.venv if isinstance(venv, VecNormalize) else venv
    check_statistics(hyper, model_path, statistics_path)
    if statistics_path is not None:
        venv = read_statistics(statistics_path, bare)
        venv.norm_reward = False
    else:
        venv = bare
    return read_model(model_path, hyper, venv), venv
