"""A run's model and normalization statistics read as data, never as code.

A model folder may come from anyone, so nothing in it is unpickled:

* **Model archives** (SB3's ``.zip``): :func:`read_model` builds a fresh PPO from the run's own
  config (:func:`build_ppo`, the one place a PPO is built from a config) and loads only the
  tensors (``policy.pth``, ``policy.optimizer.pth``, read by ``torch.load(weights_only=True)``,
  which refuses anything but tensors and plain containers). The archive's ``data`` entry is parsed
  as JSON for a few plain numbers (the step count, the spaces' shapes); its ``:serialized:``
  cloudpickle entries (spaces, schedules, classes), which ``PPO.load`` would unpickle, are never
  decoded: what they held is rebuilt from the config.
* **Normalization statistics**: ``vecnormalize.npz``, plain arrays (``np.load(allow_pickle=False)``),
  written by :func:`save_statistics` and read by :func:`read_statistics`. A folder that still
  holds only SB3's ``vecnormalize.pkl`` (a pickle, as runs saved before 2026-12-22) is refused
  with the command that converts it, for a folder its user trusts:
  ``python -m agents.archive convert FOLDER``.

What is trusted: the code of this package and of the libraries it imports. What is not: every
file in a model folder (config.yml is read by ``yaml.safe_load`` and validated key by key;
evaluations, heldout and plans are CSV, JSON and npz). An rl-baselines3-zoo export
(``agents.zoo``) writes the zoo's own formats, a VecNormalize pickle included, for the zoo's tools.
"""

from __future__ import annotations

import argparse
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import ModelLoadError

#: The statistics file beside a model (a checkpoint's: ``step_<n>_vecnormalize.npz``).
STATISTICS_NAME = "vecnormalize.npz"
#: SB3's pickled statistics, refused when loading (convert them with ``python -m agents.archive convert``).
PICKLED_STATISTICS_NAME = "vecnormalize.pkl"
#: Archive entries read: the JSON ``data`` (plain numbers only) and the tensors.
_DATA_LIMIT_BYTES = 1 << 20
#: The largest statistics file read, uncompressed (a few hundred bytes here).
_STATISTICS_LIMIT_BYTES = 1 << 20
_ARRAYS = ("obs_mean", "obs_var", "obs_count", "ret_mean", "ret_var", "ret_count")
_SCALARS = ("clip_obs", "clip_reward", "gamma", "epsilon")
_FLAGS = ("norm_obs", "norm_reward")
#: The plain counters of a saved model restored on loading (the rest of ``data`` is rebuilt from the config).
_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")


def statistics_path_for(model: Path) -> Path:
    """Where the statistics of the model archive ``model`` live: ``step_<n>_vecnormalize.npz``
    beside a checkpoint, ``vecnormalize.npz`` beside a final or ``best/`` model."""
    model = Path(model)
    if model.parent.name == "checkpoints":
        return model.with_name(f"{model.stem}_{STATISTICS_NAME}")
    return model.with_name(STATISTICS_NAME)


def refuse_pickled_statistics(path: Path) -> None:
    """A :class:`ModelLoadError` if ``path`` is SB3's pickled statistics, or if where the statistics
    ``path`` should be only SB3's pickle is (a run saved before 2026-12-22): never unpickled here."""
    path = Path(path)
    pickled = path if path.suffix == ".pkl" else path.with_suffix(".pkl")
    if pickled == path or (not path.is_file() and pickled.is_file()):
        folder = pickled.parent.parent if pickled.parent.name in ("checkpoints", "best") else pickled.parent
        raise ModelLoadError(
            f"{pickled} holds the normalization statistics as a pickle, which can run code when loaded; "
            f"orbit-env reads only {pickled.stem}.npz (plain arrays). If you trust the folder, convert it: "
            f"python -m agents.archive convert {folder}")


def save_statistics(vec_normalize, path: str | Path) -> None:
    """Write a VecNormalize's statistics and settings to ``path`` (an ``.npz``), atomically."""
    path = Path(path)
    obs, ret = vec_normalize.obs_rms, vec_normalize.ret_rms
    arrays = {"obs_mean": obs.mean, "obs_var": obs.var, "obs_count": obs.count,
              "ret_mean": ret.mean, "ret_var": ret.var, "ret_count": ret.count,
              **{name: float(getattr(vec_normalize, name)) for name in _SCALARS},
              **{name: bool(getattr(vec_normalize, name)) for name in _FLAGS}}
    from orbit_env.files import write_atomically

    write_atomically(path, lambda fh: np.savez(fh, **{k: np.asarray(v, dtype=np.bool_ if k in _FLAGS else np.float64)
                                                      for k, v in arrays.items()}), "the normalization statistics",
                     ModelLoadError)


def read_statistics(path: str | Path, venv=None):
    """The statistics at ``path`` as a frozen (``training=False``) VecNormalize; around ``venv`` if
    given (it must observe what the statistics were taken on), else without an environment (for
    ``normalize_obs``). Anything but a well-formed statistics file is a :class:`ModelLoadError`."""
    from gymnasium import spaces
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    refuse_pickled_statistics(path)
    if not path.is_file():
        raise ModelLoadError(f"no normalization statistics at {path}")
    try:
        with zipfile.ZipFile(path) as archive:  # an .npz is a zip: its sizes are checked before unpacking
            infos = archive.infolist()
        if sum(info.file_size for info in infos) > _STATISTICS_LIMIT_BYTES:
            raise ModelLoadError(f"the normalization statistics {path} unpack to more than "
                                 f"{_STATISTICS_LIMIT_BYTES} bytes")
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ModelLoadError(f"the normalization statistics {path} are not an .npz archive of named arrays")
        with loaded as data:
            values = {name: np.array(data[name]) for name in (*_ARRAYS, *_SCALARS, *_FLAGS)}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        if isinstance(exc, ModelLoadError):
            raise
        raise ModelLoadError(f"cannot read the normalization statistics {path}: {type(exc).__name__}: {exc}") from None
    mean, var = values["obs_mean"], values["obs_var"]
    numbers = [values[name] for name in (*_ARRAYS, *_SCALARS)]
    if (mean.ndim != 1 or not 1 <= mean.size <= 4096 or var.shape != mean.shape
            or any(values[n].dtype != np.bool_ for n in _FLAGS) or any(values[n].shape != () for n in (*_SCALARS, *_FLAGS, "obs_count",
                                                                                            "ret_mean", "ret_var", "ret_count"))
            or not all(np.issubdtype(v.dtype, np.floating) and np.isfinite(v).all() for v in numbers)
            or (var < 0).any() or values["ret_var"] < 0 or not values["epsilon"] > 0 or not values["clip_obs"] > 0
            or not values["clip_reward"] > 0 or not 0.0 <= values["gamma"] <= 1.0):
        raise ModelLoadError(f"the normalization statistics {path} are malformed: expected finite float arrays "
                             f"{_ARRAYS} (obs_mean and obs_var of one shape (n,), variances >= 0) and scalars "
                             f"{_SCALARS + _FLAGS}")
    obs_rms, ret_rms = RunningMeanStd(shape=mean.shape), RunningMeanStd(shape=())
    obs_rms.mean, obs_rms.var, obs_rms.count = mean, var, float(values["obs_count"])
    ret_rms.mean, ret_rms.var, ret_rms.count = values["ret_mean"], values["ret_var"], float(values["ret_count"])
    settings = {"norm_obs": bool(values["norm_obs"]), "norm_reward": bool(values["norm_reward"]),
                **{name: float(values[name]) for name in _SCALARS}}
    if venv is None:
        # The state VecNormalize's own unpickling restores (VecNormalize.__setstate__), from plain
        # arrays: enough for normalize_obs, and set_venv may follow.
        statistics = VecNormalize.__new__(VecNormalize)
        statistics.__setstate__({"observation_space": spaces.Box(-np.inf, np.inf, shape=mean.shape, dtype=np.float32),
                                 "norm_obs_keys": None, **settings})
    else:
        shape = getattr(getattr(venv, "observation_space", None), "shape", None)
        if shape != mean.shape:
            raise ModelLoadError(f"the normalization statistics {path} are for observations of shape {mean.shape}; "
                                 f"the environment observes {shape}")
        statistics = VecNormalize(venv, **settings)
    statistics.obs_rms, statistics.ret_rms, statistics.training = obs_rms, ret_rms, False
    return statistics


#: What an SB3 model archive must hold to be loadable, and all it may hold (SB3's own entries).
_MODEL_ARCHIVE_ENTRIES = ("data", "policy.pth")
_ALLOWED_ENTRIES = ("data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth",
                    "_stable_baselines3_version", "system_info.txt")
#: The largest entry and archive read, uncompressed (a 64x64 policy with its optimizer is ~0.2 MB;
#: a zip bomb stops here before anything is unpacked).
_ENTRY_LIMIT_BYTES = 64 << 20
_ARCHIVE_LIMIT_BYTES = 128 << 20


def check_model_archive(path: Path) -> None:
    """Raise :class:`ModelLoadError` unless ``path`` is a complete SB3 model archive.

    SB3 itself reports a truncated archive with a bare AssertionError ("No data found").
    """
    if not Path(path).is_file():
        raise ModelLoadError(f"no model file at {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            names = {info.filename for info in infos}
            unknown = sorted(names - set(_ALLOWED_ENTRIES))
            missing = [name for name in _MODEL_ARCHIVE_ENTRIES if name not in names]
            if missing:
                raise ModelLoadError(f"cannot load the PPO model {path}: the archive lacks {missing} (truncated or "
                                     "not saved by stable-baselines3)")
            if unknown:
                raise ModelLoadError(f"cannot load the PPO model {path}: the archive holds entries SB3 does not "
                                     f"write ({unknown[:5]}); allowed: {list(_ALLOWED_ENTRIES)}")
            biggest = max((info.file_size for info in infos), default=0)
            if biggest > _ENTRY_LIMIT_BYTES or sum(info.file_size for info in infos) > _ARCHIVE_LIMIT_BYTES:
                raise ModelLoadError(f"cannot load the PPO model {path}: its entries unpack to more than "
                                     f"{_ENTRY_LIMIT_BYTES >> 20} MiB each or {_ARCHIVE_LIMIT_BYTES >> 20} MiB in all")
            damaged = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise ModelLoadError(f"cannot load the PPO model {path}: not a complete zip archive ({exc}); "
                             "was it truncated? Use a checkpoint of the run or retrain") from exc
    if damaged:
        raise ModelLoadError(f"cannot load the PPO model {path}: the archive has a damaged entry {damaged!r} "
                             "(truncated or not saved by stable-baselines3)")


def _archive_data(path: Path) -> dict[str, Any]:
    """The archive's ``data`` entry parsed as JSON (no entry decoded), after checking the archive."""
    check_model_archive(path)
    try:
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo("data")
            if info.file_size > _DATA_LIMIT_BYTES:
                raise ModelLoadError(f"the PPO model {path}: its data entry is {info.file_size} bytes "
                                     f"(at most {_DATA_LIMIT_BYTES} are read)")
            data = json.loads(archive.read(info).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # (JSONDecodeError is a ValueError)
        raise ModelLoadError(f"the PPO model {path}: its data entry is not JSON that can be read "
                             f"({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise ModelLoadError(f"the PPO model {path}: its data entry is not a JSON object")
    return data


def _space_shape(data: dict, key: str, path: Path) -> tuple[int, ...]:
    shape = data.get(key, {}).get("_shape") if isinstance(data.get(key), dict) else None
    if not (isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int)
            and not isinstance(shape[0], bool) and 1 <= shape[0] <= 4096):
        raise ModelLoadError(f"the PPO model {path}: {key} must be a flat Box of 1 to 4096 values; "
                             f"its data records the shape {shape!r}")
    return (shape[0],)


def _spaces_only_env(observation_shape: tuple[int, ...], action_shape: tuple[int, ...]):
    """An environment that only has spaces: what a PPO built to act (not to train) needs."""
    import gymnasium as gym

    class SpacesOnly(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, shape=observation_shape, dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=action_shape, dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(observation_shape, dtype=np.float32), {}

        def step(self, action):
            return np.zeros(observation_shape, dtype=np.float32), 0.0, True, False, {}

    return SpacesOnly()


def learning_rate(config: dict[str, Any]):
    """PPO's ``learning_rate`` for the config: the rate, or with ``learning_rate_schedule: linear``
    SB3's line from the rate to 0 over the run and 0 after it (PPO's last rollout overshoots
    ``n_timesteps``, so its update runs at progress remaining < 0, where an unclamped line would
    give a negative learning rate)."""
    from stable_baselines3.common.utils import LinearSchedule

    from agents.config import DEFAULTS

    rate = float(config.get("learning_rate", DEFAULTS["learning_rate"]))
    if config.get("learning_rate_schedule", "constant") == "linear":
        return LinearSchedule(start=rate, end=0.0, end_fraction=1.0)
    return rate


def build_ppo(config: dict[str, Any], venv, *, seed: int | None = None, tensorboard_log: str | None = None):
    """A new PPO on ``venv`` with the config's algorithm settings, network and learning rate (the
    one place a PPO is built from a run's config: training, resuming and loading)."""
    from stable_baselines3 import PPO

    ppo_keys = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda",
                "clip_range", "ent_coef", "vf_coef", "max_grad_norm", "use_sde", "sde_sample_freq")
    log_std = config.get("log_std_init", 0.0)
    model = PPO(config.get("policy", "MlpPolicy"), venv, seed=seed, verbose=0, tensorboard_log=tensorboard_log,
                policy_kwargs={"net_arch": list(config.get("net_arch", [64, 64])),
                               "log_std_init": float(log_std[0] if isinstance(log_std, list) else log_std)},
                device="cpu", **{k: config[k] for k in ppo_keys if k in config},
                learning_rate=learning_rate(config))
    if isinstance(log_std, list):  # one per output: SB3 takes one for all
        import torch

        with torch.no_grad():
            model.policy.log_std.copy_(torch.tensor([float(v) for v in log_std]))
    return model


def read_model(path: str | Path, config: dict[str, Any], venv=None, *, tensorboard_log: str | None = None):
    """The PPO model in the archive ``path``, rebuilt from its run's ``config`` with the archive's
    tensors (and optimizer state) and step count; on ``venv`` if given, else on spaces of the
    archive's recorded shapes (enough to act: ``predict``). Nothing in the archive is unpickled.

    Raises :class:`ModelLoadError` for an archive that is not a complete SB3 model, records
    unusable shapes, or whose tensors do not fit the config's network."""
    path = Path(path)
    data = _archive_data(path)
    if venv is None:
        venv = _spaces_only_env(_space_shape(data, "observation_space", path), _space_shape(data, "action_space", path))
        config = {**config, "n_steps": 64, "batch_size": 64}  # a model built to act collects no rollouts
    try:
        model = build_ppo(config, venv, tensorboard_log=tensorboard_log)
        model.set_parameters(str(path), exact_match=True, device="cpu")
    except pickle.UnpicklingError as exc:  # torch's weights_only unpickler met something other than tensors
        raise ModelLoadError(f"cannot load the PPO model {path}: its tensor files hold something other than "
                             f"tensors, which is refused: {exc}") from None
    except (RuntimeError, ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile, TypeError,
            AttributeError, IndexError) as exc:  # tensors or optimizer state that do not fit the network
        raise ModelLoadError(f"cannot load the PPO model {path}: {type(exc).__name__}: {str(exc)[:300]}") from None
    import torch

    if not all(bool(torch.isfinite(tensor).all()) for tensor in model.policy.state_dict().values()):
        raise ModelLoadError(f"cannot load the PPO model {path}: its network holds NaN or infinite weights")
    for name in _COUNTERS:
        value = data.get(name)
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**62:
            setattr(model, name, value)
    return model


def _convert_file(pickled: Path) -> Path:
    """Write the ``.npz`` twin of one trusted ``vecnormalize.pkl`` (unpickled here, by request)."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        with open(pickled, "rb") as fh:
            statistics = pickle.load(fh)  # noqa: S301  (only on the user's explicit `convert` of a trusted folder)
    except Exception as exc:  # noqa: BLE001  (whatever a broken pickle raises, said in one line)
        raise ModelLoadError(f"cannot convert {pickled}: {type(exc).__name__}: {str(exc)[:200]}") from None
    if not isinstance(statistics, VecNormalize):
        raise ModelLoadError(f"cannot convert {pickled}: it holds a {type(statistics).__name__}, not SB3's VecNormalize")
    target = pickled.with_name(pickled.name[: -len(".pkl")] + ".npz")
    save_statistics(statistics, target)
    return target


def convert_folder(folder: str | Path) -> list[Path]:
    """Convert every ``*vecnormalize.pkl`` under ``folder`` (a run or model folder the user trusts:
    this unpickles them) to the ``.npz`` orbit-env reads; returns the files written."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ModelLoadError(f"{folder} is not a folder")
    return [_convert_file(p) for p in sorted(folder.rglob(f"*{PICKLED_STATISTICS_NAME}")) if p.is_file()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agents.archive",
        description="Convert a trusted model folder's pickled normalization statistics (vecnormalize.pkl, "
                    "as runs saved before 2026-12-22) to the plain arrays orbit-env reads (vecnormalize.npz). "
                    "Converting unpickles the files: do it only for folders you trust.")
    commands = parser.add_subparsers(dest="command", required=True)
    convert = commands.add_parser("convert", help="convert every *vecnormalize.pkl under FOLDER")
    convert.add_argument("folder", metavar="FOLDER")
    args = parser.parse_args(argv)
    try:
        written = convert_folder(args.folder)
    except ModelLoadError as exc:
        parser.error(str(exc))
    for path in written:
        print(f"wrote {path}")
    if not written:
        print(f"nothing to convert under {args.folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
