"""Train PPO (stable-baselines3) on an orbit-env scenario, with atomic checkpoints and resume.

``python train.py --env ID --timesteps N --seed S --n-envs K --log-dir DIR [--resume | --trained-agent PATH]``.

A run folder (``--log-dir``) holds everything needed to understand and continue the run:

* ``config.yml``: the environment id, the seed, the effective hyperparameters (YAML entry for the
  id plus overrides) and ``trained_on``, what the policy learns to fly (agents.provenance: the
  scenario's or family's physics fields and fingerprint, the control step);
* ``command.txt``: the exact command line, one line per invocation (resumes append);
* ``checkpoints/``: ``step_<n>.zip`` and ``step_<n>_vecnormalize.npz`` every ``checkpoint_freq``
  steps, and ``latest.json`` naming the newest complete pair (with the wall time spent training
  up to it); each file is written to a temporary name and renamed, so a run killed mid-write
  never leaves a truncated checkpoint behind;
* ``evaluations.csv``: at every checkpoint, one deterministic episode on the scenario (no
  shaping): delta-V, terminal errors, success; one row per step count;
* ``best/``: ``model.zip``, ``vecnormalize.npz`` and ``evaluation.json`` of the best of those
  evaluations (a success beats a miss; then the lower delta-V; among misses, the lower terminal
  penalty), as SB3's EvalCallback keeps a best model;
* ``model.zip`` and ``vecnormalize.npz``: the final model and its normalization statistics (plain
  arrays: agents.archive, which reads a model folder as data, never as code);
* ``training_time.txt``: the step count and the wall time spent training, summed over every
  invocation (an interrupted or killed one counts up to its last checkpoint);
* ``tb/``: TensorBoard logs;
* ``trained_agent.json``: with ``--trained-agent``, the model (and its steps) the run started from.

A fresh run needs an empty (or new) folder. ``--resume`` continues the newest checkpoint with the
run's own environment, seed and hyperparameters; it may change only :data:`RESUME_CHANGEABLE`
(and says what it changed). ``--trained-agent PATH`` starts a fresh run from another run's model
(weights and VecNormalize statistics; a fresh optimizer), for fine-tuning, e.g. under model
error; the policy's inputs, outputs and network (:data:`TRAINED_AGENT_SHARED`) must match. Ctrl-C (SIGINT) or SIGTERM stops at the next environment step
(after the PPO update in progress, if any), saves a checkpoint and exits with status 130 and a
one-line message; the steps of the unfinished rollout are counted but not learned from. A second
Ctrl-C interrupts at once, saving nothing more.

Everything on the command line is checked before torch and stable-baselines3 are imported.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shlex
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.config import DEFAULTS, MAX_ENVS, MAX_SEED, MAX_TIMESTEPS, ConfigError, apply_overrides, check_config, hyperparameters, load_config, read_run_config
from agents.archive import STATISTICS_NAME, save_statistics, statistics_path_for
from agents.errors import ModelLoadError
from orbit_env.cli import int_in_range

CHECKPOINT_MANIFEST = "latest.json"
TRAINING_TIME = "training_time.txt"
#: Where a run started from a trained agent records which (``--trained-agent``).
TRAINED_AGENT = "trained_agent.json"
#: Hyperparameters a trained agent's run and the new run must share: they fix the policy's inputs,
#: outputs and network (the other hyperparameters may change, e.g. the environment's perturbations).
TRAINED_AGENT_SHARED = ("policy", "net_arch", "use_sde", "error_features", "predicted_miss_features", "action_mode",
                        "plan_miss_features", "residual_scale", "residual_base", "residual_deadzone", "action_deadzone",
                        "normalize_observations")
#: What ``--resume`` may change: how long to train, how fast to learn and how often to save.
#: Everything else shapes the saved model, its rollouts, normalization or reward.
RESUME_CHANGEABLE = ("n_timesteps", "learning_rate", "checkpoint_freq")
#: Exit status of a run stopped by SIGINT or SIGTERM (128 + SIGINT, as shells report Ctrl-C).
EXIT_INTERRUPTED = 130
EVALUATION_COLUMNS = ("num_timesteps", "delta_v_km_s", "position_km", "velocity_km_s", "success")


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by SIGINT / SIGTERM after saving a checkpoint (``step``, ``checkpoint``)."""

    def __init__(self, step: int, checkpoint: Path):
        super().__init__(f"interrupted at step {step}; checkpoint {checkpoint}")
        self.step = step
        self.checkpoint = checkpoint


def _atomic_write_text(path: Path, text: str) -> None:
    from orbit_env.files import write_text_atomically

    write_text_atomically(path, text, path.name)


def _atomic_save_model(model, path: Path) -> None:
    from orbit_env.files import write_atomically

    write_atomically(path, model.save, path.name)


def _scenario_of(env_id: str, env_kwargs: dict[str, Any]):
    """The scenario (id) ``gym.make(env_id, **env_kwargs)`` flies: the id's registered one, or env_kwargs'."""
    import gymnasium as gym

    import orbit_env  # noqa: F401  (registers the ids)

    return env_kwargs.get("scenario", gym.spec(env_id).kwargs.get("scenario", "paper-leo"))


def make_vec_env(env_id: str, config: dict[str, Any], n_envs: int, seed: int, *, render_mode: str | None = None):
    """``n_envs`` copies with the config's shaping, features and action mode, in a VecNormalize if configured.

    With ``vec_env: dummy`` (the default) a DummyVecEnv of Monitor-wrapped single environments,
    each in the per-copy wrappers; with ``vec_env: batched`` one :class:`agents.vec_env.OrbitVecEnv`
    in :class:`agents.batched_wrappers.BatchedLearningAids` (the same numbers, computed on arrays;
    ``render_mode`` "human" falls back to the DummyVecEnv).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    if config.get("vec_env", "dummy") == "batched" and render_mode in (None, "rgb_array"):
        from agents.batched_wrappers import batched_training_env

        venv = batched_training_env(_scenario_of(env_id, dict(config.get("env_kwargs", {}))), config, n_envs,
                                    render_mode=render_mode)
        venv.seed(seed)
        return _normalized(venv, config)

    def factory(rank: int):
        def build():
            env = make_env(env_id, config, shaping=True, monitor=True, render_mode=render_mode)
            env.reset(seed=seed + rank)
            return env

        return build

    venv = DummyVecEnv([factory(rank) for rank in range(n_envs)])
    venv.seed(seed)
    return _normalized(venv, config)


def make_env(env_id: str, config: dict[str, Any], *, shaping: bool = True, monitor: bool = False,
             render_mode: str | None = None):
    """One environment as ``config`` trains on it: ``gym.make(env_id, **env_kwargs)`` in the config's
    wrappers, in this order: a Monitor (``monitor``; inside the shaping, so the episode returns it
    logs are the environment's own), the potential-based shaping (with ``shaping`` and a nonzero
    ``shaping_weight``), the error features, the action mapping (throttle-steering or the floor residual).

    The one wrapper stack of the per-copy training envs (:func:`make_vec_env`) and of
    :func:`agents.load`; :class:`agents.ppo.PPOPolicy` applies the same features and action mapping
    to a plain environment's observations.
    """
    import gymnasium as gym

    import orbit_env  # noqa: F401  (registers the ids)
    from agents.features import ErrorFeatures
    from agents.wrappers import (DeadzoneActions, FloorResidualActions, TargetDistanceShaping, ThrottleSteeringActions,
                                 residual_options)

    env_kwargs = dict(config.get("env_kwargs", {}))
    if render_mode is not None:
        env_kwargs["render_mode"] = render_mode
    env = gym.make(env_id, **env_kwargs)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, info_keywords=("success", "delta_v"))
    weight = float(config.get("shaping_weight", 0.0))
    if shaping and weight:
        env = TargetDistanceShaping(env, weight=weight, gamma=float(config.get("gamma", 0.99)),
                                    towards=str(config.get("shaping_towards", "target")),
                                    scale=str(config.get("shaping_scale", "linear")))
    if config.get("error_features", False):
        env = ErrorFeatures(env, predicted=bool(config.get("predicted_miss_features", False)),
                            plan=bool(config.get("plan_miss_features", False)))
    action_mode = str(config.get("action_mode", "cartesian"))
    if action_mode == "throttle_steering":
        env = ThrottleSteeringActions(env)
    elif action_mode == "floor_residual":
        env = FloorResidualActions(env, **residual_options(config))
    elif float(config.get("action_deadzone", 0.0)):
        env = DeadzoneActions(env, float(config["action_deadzone"]))
    return env


def _normalized(venv, config: dict[str, Any]):
    """``venv`` in a VecNormalize when the config normalizes observations or rewards (its
    compiled form :class:`agents.normalization.BatchedVecNormalize`: the same numbers, faster)."""
    from agents.normalization import BatchedVecNormalize

    if config.get("normalize_observations", False) or config.get("normalize_rewards", False):
        venv = BatchedVecNormalize(
            venv,
            norm_obs=bool(config.get("normalize_observations", False)),
            norm_reward=bool(config.get("normalize_rewards", False)),
            gamma=float(config.get("gamma", 0.99)),
        )
    return venv


@dataclass
class EvaluationTask:
    """What the checkpoint evaluations fly: one deterministic episode of ``scenario`` (for a family,
    its member of ``reset(seed=0)``), the true task without shaping, through the harness; for a
    run trained under a perturbation preset, under that preset's draw of seed 0 (the task it
    trains for: a policy that has learned, say, the rising acceleration of a constant-force engine
    misses on the nominal model)."""

    scenario: Any  # orbit_env.Scenario
    config: dict[str, Any]
    trained_on: Any  # agents.provenance.TrainedOn

    @property
    def perturbations(self) -> str | None:
        preset = dict(self.config.get("env_kwargs", {})).get("perturbations")
        return None if preset in (None, "none") else preset

    @classmethod
    def for_run(cls, env_id: str, config: dict[str, Any], trained_on) -> "EvaluationTask":
        import gymnasium as gym

        import orbit_env  # noqa: F401  (registers the ids)

        env = gym.make(env_id, **dict(config.get("env_kwargs", {})))
        try:
            env.reset(seed=0)
            scenario = env.unwrapped.scenario
        finally:
            env.close()
        return cls(scenario, config, trained_on)


def evaluate_model(model, task: EvaluationTask, vec_normalize) -> dict[str, Any]:
    """One deterministic episode: delta-V (km/s), terminal errors (km, km/s), success, penalty.

    Flown by :func:`baselines.harness.run_episode` with the model as a
    :class:`agents.ppo.PPOPolicy`, exactly as ``orbit-env evaluate`` scores a trained model.
    """
    from agents.ppo import PPOPolicy, policy_options
    from baselines.harness import run_episode
    from orbit_env.scenarios import terminal_penalty

    policy = PPOPolicy.from_model(model, vec_normalize, **policy_options(task.config, task.trained_on, task.scenario))
    env = None
    if task.perturbations is not None:
        from orbit_env.perturbations import PerturbedOrbitTransferEnv

        env = PerturbedOrbitTransferEnv(task.scenario, perturbations=task.perturbations)
    episode = run_episode(policy, task.scenario, env=env, seed=0)
    error, scenario = episode.terminal_error, task.scenario
    return {
        "num_timesteps": int(model.num_timesteps),
        "delta_v_km_s": float(episode.delta_v_km_s),
        "position_km": float(error["position_km"]),
        "velocity_km_s": float(error["velocity_km_s"]),
        "success": bool(episode.success),
        "terminal_penalty": terminal_penalty(error["position_km"], error["velocity_km_s"],
                                             scenario.position_tolerance, scenario.velocity_tolerance),
    }


def _better(candidate: dict, best: dict | None) -> bool:
    if best is None or candidate["success"] != best["success"]:
        return best is None or candidate["success"]
    key = "delta_v_km_s" if candidate["success"] else "terminal_penalty"
    return candidate[key] < best[key]


def evaluated_steps(run_dir: Path) -> set[int]:
    """The step counts ``evaluations.csv`` already has a row for."""
    table = Path(run_dir) / "evaluations.csv"
    if not table.exists():
        return set()
    steps = set()
    for line in table.read_text().splitlines()[1:]:
        head = line.split(",", 1)[0]
        if head.isdigit():
            steps.add(int(head))
    return steps


def record_evaluation(run_dir: Path, model, task: EvaluationTask, vec_normalize,
                      wall_time_s: float | None = None) -> dict[str, Any] | None:
    """Evaluate, append to ``evaluations.csv`` and keep ``best/`` up to date (atomically).

    One row per step count: a step already evaluated is not evaluated again (returns None).
    """
    if int(model.num_timesteps) in evaluated_steps(run_dir):
        return None
    result = evaluate_model(model, task, vec_normalize)
    if wall_time_s is not None:
        result["wall_time_s"] = round(float(wall_time_s), 1)
    table = run_dir / "evaluations.csv"
    new = not table.exists()
    with open(table, "a") as fh:
        if new:
            fh.write(",".join(EVALUATION_COLUMNS) + "\n")
        fh.write(",".join(str(result[c]) for c in EVALUATION_COLUMNS) + "\n")
    best_dir = run_dir / "best"
    best_file = best_dir / "evaluation.json"
    best = json.loads(best_file.read_text()) if best_file.exists() else None
    if _better(result, best):
        best_dir.mkdir(parents=True, exist_ok=True)
        _atomic_save_model(model, best_dir / "model.zip")
        if vec_normalize is not None:
            save_statistics(vec_normalize, best_dir / STATISTICS_NAME)
        _atomic_write_text(best_file, json.dumps(result, indent=1))
    return result


class WallClock:
    """Seconds spent training, over every invocation of a run: ``base`` from before, plus now."""

    def __init__(self, base: float = 0.0):
        self.base = float(base)
        self._start: float | None = None

    def start(self) -> None:
        self._start = time.perf_counter()

    def total(self) -> float:
        return self.base + (time.perf_counter() - self._start if self._start is not None else 0.0)


def _checkpoint_callback(run_dir: Path, every: int, task: EvaluationTask | None = None,
                         clock: WallClock | None = None):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    if not (isinstance(every, int) and every >= 1):
        raise ConfigError(f"checkpoint_freq must be an integer >= 1, got {every!r}")

    class AtomicCheckpoint(BaseCallback):
        """Every ``every`` steps: model, normalization statistics, then the manifest, atomically."""

        def __init__(self):
            super().__init__()
            self._next = None

        def _on_training_start(self) -> None:
            self._next = (self.model.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self._next:
                vec_normalize = self.training_env if isinstance(self.training_env, VecNormalize) else None
                seconds = clock.total() if clock is not None else None
                save_checkpoint(self.model, run_dir, vec_normalize, wall_time_s=seconds)
                if task is not None:
                    record_evaluation(run_dir, self.model, task, vec_normalize, wall_time_s=seconds)
                self._next = (self.num_timesteps // every + 1) * every
            return True

    return AtomicCheckpoint()


def _progress_bar_callback(total: int):
    """A progress bar of the run's absolute step count (SB3's counts only this invocation's)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class AbsoluteProgressBar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=self.model.num_timesteps, unit="step", dynamic_ncols=True)

        def _on_step(self) -> bool:
            step = self.model.num_timesteps
            if step > self.bar.total:  # PPO finishes its last rollout past n_timesteps
                self.bar.total = step
            self.bar.update(step - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return AbsoluteProgressBar()


class StopRequest:
    """Turns the first SIGINT / SIGTERM into a request to stop at the next environment step.

    The previous handlers come back at once, so a second Ctrl-C interrupts immediately.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        self.signal = signum
        self._restore()

    def _restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}

    @contextlib.contextmanager
    def installed(self):
        # Signal handlers can be set from the main thread only; elsewhere Ctrl-C is not ours.
        if threading.current_thread() is threading.main_thread():
            self._previous = {signum: signal.signal(signum, self._handle) for signum in self.SIGNALS}
        try:
            yield self
        finally:
            self._restore()

    def callback(self):
        from stable_baselines3.common.callbacks import BaseCallback

        request = self

        class StopOnSignal(BaseCallback):
            def _on_step(self) -> bool:
                return request.signal is None

        return StopOnSignal()


def save_checkpoint(model, run_dir: Path, vec_normalize, wall_time_s: float | None = None) -> Path:
    """Write ``step_<n>.zip`` (+ normalization), then point ``latest.json`` at them; with
    ``wall_time_s`` (the run's training time so far), also rewrite ``training_time.txt``."""
    folder = run_dir / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    model_path = folder / f"step_{steps}.zip"
    _atomic_save_model(model, model_path)
    manifest: dict[str, Any] = {"num_timesteps": steps, "model": model_path.name, "vecnormalize": None}
    if vec_normalize is not None:
        norm_path = statistics_path_for(model_path)
        save_statistics(vec_normalize, norm_path)
        manifest["vecnormalize"] = norm_path.name
    if wall_time_s is not None:
        manifest["wall_time_s"] = round(float(wall_time_s), 3)
    _atomic_write_text(folder / CHECKPOINT_MANIFEST, json.dumps(manifest))
    if wall_time_s is not None:
        _atomic_write_text(run_dir / TRAINING_TIME, f"{steps} steps, {wall_time_s:.1f} s in total\n")
    return model_path


def latest_checkpoint(run_dir: Path) -> dict | None:
    """The manifest of the newest complete checkpoint in ``run_dir``, or None."""
    path = run_dir / "checkpoints" / CHECKPOINT_MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
        steps, model, statistics = manifest["num_timesteps"], manifest["model"], manifest.get("vecnormalize")
        wall = manifest.get("wall_time_s", 0.0)
        if not (isinstance(steps, int) and 0 <= steps <= MAX_TIMESTEPS and isinstance(model, str)
                and (statistics is None or isinstance(statistics, str))
                and isinstance(wall, (int, float)) and math.isfinite(wall) and wall >= 0):
            raise ValueError("num_timesteps must be a whole number in range, model and vecnormalize file names, "
                             "wall_time_s a finite number >= 0")
    except (ValueError, KeyError, TypeError, OverflowError, AttributeError) as exc:
        raise ConfigError(f"corrupt checkpoint manifest {path}: {str(exc)[:200]}") from None
    return manifest


def read_training_time(run_dir: Path) -> tuple[int, float]:
    """(step count, seconds spent training over all invocations) from ``training_time.txt``.

    Reads both formats: one ``N steps, S s in total`` line, and the older one line per completed
    invocation (``N steps, S s this invocation``), summed.
    """
    path = Path(run_dir) / TRAINING_TIME
    steps, seconds = 0, 0.0
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}") from exc
    for line in lines:
        count, sep, rest = line.partition(" steps, ")
        value = rest.split(" s", 1)[0]
        try:
            steps, this = int(count), float(value)
        except ValueError:
            raise ConfigError(f"{path}: cannot read the line {line!r}") from None
        if not sep:
            raise ConfigError(f"{path}: cannot read the line {line!r}")
        seconds = this if "in total" in rest else seconds + this
    return steps, seconds


# -- the command line ------------------------------------------------------------------------------

def check_log_dir(path: str) -> None:
    """Raise :class:`ConfigError` unless ``path`` is a folder that exists or can be made here: its
    nearest existing ancestor a writable folder (not a file, not /proc or another read-only place)."""
    target = Path(path)
    if not str(path).strip():
        raise ConfigError("--log-dir: the path is empty")
    try:
        if target.is_symlink() and not target.exists():
            raise ConfigError(f"--log-dir {path!r}: a link to nothing (or a loop)")
        if target.exists() and not target.is_dir():
            raise ConfigError(f"--log-dir {path!r}: exists and is not a folder")
        existing = next((p for p in (target, *target.parents) if p.exists()), Path("."))
    except OSError as exc:  # a name too long, a loop
        raise ConfigError(f"--log-dir {path[:100]!r}: {exc.strerror or exc}") from None
    if not existing.is_dir():
        raise ConfigError(f"--log-dir {path!r}: {str(existing)!r} is a file, so no folder can be made under it")
    if not os.access(existing, os.W_OK | os.X_OK) or str(existing.resolve()).startswith(("/proc", "/sys")):
        raise ConfigError(f"--log-dir {path!r}: {str(existing)!r} is not writable")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="train.py",
        description="Train PPO (stable-baselines3) on an orbit-env scenario. Hyperparameters come "
                    "from agents/hyperparams/ppo.yml keyed by --env; options here override them.",
    )
    parser.add_argument("--env", metavar="ID",
                        help="Gymnasium id, e.g. orbit_env/PaperLEO-v0 or orbit_env/PaperGEO-v0 (required, "
                             "except with --resume, which takes the run's)")
    parser.add_argument("--timesteps", type=int_in_range(1, MAX_TIMESTEPS),
                        help="total environment steps to train for (default: the YAML's n_timesteps)")
    parser.add_argument("--seed", type=int_in_range(0, MAX_SEED),
                        help="random seed of the envs and the policy (default 0; --resume keeps the run's)")
    parser.add_argument("--n-envs", type=int_in_range(1, MAX_ENVS), help="number of environment copies (default: the YAML's n_envs)")
    parser.add_argument("--log-dir", required=True, metavar="DIR",
                        help="the run folder: config, command, checkpoints, model, statistics, TensorBoard logs")
    parser.add_argument("--resume", action="store_true",
                        help="continue from the newest checkpoint in --log-dir, keeping the step count, "
                             "normalization, seed and hyperparameters (only "
                             f"{', '.join(RESUME_CHANGEABLE)} may change)")
    parser.add_argument("--config", metavar="YAML", help="hyperparameter file (default agents/hyperparams/ppo.yml)")
    parser.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE",
                        help="overrides of the YAML entry, e.g. learning_rate=1e-4 n_steps=256")
    parser.add_argument("--checkpoint-freq", type=int_in_range(1, MAX_TIMESTEPS),
                        help="steps between checkpoints (default: the YAML's checkpoint_freq)")
    parser.add_argument("--torch-threads", type=int_in_range(1, 256), default=1,
                        help="torch CPU threads (default 1: small MLPs train faster with one on 2 cores)")
    parser.add_argument("--no-progress-bar", action="store_true", help="do not show the progress bar")
    parser.add_argument("--trained-agent", metavar="PATH",
                        help="start a new run from a trained model's weights and observation statistics "
                             "(rl-baselines3-zoo's option): a run folder, its best/ folder or a checkpoint .zip; "
                             "its run must share " + ", ".join(TRAINED_AGENT_SHARED) + "; the rest (learning "
                             "rate, steps, env_kwargs such as perturbations) comes from this run's config")
    sweep = parser.add_argument_group(
        "sweeps on Ray Tune (the scale extra)",
        "--seeds and/or --sweep train one run folder per (grid point, seed) under --log-dir as Ray Tune "
        "trials, then write the seed tables to --log-dir/report.md; --resume continues a killed sweep")
    sweep.add_argument("--seeds", metavar="LIST",
                       help="seeds to train, e.g. 0-4 or 0,2,7: one trial each, in DIR/seed<k>/")
    sweep.add_argument("--sweep", nargs="+", default=None, metavar="KEY=V1,V2",
                       help="a grid over hyperparameters, e.g. learning_rate=1e-4,3e-4 n_envs=256,512: every "
                            "combination x every seed, in DIR/<key>-<value>_.../seed<k>/")
    sweep.add_argument("--cpus-per-trial", type=int_in_range(1, 256), default=1,
                       help="CPUs Ray reserves for each trial (default 1; with --torch-threads 1, one trial per core)")
    sweep.add_argument("--ray-address", metavar="ADDRESS",
                       help="run the trials on the Ray cluster at ADDRESS (default: RAY_ADDRESS if set, else a "
                            "local instance on this machine's cores)")
    return parser


def check_env_id(env_id: str) -> None:
    """Raise :class:`ConfigError` unless ``env_id`` is a registered orbit_env id (no torch needed)."""
    import difflib

    import gymnasium as gym

    import orbit_env  # noqa: F401  (registers the ids)

    known = sorted(name for name in gym.registry if name.startswith("orbit_env/"))
    if env_id not in known:
        close = difflib.get_close_matches(env_id, known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown environment id {env_id!r}{hint} (known: {', '.join(known)})")


@dataclass
class RunPlan:
    """Everything a training needs, checked before the heavy imports (:func:`plan_run`)."""

    run_dir: Path
    env_id: str
    seed: int
    config: dict[str, Any]
    trained_on: Any  # agents.provenance.TrainedOn
    manifest: dict | None = None
    trained_agent: tuple | None = None  # (path, model .zip, statistics or None) of --trained-agent, resolved
    trained_agent_record: dict | None = None  # what trained_agent.json records, once loaded
    changes: list[str] = field(default_factory=list)
    torch_threads: int = 1
    progress_bar: bool = True
    command: str | None = None  # what command.txt records (default: this process's command line)

    @property
    def resume(self) -> bool:
        return self.manifest is not None


def _with_flags(config: dict[str, Any], args: argparse.Namespace, where: str) -> dict[str, Any]:
    out = dict(config)
    for flag, key in (("timesteps", "n_timesteps"), ("n_envs", "n_envs"), ("checkpoint_freq", "checkpoint_freq")):
        if getattr(args, flag, None) is not None:
            out[key] = getattr(args, flag)
    if "n_timesteps" not in out:
        raise ConfigError(f"{where}: no n_timesteps: give --timesteps or set n_timesteps")
    return check_config(out, where)


def _trained_on(env_id: str, config: dict[str, Any]):
    from gymnasium.error import Error as GymnasiumError

    from agents.provenance import trained_on_for_env

    try:
        return trained_on_for_env(env_id, config.get("env_kwargs"))
    except (ValueError, TypeError, GymnasiumError) as exc:
        raise ConfigError(f"{env_id} with env_kwargs {config.get('env_kwargs', {})!r} does not build: {exc}") from exc


def _plan_fresh(args: argparse.Namespace, run_dir: Path) -> RunPlan:
    if args.env is None:
        raise ConfigError("--env is required for a new run (--resume takes the run's own)")
    check_env_id(args.env)
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        held = sorted(p.name for p in run_dir.iterdir())[:6] if run_dir.is_dir() else []
        raise ConfigError(f"the run folder {run_dir} is not empty (it holds {', '.join(held) or 'a file'}); "
                          "--resume continues the run in it, or pick another --log-dir for a new run")
    config = apply_overrides(load_config(args.env, args.config), args.hyperparams)
    config = _with_flags(config, args, "the run's hyperparameters")
    agent = _trained_agent(args.trained_agent, config) if getattr(args, "trained_agent", None) else None
    trained_on = _trained_on(args.env, config)
    from agents.config import floor_aids

    aids = floor_aids(config)
    if aids and trained_on.kind == "family" and not config.get("train_members"):
        raise ConfigError(f"{aids[0]} needs a single scenario or a finite training set, and {args.env} is the family "
                          f"{trained_on.name!r}: the aids fly along each member's floor, solved before training; "
                          "set train_members (e.g. --hyperparams train_members=32)")
    if config.get("train_members") and trained_on.kind != "family":
        raise ConfigError(f"train_members draws a family's members, and {args.env} is a single scenario")
    return RunPlan(run_dir, args.env, 0 if args.seed is None else args.seed, config, trained_on, trained_agent=agent)


def _trained_agent(path: str, config: dict[str, Any]) -> tuple:
    """``--trained-agent PATH`` checked against the new run's config: (path, model, statistics)."""
    from agents.loading import model_files
    from agents.archive import check_model_archive

    try:
        folder, model, statistics = model_files(path)
        check_model_archive(model)
    except ModelLoadError as exc:
        raise ConfigError(f"--trained-agent: {exc}") from None
    source = hyperparameters(read_run_config(folder))
    differ = [f"{key} {source.get(key, DEFAULTS.get(key))!r} there, {config.get(key, DEFAULTS.get(key))!r} here"
              for key in TRAINED_AGENT_SHARED
              if source.get(key, DEFAULTS.get(key)) != config.get(key, DEFAULTS.get(key))]
    if differ:
        raise ConfigError(f"--trained-agent {path!r}: its run must share {', '.join(TRAINED_AGENT_SHARED)} with this "
                          f"one (the policy's inputs, outputs and network); {'; '.join(differ)}")
    if config.get("normalize_observations") and statistics is None:
        raise ConfigError(f"--trained-agent {path!r}: no observation statistics beside {model}, but the run "
                          "normalizes observations")
    return str(Path(path).resolve()), model.resolve(), None if statistics is None else statistics.resolve()


def _plan_resume(args: argparse.Namespace, run_dir: Path) -> RunPlan:
    from agents.provenance import TrainedOn

    manifest = latest_checkpoint(run_dir)
    if manifest is None:
        raise ConfigError(f"--resume: no checkpoint in {run_dir / 'checkpoints'}")
    from agents.archive import check_model_archive

    check_model_archive(run_dir / "checkpoints" / str(manifest["model"]))
    run = read_run_config(run_dir)
    env_id, seed = run["env_id"], run["seed"]
    if args.env is not None and args.env != env_id:
        raise ConfigError(f"--resume: {run_dir} is a run of {env_id}, not of {args.env}; a resumed run keeps its "
                          "environment (drop --env, or start a new run in another --log-dir)")
    if args.seed is not None and args.seed != seed:
        raise ConfigError(f"--resume: {run_dir} was started with --seed {seed}, not {args.seed}; a resumed run keeps "
                          "its seed (drop --seed, or start a new run in another --log-dir)")
    check_env_id(env_id)
    old = hyperparameters(run)
    new = load_config(env_id, args.config) if args.config else dict(old)
    new = _with_flags(apply_overrides(new, args.hyperparams), args, "--resume")
    changed = sorted(key for key in set(old) | set(new)
                     if old.get(key, DEFAULTS.get(key)) != new.get(key, DEFAULTS.get(key)))
    refused = [key for key in changed if key not in RESUME_CHANGEABLE]
    if refused:
        listed = "; ".join(f"{key} {old.get(key, DEFAULTS.get(key))!r} -> {new.get(key, DEFAULTS.get(key))!r}"
                           for key in refused)
        raise ConfigError(f"--resume cannot change {listed}: the saved model, its rollouts, normalization or reward "
                          f"depend on them. --resume may change only {', '.join(RESUME_CHANGEABLE)}; start a new "
                          "run in another --log-dir to change the others")
    changes = [f"{key} {old.get(key, DEFAULTS.get(key))!r} -> {new[key]!r}" for key in changed]
    current = _trained_on(env_id, new)
    if "trained_on" in run:
        try:
            recorded = TrainedOn.from_dict(run["trained_on"], str(run_dir / "config.yml"))
        except ModelLoadError as exc:
            raise ConfigError(str(exc)) from exc
        if recorded != current:
            raise ConfigError(f"--resume: {run_dir} was trained on {recorded.describe()}; {env_id} now builds "
                              f"{current.describe()}: the registered scenario has changed since the run started, "
                              "so its model would continue on another problem")
    return RunPlan(run_dir, env_id, seed, new, current, manifest=manifest, changes=changes)


def plan_run(args: argparse.Namespace) -> RunPlan:
    """Check the command line, the hyperparameters and the run folder; no torch or SB3 import."""
    run_dir = Path(args.log_dir)
    if args.resume and getattr(args, "trained_agent", None):
        raise ConfigError("--trained-agent starts a new run; --resume continues one from its own checkpoint")
    plan = _plan_resume(args, run_dir) if args.resume else _plan_fresh(args, run_dir)
    plan.torch_threads = args.torch_threads
    plan.progress_bar = not args.no_progress_bar
    return plan


def _resume_seed(seed: int, step: int) -> int:
    """The seed a run resumed at ``step`` reseeds with: the run's seed, but not its first draws again."""
    import numpy as np

    return int(np.random.SeedSequence([seed, step]).generate_state(1)[0] & 0x7FFFFFFF)


def _resumed_model(plan: RunPlan, n_envs: int, clock: WallClock):
    """The checkpointed model and its environments (normalization restored), reseeded; sets the clock's past."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.archive import read_model, read_statistics
    from agents.normalization import compiled_normalization

    run_dir, config = plan.run_dir, plan.config
    folder, manifest = run_dir / "checkpoints", plan.manifest
    step = int(manifest["num_timesteps"])
    if "wall_time_s" in manifest:
        clock.base = float(manifest["wall_time_s"])
    elif (run_dir / TRAINING_TIME).exists():
        clock.base = read_training_time(run_dir)[1]  # older runs: their completed invocations
    seed = _resume_seed(plan.seed, step)
    venv = make_vec_env(plan.env_id, config, n_envs, seed)
    if manifest.get("vecnormalize"):
        statistics = read_statistics(folder / manifest["vecnormalize"],
                                     venv.venv if isinstance(venv, VecNormalize) else venv)
        statistics.training = True
        venv = compiled_normalization(statistics)
    model = read_model(folder / manifest["model"], config, venv, tensorboard_log=str(run_dir / "tb"))
    model.set_random_seed(seed)
    print(f"resuming {run_dir} from step {model.num_timesteps}")
    for change in plan.changes:
        print(f"--resume: {change}")
    return model, venv


def _new_model(plan: RunPlan, n_envs: int):
    """A fresh PPO model on new environments, as the config says."""
    from agents.archive import build_ppo

    run_dir, config = plan.run_dir, plan.config
    venv = make_vec_env(plan.env_id, config, n_envs, plan.seed)
    model = build_ppo(config, venv, seed=plan.seed, tensorboard_log=str(run_dir / "tb"))
    if str(config.get("action_mode", "cartesian")) == "floor_residual":
        zero_residual(model)
    if plan.trained_agent is not None:
        _start_from_trained_agent(plan, model, venv)
    return model, venv


def zero_residual(model) -> None:
    """Set the policy's action mean to exactly 0 for every observation (a zeroed output layer).

    With ``action_mode: floor_residual`` the untrained deterministic policy then flies the floor
    itself; SB3's own initialization (orthogonal, gain 0.01) leaves a mean of ~0.01-0.05, which
    held over an episode misses paper-leo by tens of km before learning starts. The layer's
    weights still get gradients (the hidden activations times the advantage), so learning starts
    there; the rest of the network follows once they are nonzero (Silver et al. 2018).
    """
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()


def _start_from_trained_agent(plan: RunPlan, model, venv) -> None:
    """Load ``--trained-agent``'s weights and VecNormalize statistics (observations and returns)
    into the new model; the optimizer's state starts afresh, as the new learning rate does."""
    import copy

    from stable_baselines3.common.vec_env import VecNormalize

    from agents.archive import read_model, read_statistics

    path, model_path, statistics_path = plan.trained_agent
    source = read_model(model_path, plan.config)
    try:
        model.policy.load_state_dict(source.policy.state_dict())
    except RuntimeError as exc:  # shapes that differ although the config keys agree
        raise ModelLoadError(f"--trained-agent {path!r}: its policy does not fit this run's: {exc}") from None
    if isinstance(venv, VecNormalize) and statistics_path is not None:
        statistics = read_statistics(statistics_path)
        if statistics.obs_rms.mean.shape != venv.obs_rms.mean.shape:
            raise ModelLoadError(f"--trained-agent {path!r}: its observation statistics are for shape "
                                 f"{statistics.obs_rms.mean.shape}, this run observes {venv.obs_rms.mean.shape}")
        # Both keep adapting in training.
        venv.obs_rms = copy.deepcopy(statistics.obs_rms)
        venv.ret_rms = copy.deepcopy(statistics.ret_rms)
    plan.trained_agent_record = {
        "path": str(path), "model": str(model_path), "statistics": None if statistics_path is None else str(statistics_path),
        "num_timesteps": int(source.num_timesteps)}
    print(f"starting from the trained agent {model_path} ({source.num_timesteps} steps)")


def run_training(plan: RunPlan) -> Path:
    """Run (or resume) the planned training; returns the run folder.

    Raises :class:`TrainingInterrupted` (a KeyboardInterrupt) after saving a checkpoint when
    SIGINT or SIGTERM arrives during training.
    """
    import torch
    import yaml
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(plan.torch_threads)
    run_dir, config = plan.run_dir, plan.config
    total, n_envs = int(config["n_timesteps"]), int(config.get("n_envs", DEFAULTS["n_envs"]))
    clock = WallClock()
    # The model first: a trained agent that does not fit fails before the run folder holds anything.
    model, venv = _resumed_model(plan, n_envs, clock) if plan.resume else _new_model(plan, n_envs)
    run_dir.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(run_dir / "config.yml", yaml.safe_dump(
        {"env_id": plan.env_id, "seed": plan.seed, **config, "trained_on": plan.trained_on.as_dict()}, sort_keys=False))
    with open(run_dir / "command.txt", "a") as fh:
        fh.write((plan.command or shlex.join([sys.executable, *sys.argv])) + "\n")
    if plan.trained_agent_record is not None:
        _atomic_write_text(run_dir / TRAINED_AGENT, json.dumps(plan.trained_agent_record, indent=1) + "\n")
    task = EvaluationTask.for_run(plan.env_id, config, plan.trained_on)
    from agents.config import uses_floor_plan
    from agents.floor_plan import PLAN_FILE, save_plan

    if uses_floor_plan(config) and plan.trained_on.kind == "scenario" and not (run_dir / PLAN_FILE).is_file():
        save_plan(run_dir, task.scenario)  # what flying the model later reads instead of solving again
    vec_normalize = venv if isinstance(venv, VecNormalize) else None
    if plan.resume:
        # A run killed between saving a checkpoint and evaluating it: the evaluation it missed
        # (the same numbers, the checkpoint holds the same weights and statistics).
        record_evaluation(run_dir, model, task, vec_normalize, wall_time_s=clock.base)
    remaining = total - int(model.num_timesteps)
    stop = StopRequest()
    with stop.installed():
        print(f"training {plan.env_id} from step {model.num_timesteps} to {total}; run folder {run_dir}", flush=True)
        clock.start()
        if remaining > 0:
            callbacks = [_checkpoint_callback(run_dir, int(config.get("checkpoint_freq", DEFAULTS["checkpoint_freq"])),
                                              task, clock), stop.callback()]
            if plan.progress_bar:
                callbacks.append(_progress_bar_callback(total))
            model.learn(total_timesteps=remaining, reset_num_timesteps=not plan.resume,
                        callback=CallbackList(callbacks), progress_bar=False, tb_log_name="ppo")
        seconds = clock.total()
        if stop.signal is not None:
            path = save_checkpoint(model, run_dir, vec_normalize, wall_time_s=seconds)
            raise TrainingInterrupted(int(model.num_timesteps), path)
        save_checkpoint(model, run_dir, vec_normalize, wall_time_s=seconds)
        record_evaluation(run_dir, model, task, vec_normalize, wall_time_s=seconds)
        _atomic_save_model(model, run_dir / "model.zip")
        if vec_normalize is not None:
            save_statistics(vec_normalize, run_dir / STATISTICS_NAME)
    print(f"trained {plan.env_id} to {model.num_timesteps} steps in {seconds:.1f} s in total; run folder {run_dir}")
    return run_dir


def train(args: argparse.Namespace) -> Path:
    """Run (or resume) one training from parsed arguments; returns the run folder."""
    return run_training(plan_run(args))


def _is_sweep(args: argparse.Namespace) -> bool:
    """A sweep: --seeds or --sweep given, or --resume of a folder holding a sweep."""
    from agents.sweep import SWEEP_FILE

    return args.seeds is not None or args.sweep is not None or (args.resume and (Path(args.log_dir) / SWEEP_FILE).is_file())


def _main_sweep(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from agents.sweep import plan_sweep, run_sweep
    from baselines.parallel import ParallelError, import_ray

    if args.seed is not None:
        parser.error("--seed trains one run; a sweep takes --seeds (e.g. --seeds 0-4)")
    if getattr(args, "trained_agent", None):
        parser.error("--trained-agent starts one run; sweeps do not take it (run each seed with --seed)")
    try:
        check_log_dir(args.log_dir)
        plan = plan_sweep(args)
        import_ray()
        return run_sweep(plan)
    except (ConfigError, ModelLoadError, ParallelError) as exc:
        parser.exit(2, f"train.py: error: {exc}\n")
    except OSError as exc:  # the sweep folder cannot be written
        parser.exit(2, f"train.py: error: cannot write the sweep folder {args.log_dir}: {exc.strerror or exc}\n")
    except KeyboardInterrupt:
        print(f"train.py: sweep interrupted; finished trials are kept, the others continue from their last "
              f"checkpoint with python train.py --log-dir {args.log_dir} --resume", file=sys.stderr)
        return EXIT_INTERRUPTED


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if _is_sweep(args):
        return _main_sweep(parser, args)
    if args.cpus_per_trial != 1 or args.ray_address:
        parser.error("--cpus-per-trial and --ray-address go with a sweep (--seeds / --sweep)")
    try:
        # Everything that can be wrong with the command line shows here, before torch loads.
        check_log_dir(args.log_dir)
        plan = plan_run(args)
        run_training(plan)
    except (ConfigError, ModelLoadError) as exc:
        parser.exit(2, f"train.py: error: {exc}\n")
    except TrainingInterrupted as stopped:
        print(f"train.py: interrupted at step {stopped.step}: saved {stopped.checkpoint}; continue with "
              f"python train.py --log-dir {args.log_dir} --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        # Before training started, or a second Ctrl-C while the first was being honoured.
        print(f"train.py: interrupted; nothing more was saved (checkpoints, if any, are in "
              f"{Path(args.log_dir) / 'checkpoints'})", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":
    sys.exit(main())
