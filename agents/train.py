"""Train PPO (stable-baselines3) on an orbit-env scenario, with atomic checkpoints and resume.

``python train.py --env ID --timesteps N --seed S --n-envs K --log-dir DIR [--resume]``.

A run folder (``--log-dir``) holds everything needed to understand and continue the run:

* ``config.yml``: the effective hyperparameters (YAML entry for the id plus overrides);
* ``command.txt``: the exact command line, one line per invocation (resumes append);
* ``checkpoints/``: ``step_<n>.zip`` and ``step_<n>_vecnormalize.pkl`` every ``checkpoint_freq``
  steps, and ``latest.json`` naming the newest complete pair; each file is written to a temporary
  name and renamed, so a run killed mid-write never leaves a truncated checkpoint behind;
* ``evaluations.csv``: at every checkpoint, one deterministic episode on the scenario (no
  shaping): delta-V, terminal errors, success;
* ``best/``: ``model.zip``, ``vecnormalize.pkl`` and ``evaluation.json`` of the best of those
  evaluations (a success beats a miss; then the lower delta-V; among misses, the lower terminal
  penalty), as SB3's EvalCallback keeps a best model;
* ``model.zip`` and ``vecnormalize.pkl``: the final model and its normalization statistics;
* ``tb/``: TensorBoard logs.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from agents.config import ConfigError, apply_overrides, load_config

CHECKPOINT_MANIFEST = "latest.json"


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _atomic_save_model(model, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)


def _atomic_save_normalization(vec_normalize, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    vec_normalize.save(tmp)
    os.replace(tmp, path)


def make_vec_env(env_id: str, config: dict[str, Any], n_envs: int, seed: int):
    """A DummyVecEnv of ``n_envs`` Monitor-wrapped copies, in a VecNormalize if configured."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import orbit_env  # noqa: F401  (registers the ids)

    from agents.features import ErrorFeatures
    from agents.wrappers import TargetDistanceShaping, ThrottleSteeringActions

    env_kwargs = dict(config.get("env_kwargs", {}))
    shaping = float(config.get("shaping_weight", 0.0))
    gamma = float(config.get("gamma", 0.99))
    features = bool(config.get("error_features", False))
    predicted = bool(config.get("predicted_miss_features", False))
    action_mode = str(config.get("action_mode", "cartesian"))

    def factory(rank: int):
        def build():
            # Monitor inside the shaping, so episode returns logged are the environment's own.
            env = Monitor(gym.make(env_id, **env_kwargs), info_keywords=("success", "delta_v"))
            if shaping:
                env = TargetDistanceShaping(env, weight=shaping, gamma=gamma,
                                            towards=str(config.get("shaping_towards", "target")))
            if features:
                env = ErrorFeatures(env, predicted=predicted)
            if action_mode == "throttle_steering":
                env = ThrottleSteeringActions(env)
            env.reset(seed=seed + rank)
            return env

        return build

    venv = DummyVecEnv([factory(rank) for rank in range(n_envs)])
    venv.seed(seed)
    if config.get("normalize_observations", False) or config.get("normalize_rewards", False):
        venv = VecNormalize(
            venv,
            norm_obs=bool(config.get("normalize_observations", False)),
            norm_reward=bool(config.get("normalize_rewards", False)),
            gamma=float(config.get("gamma", 0.99)),
        )
    return venv


class LinearSchedule:
    """Learning rate falling linearly from ``initial`` to 0 over the run (SB3's progress_remaining).

    A class rather than a closure so the saved model pickles it by reference.
    """

    def __init__(self, initial: float):
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining


def _evaluation_env(env_id: str, config: dict[str, Any]):
    """One environment as the policy sees it in training, without shaping (the true reward)."""
    import gymnasium as gym

    from agents.features import ErrorFeatures
    from agents.wrappers import ThrottleSteeringActions

    env = gym.make(env_id, **dict(config.get("env_kwargs", {})))
    if config.get("error_features", False):
        env = ErrorFeatures(env, predicted=bool(config.get("predicted_miss_features", False)))
    if config.get("action_mode", "cartesian") == "throttle_steering":
        env = ThrottleSteeringActions(env)
    return env


def evaluate_model(model, env, vec_normalize) -> dict[str, Any]:
    """One deterministic episode: delta-V (km/s), terminal errors (km, km/s), success, penalty."""
    import numpy as np

    obs, _ = env.reset(seed=0)
    while True:
        if vec_normalize is not None:
            obs = vec_normalize.normalize_obs(obs)
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(np.asarray(action))
        if terminated or truncated:
            break
    scenario = env.unwrapped.scenario
    error = info["terminal_error"]
    return {
        "num_timesteps": int(model.num_timesteps),
        "delta_v_km_s": float(info["delta_v"]),
        "position_km": float(error["position_km"]),
        "velocity_km_s": float(error["velocity_km_s"]),
        "success": bool(info["success"]),
        "terminal_penalty": error["position_km"] / scenario.position_tolerance
        + error["velocity_km_s"] / scenario.velocity_tolerance,
    }


def _better(candidate: dict, best: dict | None) -> bool:
    if best is None or candidate["success"] != best["success"]:
        return best is None or candidate["success"]
    key = "delta_v_km_s" if candidate["success"] else "terminal_penalty"
    return candidate[key] < best[key]


def record_evaluation(run_dir: Path, model, env, vec_normalize) -> dict[str, Any]:
    """Evaluate, append to ``evaluations.csv`` and keep ``best/`` up to date (atomically)."""
    result = evaluate_model(model, env, vec_normalize)
    table = run_dir / "evaluations.csv"
    columns = ("num_timesteps", "delta_v_km_s", "position_km", "velocity_km_s", "success")
    new = not table.exists()
    with open(table, "a") as fh:
        if new:
            fh.write(",".join(columns) + "\n")
        fh.write(",".join(str(result[c]) for c in columns) + "\n")
    best_dir = run_dir / "best"
    best_file = best_dir / "evaluation.json"
    best = json.loads(best_file.read_text()) if best_file.exists() else None
    if _better(result, best):
        best_dir.mkdir(parents=True, exist_ok=True)
        _atomic_save_model(model, best_dir / "model.zip")
        if vec_normalize is not None:
            _atomic_save_normalization(vec_normalize, best_dir / "vecnormalize.pkl")
        _atomic_write_text(best_file, json.dumps(result, indent=1))
    return result


def _checkpoint_callback(run_dir: Path, every: int, eval_env=None):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    class AtomicCheckpoint(BaseCallback):
        """Every ``every`` steps: model, normalization statistics, then the manifest, atomically."""

        def __init__(self):
            super().__init__()
            self._next = None

        def _on_training_start(self) -> None:
            self._next = (self.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self._next:
                vec_normalize = self.training_env if isinstance(self.training_env, VecNormalize) else None
                save_checkpoint(self.model, run_dir, vec_normalize)
                if eval_env is not None:
                    record_evaluation(run_dir, self.model, eval_env, vec_normalize)
                self._next += every
            return True

    return AtomicCheckpoint()


def save_checkpoint(model, run_dir: Path, vec_normalize) -> Path:
    """Write ``step_<n>.zip`` (+ normalization) and then point ``latest.json`` at them."""
    folder = run_dir / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    model_path = folder / f"step_{steps}.zip"
    _atomic_save_model(model, model_path)
    manifest = {"num_timesteps": steps, "model": model_path.name, "vecnormalize": None}
    if vec_normalize is not None:
        norm_path = folder / f"step_{steps}_vecnormalize.pkl"
        _atomic_save_normalization(vec_normalize, norm_path)
        manifest["vecnormalize"] = norm_path.name
    _atomic_write_text(folder / CHECKPOINT_MANIFEST, json.dumps(manifest))
    return model_path


def latest_checkpoint(run_dir: Path) -> dict | None:
    """The manifest of the newest complete checkpoint in ``run_dir``, or None."""
    path = run_dir / "checkpoints" / CHECKPOINT_MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
        int(manifest["num_timesteps"])
        manifest["model"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"corrupt checkpoint manifest {path}: {exc}") from exc
    return manifest


def _schedules(config: dict[str, Any]) -> dict[str, Any]:
    """PPO's learning_rate argument for the config's learning_rate_schedule."""
    rate = float(config.get("learning_rate", 3e-4))
    if config.get("learning_rate_schedule", "constant") == "linear":
        return {"learning_rate": LinearSchedule(rate)}
    return {"learning_rate": rate}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="train.py",
        description="Train PPO (stable-baselines3) on an orbit-env scenario. Hyperparameters come "
                    "from agents/hyperparams/ppo.yml keyed by --env; options here override them.",
    )
    parser.add_argument("--env", required=True, metavar="ID",
                        help="Gymnasium id, e.g. orbit_env/PaperLEO-v0 or orbit_env/PaperGEO-v0")
    parser.add_argument("--timesteps", type=int, help="total environment steps to train for (default: the YAML's n_timesteps)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the envs and the policy (default 0)")
    parser.add_argument("--n-envs", type=int, help="number of environment copies (default: the YAML's n_envs)")
    parser.add_argument("--log-dir", required=True, metavar="DIR",
                        help="the run folder: config, command, checkpoints, model, statistics, TensorBoard logs")
    parser.add_argument("--resume", action="store_true",
                        help="continue from the newest checkpoint in --log-dir, keeping the step count and normalization")
    parser.add_argument("--config", metavar="YAML", help="hyperparameter file (default agents/hyperparams/ppo.yml)")
    parser.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE",
                        help="overrides of the YAML entry, e.g. learning_rate=1e-4 n_steps=256")
    parser.add_argument("--checkpoint-freq", type=int, help="steps between checkpoints (default: the YAML's checkpoint_freq)")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch CPU threads (default 1: small MLPs train faster with one on 2 cores)")
    parser.add_argument("--no-progress-bar", action="store_true", help="do not show the progress bar")
    return parser


def train(args: argparse.Namespace) -> Path:
    """Run (or resume) one training; returns the run folder."""
    import torch
    import yaml
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(args.torch_threads)
    run_dir = Path(args.log_dir)
    manifest = latest_checkpoint(run_dir) if args.resume else None
    if args.resume and manifest is None:
        raise ConfigError(f"--resume: no checkpoint in {run_dir / 'checkpoints'}")
    if args.resume and (run_dir / "config.yml").exists():
        config = yaml.safe_load((run_dir / "config.yml").read_text())
    else:
        config = apply_overrides(load_config(args.env, args.config), args.hyperparams)
    if args.timesteps is not None:
        config["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        config["n_envs"] = args.n_envs
    if args.checkpoint_freq is not None:
        config["checkpoint_freq"] = args.checkpoint_freq
    total = int(config["n_timesteps"])
    n_envs = int(config.get("n_envs", 1))
    run_dir.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(run_dir / "config.yml", yaml.safe_dump({"env_id": args.env, "seed": args.seed, **config}, sort_keys=False))
    with open(run_dir / "command.txt", "a") as fh:
        fh.write(shlex.join([sys.executable, *sys.argv]) + "\n")
    config.pop("env_id", None)
    config.pop("seed", None)

    venv = make_vec_env(args.env, config, n_envs, args.seed)
    if manifest is not None:
        folder = run_dir / "checkpoints"
        if manifest.get("vecnormalize"):
            venv = VecNormalize.load(str(folder / manifest["vecnormalize"]), venv.venv if isinstance(venv, VecNormalize) else venv)
        model = PPO.load(folder / manifest["model"], env=venv, tensorboard_log=str(run_dir / "tb"),
                         custom_objects=_schedules(config))
        print(f"resuming {run_dir} from step {model.num_timesteps}")
    else:
        ppo_keys = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda",
                    "clip_range", "ent_coef", "vf_coef", "max_grad_norm", "use_sde", "sde_sample_freq")
        model = PPO(
            config.get("policy", "MlpPolicy"),
            venv,
            seed=args.seed,
            verbose=0,
            tensorboard_log=str(run_dir / "tb"),
            policy_kwargs={"net_arch": list(config.get("net_arch", [64, 64])),
                           "log_std_init": float(config.get("log_std_init", 0.0))},
            device="cpu",
            **{k: config[k] for k in ppo_keys if k in config},
            **_schedules(config),
        )
    eval_env = _evaluation_env(args.env, config)
    remaining = total - int(model.num_timesteps)
    started = time.perf_counter()
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            reset_num_timesteps=manifest is None,
            callback=_checkpoint_callback(run_dir, int(config.get("checkpoint_freq", 100_000)), eval_env),
            progress_bar=not args.no_progress_bar,
            tb_log_name="ppo",
        )
    elapsed = time.perf_counter() - started
    vec_normalize = venv if isinstance(venv, VecNormalize) else None
    save_checkpoint(model, run_dir, vec_normalize)
    record_evaluation(run_dir, model, eval_env, vec_normalize)
    _atomic_save_model(model, run_dir / "model.zip")
    if vec_normalize is not None:
        _atomic_save_normalization(vec_normalize, run_dir / "vecnormalize.pkl")
    with open(run_dir / "training_time.txt", "a") as fh:
        fh.write(f"{int(model.num_timesteps)} steps, {elapsed:.1f} s this invocation\n")
    print(f"trained {args.env} to {model.num_timesteps} steps in {elapsed:.1f} s; run folder {run_dir}")
    return run_dir


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        train(args)
    except ConfigError as exc:
        parser.exit(2, f"train.py: error: {exc}\n")
    return 0
