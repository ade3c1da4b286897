"""A trained PPO agent as an evaluation method (``ppo``), with SB3's predictor shape.

:class:`PPOPolicy` loads a model and, if present, its VecNormalize statistics, and acts on raw
environment observations, so the one harness scores it exactly as it scores the reference
controllers. :func:`shipped_policy` (the ``orbit_env.methods`` entry point named ``ppo``) loads the
model shipped in ``agents/models/`` for a scenario.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from orbit_env import ENV_IDS, Scenario

MODELS_DIR = Path(__file__).with_name("models")


class ModelLoadError(ValueError):
    """A model or statistics file that is missing or cannot be read."""


def _run_folder_name(env_id: str) -> str:
    return env_id.replace("/", "__")


class PPOPolicy:
    """A stable-baselines3 PPO model (+ observation normalization) acting like a controller.

    Args:
        model_path: the model's ``.zip``.
        feature_scenario: the scenario whose error features (agents.features) the model was
            trained with, or None if it was trained on the plain observation.
        vecnormalize_path: the VecNormalize pickle saved beside it, or None.
        control_step: the control step (s) the agent was trained with; the harness flies the
            scenario on that grid.
        predicted_miss: whether the features include the coasted errors at t_f
            (``error_features(..., predicted=True)``).
        action_mode: how the model's outputs map to the environment's action
            (``agents.wrappers.ACTION_MODES``); ``predict`` returns environment actions.
    """

    name = "ppo"

    def __init__(
        self,
        model_path: str | Path,
        vecnormalize_path: str | Path | None = None,
        *,
        control_step: float | None = None,
        feature_scenario: Scenario | None = None,
        predicted_miss: bool = False,
        action_mode: str = "cartesian",
    ):
        from stable_baselines3 import PPO

        model_path = Path(model_path)
        if not model_path.is_file():
            raise ModelLoadError(f"no model file at {model_path}")
        try:
            # The schedules are only needed to train on: acting must not depend on unpickling them.
            self.model = PPO.load(model_path, device="cpu",
                                  custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})
        except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError, OSError, pickle.UnpicklingError) as exc:
            raise ModelLoadError(f"cannot load the PPO model {model_path}: {exc}") from exc
        self.normalization = None
        if vecnormalize_path is not None:
            path = Path(vecnormalize_path)
            if not path.is_file():
                raise ModelLoadError(f"no normalization statistics at {path}")
            try:
                with open(path, "rb") as fh:
                    self.normalization = pickle.load(fh)
                self.normalization.training = False
            except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
                raise ModelLoadError(f"cannot load normalization statistics {path}: {exc}") from exc
        self.control_step = control_step
        # A model trained with agents.features.ErrorFeatures needs them at evaluation too.
        self.feature_scenario = feature_scenario
        self.predicted_miss = bool(predicted_miss)
        from agents.wrappers import ACTION_MODES

        if action_mode not in ACTION_MODES:
            raise ModelLoadError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.action_mode = action_mode
        if self.feature_scenario is not None:
            from orbit_env import ObservationScale

            self._feature_scale = ObservationScale.for_scenario(feature_scenario)

    @classmethod
    def from_run_folder(cls, folder: str | Path, scenario: Scenario, *, best: bool = False) -> "PPOPolicy":
        """The final model of a ``train.py`` run folder (or, with ``best``, its ``best/`` one),
        set up as it was trained for ``scenario``."""
        folder = Path(folder)
        config = _trained_config(folder)
        models = folder / "best" if best else folder
        norm = models / "vecnormalize.pkl"
        step = (config.get("env_kwargs") or {}).get("control_step")
        flown = scenario.replace(control_step=step) if step else scenario
        return cls(models / "model.zip", norm if norm.is_file() else None, control_step=step,
                   feature_scenario=flown if config.get("error_features") else None,
                   predicted_miss=bool(config.get("predicted_miss_features", False)),
                   action_mode=str(config.get("action_mode", "cartesian")))

    def predict(self, observation, state: Any = None, episode_start=None, deterministic: bool = True):
        """Action(s) for raw observation(s) of shape (12,) or (n, 12)."""
        obs = np.asarray(observation, dtype=np.float32)
        if self.feature_scenario is not None:
            from agents.features import error_features

            obs = np.concatenate([obs, error_features(obs, self._feature_scale, self.feature_scenario,
                                                    predicted=self.predicted_miss)], axis=-1)
        if self.normalization is not None and self.normalization.norm_obs:
            obs = self.normalization.normalize_obs(obs)
        action, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        if self.action_mode == "throttle_steering":
            from agents.wrappers import throttle_steering_to_thrust

            action = throttle_steering_to_thrust(action)
        return action, state


def shipped_model_dir(scenario_id: str) -> Path:
    """Where the shipped model for a scenario id lives."""
    if scenario_id not in ENV_IDS:
        raise ModelLoadError(f"no Gymnasium id for scenario {scenario_id!r}")
    return MODELS_DIR / _run_folder_name(ENV_IDS[scenario_id])


def _trained_config(folder: Path) -> dict:
    import yaml

    config_path = folder / "config.yml"
    if not config_path.is_file():
        return {}
    return yaml.safe_load(config_path.read_text()) or {}


def _trained_control_step(folder: Path) -> float | None:
    return (_trained_config(folder).get("env_kwargs") or {}).get("control_step")


class shipped_policy:  # noqa: N801  (a factory that the harness calls like a class)
    """The ``ppo`` method: ``shipped_policy(scenario)`` loads the shipped model for it."""

    name = "ppo"

    @classmethod
    def scenario_for_protocol(cls, scenario: Scenario, protocol: str) -> Scenario:
        # The agent acts on the grid it was trained on; ΔV and the success criterion are the same.
        step = _trained_control_step(shipped_model_dir(scenario.name))
        return scenario.replace(control_step=step) if step else scenario

    def __new__(cls, scenario: Scenario) -> PPOPolicy:
        name = scenario if isinstance(scenario, str) else scenario.name  # a Scenario or a family
        folder = shipped_model_dir(name)
        if not (folder / "model.zip").is_file():
            expected = (folder / "model.zip").relative_to(MODELS_DIR.parents[1])
            raise ModelLoadError(f"no shipped PPO model for {name!r} (expected {expected}); "
                                 "train one with python train.py, see the README")
        return PPOPolicy.from_run_folder(folder, scenario)
