"""A trained PPO agent as an evaluation method (``ppo``), with SB3's predictor shape.

:class:`PPOPolicy` loads a model and, if present, its VecNormalize statistics, and acts on raw
environment observations, so the one harness scores it exactly as it scores the reference
controllers. :func:`shipped_policy` (the ``orbit_env.methods`` entry point named ``ppo``) loads the
model shipped in ``agents/models/`` for a scenario.

A policy knows what it was trained on (:class:`agents.provenance.TrainedOn`: the scenario's
physics fingerprint or the family, and the control step) and the wrappers it needs (the run's
config), and refuses any other scenario with :class:`ScenarioMismatchError` (a
:class:`ModelLoadError`, so a ``ValueError``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from orbit_env import (ENV_IDS, OBSERVATION_NAMES, ObservationScale, Scenario, ScenarioFamily, decode_observation,
                       get_scenario)

from agents.errors import ModelLoadError, ScenarioMismatchError
from agents.provenance import TrainedOn, trained_on_from_run_config

__all__ = ["MODELS_DIR", "ModelLoadError", "PPOPolicy", "ScenarioMismatchError", "ShippedPolicies", "policy_options",
           "shipped_model_dir", "shipped_policy", "shipped_realistic_policy", "shipped_residual_policy",
           "shipped_robust_policy"]

MODELS_DIR = Path(__file__).with_name("models")
def _run_folder_name(env_id: str) -> str:
    return env_id.replace("/", "__")


def read_trained_on(folder: Path, config: dict) -> TrainedOn:
    """What the run in ``folder`` (whose read config is ``config``) was trained on: recorded in
    config.yml by ``train.py`` (every shipped model's), derived from the registry for older runs."""
    return trained_on_from_run_config(config, str(Path(folder) / "config.yml"))


def read_run(folder: str | Path) -> tuple[dict, TrainedOn]:
    """A run folder's validated config and what it was trained on (:func:`read_trained_on`);
    an unreadable config is a :class:`ModelLoadError`."""
    from agents.config import ConfigError, read_run_config

    folder = Path(folder)
    try:
        config = read_run_config(folder)
    except ConfigError as exc:
        raise ModelLoadError(str(exc)) from exc
    return config, read_trained_on(folder, config)


class PPOPolicy:
    """A stable-baselines3 PPO model (+ observation normalization) acting like a controller.

    Args:
        model_path: the model's ``.zip``.
        vecnormalize_path: the normalization statistics saved beside it (``vecnormalize.npz``), or None.
        config: the run's validated config (:func:`agents.config.read_run_config`), from which the
            network is rebuilt before the archive's tensors are loaded into it (agents.archive:
            nothing in a model folder is unpickled); None: the default network.
        control_step: the control step (s) the agent was trained with; the harness flies the
            scenario on that grid.
        feature_scenario: the scenario whose error features (agents.features) the model was
            trained with, or None if it was trained on the plain observation.
        predicted_miss: whether the features include the coasted errors at t_f
            (``error_features(..., predicted=True)``).
        plan_miss: whether they include the errors at t_f of flying the rest of the floor's plan
            (``error_features(..., plan=True)``).
        action_mode: how the model's outputs map to the environment's action
            (``agents.wrappers.ACTION_MODES``); ``predict`` returns environment actions.
        residual_scale: with ``action_mode="floor_residual"``, the steering correction's authority,
            a fraction of pi (:func:`agents.wrappers.floor_residual_to_thrust`); the plan is the floor of the
            scenario flown, on its control grid (solved when the policy is built, unless cached).
        residual_base: what the floor residual corrects (``agents.wrappers.RESIDUAL_BASES``): the
            plan's thrust, or the floor-tracking thrust from the observed state.
        trained_on: what the model was trained on; :meth:`check_scenario` tests against it.
        scenario: the scenario flown (default ``feature_scenario``).
        observation_scale: the observation scale the model was trained with, when it is not the
            flown scenario's own (a family's: the family's largest radius and longest episode);
            observations are re-encoded in it before the model sees them.

    The model's observation size must be what the features give (12, plus 4 or 8).
    """

    name = "ppo"
    #: Fly the same flight with the network's output replaced by zeros (the action mapping, the
    #: features and the base under it unchanged): what a residual policy's base does alone on the
    #: policy's own grid, the row that shows what the network adds (``ppo_residual_zeroed``).
    network_zeroed = False

    def __init__(
        self,
        model_path: str | Path,
        vecnormalize_path: str | Path | None = None,
        *,
        config: dict[str, Any] | None = None,
        control_step: float | None = None,
        feature_scenario: Scenario | None = None,
        predicted_miss: bool = False,
        plan_miss: bool = False,
        action_mode: str = "cartesian",
        residual_scale: float = 0.1,
        residual_base: str = "plan",
        residual_deadzone: float = 0.0,
        action_deadzone: float = 0.0,
        trained_on: TrainedOn | None = None,
        scenario: Scenario | None = None,
        observation_scale: ObservationScale | None = None,
    ):
        from agents.archive import read_model, read_statistics

        model_path = Path(model_path)
        model = read_model(model_path, config if config is not None else {})
        normalization = read_statistics(vecnormalize_path) if vecnormalize_path is not None else None
        self._configure(model, normalization, f"the PPO model {model_path}",
                        f"the normalization statistics {vecnormalize_path}", control_step=control_step,
                        feature_scenario=feature_scenario, predicted_miss=predicted_miss, plan_miss=plan_miss,
                        action_mode=action_mode, residual_scale=residual_scale,
                        residual_base=residual_base, residual_deadzone=residual_deadzone,
                        action_deadzone=action_deadzone, trained_on=trained_on, scenario=scenario, observation_scale=observation_scale)

    @classmethod
    def from_model(cls, model, normalization=None, **options) -> "PPOPolicy":
        """A policy around an SB3 model in memory (e.g. the one being trained) and its VecNormalize.

        ``options`` are the constructor's keywords (:func:`policy_options` gives them for a run's
        config); the statistics are read, not updated.
        """
        policy = cls.__new__(cls)
        policy._configure(model, normalization, "the PPO model", "its normalization statistics", **options)
        return policy

    def _configure(self, model, normalization, model_label: str, normalization_label: str, *,
                   control_step: float | None = None, feature_scenario: Scenario | None = None,
                   predicted_miss: bool = False, plan_miss: bool = False, action_mode: str = "cartesian",
                   residual_scale: float = 0.1, residual_base: str = "plan", residual_deadzone: float = 0.0,
                   action_deadzone: float = 0.0, trained_on: TrainedOn | None = None,
                   scenario: Scenario | None = None, observation_scale: ObservationScale | None = None) -> None:
        from agents.features import n_features
        from agents.wrappers import ACTION_MODES

        if action_mode not in ACTION_MODES:
            raise ModelLoadError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.model = model
        expected = len(OBSERVATION_NAMES) + (n_features(predicted_miss, plan_miss) if feature_scenario is not None else 0)
        shape = getattr(self.model.observation_space, "shape", None)
        if shape != (expected,):
            raise ModelLoadError(f"{model_label} takes observations of shape {shape}, but its "
                                 f"wrappers (error features: {feature_scenario is not None}, predicted miss: "
                                 f"{bool(predicted_miss)}, plan miss: {bool(plan_miss)}) give ({expected},): the config does not belong to the model")
        self.normalization = normalization
        if normalization is not None:
            mean = getattr(getattr(normalization, "obs_rms", None), "mean", None)
            if normalization.norm_obs and np.shape(mean) != (expected,):
                raise ModelLoadError(f"{normalization_label} are for observations of "
                                     f"shape {np.shape(mean)}, the model takes ({expected},)")
        self.control_step = control_step
        # A model trained with agents.features.ErrorFeatures needs them at evaluation too.
        self.feature_scenario = feature_scenario
        self.predicted_miss = bool(predicted_miss)
        self.plan_miss = bool(plan_miss)
        self.action_mode = action_mode
        self.trained_on = trained_on
        self.scenario = scenario if scenario is not None else feature_scenario
        if observation_scale is not None and self.scenario is None:
            raise ModelLoadError("observation_scale needs the scenario flown (scenario=) to re-encode its observations")
        self._flown_scale = ObservationScale.for_scenario(self.scenario) if self.scenario is not None else None
        self._training_scale = observation_scale or self._flown_scale
        self._rescale = self._flown_scale is not None and self._training_scale != self._flown_scale
        from agents.wrappers import check_action_deadzone, check_residual_base, check_residual_deadzone, check_residual_scale

        try:
            self.action_deadzone = check_action_deadzone(action_deadzone)
            self.residual_scale = check_residual_scale(residual_scale)
            self.residual_base = check_residual_base(residual_base)
            self.residual_deadzone = check_residual_deadzone(residual_deadzone)
        except ValueError as exc:
            raise ModelLoadError(str(exc)) from None
        self._plan = None
        if action_mode == "floor_residual":
            if self.scenario is None:
                raise ModelLoadError("action_mode 'floor_residual' needs the scenario flown (scenario=): "
                                     "the plan is its floor")
            from baselines.floor_plan import floor_plan

            self._plan = floor_plan(self.scenario)
        self._kalman = None
        if action_mode == "floor_residual" and self.residual_base == "tracking_kf":
            from baselines.floor_kalman import FloorKalmanController

            self._kalman = FloorKalmanController(self.scenario)  # one filter per batch slot, as predict sees them

    @classmethod
    def from_run_folder(cls, folder: str | Path, scenario: Scenario | str, *, best: bool = False,
                        label: str | None = None) -> "PPOPolicy":
        """The final model of a ``train.py`` run folder (or, with ``best``, its ``best/`` one),
        set up as it was trained, for ``scenario``.

        ``scenario`` is a Scenario, which must be what the run was trained on (the same physics
        and control step; for a family-trained run, any member of the family), or a registry id,
        taken at the run's control step. Anything else raises :class:`ScenarioMismatchError`.
        """
        return cls.from_path(Path(folder) / "best" if best else folder, scenario, label=label)

    @classmethod
    def from_path(cls, path: str | Path, scenario: Scenario | str, *, label: str | None = None) -> "PPOPolicy":
        """The model ``path`` names (a run folder, its ``best/`` folder or a checkpoint ``.zip``,
        :func:`agents.loading.model_files`), set up as its run was trained, for ``scenario``
        (as for :meth:`from_run_folder`)."""
        from agents.loading import check_statistics, model_files

        folder, model, statistics = model_files(path)
        config, trained_on = read_run(folder)
        check_statistics(config, model, statistics)
        label = label or f"the PPO model {model}"
        flown = _scenario_to_fly(scenario, trained_on, label)
        trained_on.check(flown, what=label)
        from agents.config import uses_floor_plan

        if uses_floor_plan(config):  # only then the floor's module: a from-scratch model needs nothing of it
            from agents.floor_plan import preload_plan

            preload_plan(folder, flown)  # the run's saved plan, when it is this scenario's
        return cls(model, statistics, config=config, **policy_options(config, trained_on, flown))

    def check_scenario(self, scenario: Scenario | ScenarioFamily) -> None:
        """Raise :class:`ScenarioMismatchError` unless the model was trained on ``scenario``
        (a no-op for a model built without ``trained_on``)."""
        if self.trained_on is not None:
            self.trained_on.check(scenario, what="this PPO policy")

    def predict(self, observation, state: Any = None, episode_start=None, deterministic: bool = True):
        """Action(s) for raw observation(s) of shape (12,) or (n, 12) of the scenario flown."""
        obs = np.asarray(observation, dtype=np.float32)
        planned = None
        if self._kalman is not None:
            planned, _ = self._kalman.predict(obs, episode_start=episode_start)
        elif self._plan is not None and self.residual_base == "tracking":
            from agents.wrappers import tracked_base_thrust

            planned = tracked_base_thrust(self._plan, obs, self._flown_scale, self.scenario.target_state)
        elif self._plan is not None:
            planned = self._plan.thrust_at(decode_observation(obs, self._flown_scale).t,
                                           resolution=self._flown_scale.time_resolution)
        if self._rescale:
            from agents.features import reencode_observation

            obs = reencode_observation(obs, self._flown_scale, self._training_scale, self.scenario)
        if self.feature_scenario is not None:
            from agents.features import error_features

            obs = np.concatenate([obs, error_features(obs, self._training_scale, self.feature_scenario,
                                                    predicted=self.predicted_miss, plan=self.plan_miss)], axis=-1)
        if self.normalization is not None and self.normalization.norm_obs:
            obs = self.normalization.normalize_obs(obs)
        action, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        if self.network_zeroed:
            action = np.zeros_like(action)
        if self.action_mode == "throttle_steering":
            from agents.wrappers import throttle_steering_to_thrust

            action = throttle_steering_to_thrust(action)
        elif self.action_deadzone:
            from agents.wrappers import deadzone_to_thrust

            action = deadzone_to_thrust(action, self.action_deadzone)
        elif planned is not None:
            from agents.wrappers import floor_residual_to_thrust

            from agents.wrappers import FEEDBACK_BASES

            action = floor_residual_to_thrust(action, planned, self.residual_scale,
                                              snap=self.residual_base not in FEEDBACK_BASES, deadzone=self.residual_deadzone)
            if self._kalman is not None:
                self._kalman.record_commands(action)
        return action, state


def policy_options(config: dict, trained_on: TrainedOn, flown: Scenario) -> dict[str, Any]:
    """The :class:`PPOPolicy` keywords that fly ``flown`` as a run with ``config`` trained: its
    control step, error features, action mapping and (for a family) the family's observation scale."""
    from agents.wrappers import residual_options

    training_scale = (ObservationScale.for_scenario(trained_on.registered_family())
                      if trained_on.kind == "family" else None)
    return {"control_step": trained_on.control_step,
            "feature_scenario": flown if config.get("error_features") else None,
            "predicted_miss": bool(config.get("predicted_miss_features", False)),
            "plan_miss": bool(config.get("plan_miss_features", False)),
            "action_mode": str(config.get("action_mode", "cartesian")),
            "action_deadzone": float(config.get("action_deadzone", 0.0)),
            **{f"residual_{key}": value for key, value in residual_options(config).items()},
            "trained_on": trained_on, "scenario": flown, "observation_scale": training_scale}


def _scenario_to_fly(scenario: Scenario | ScenarioFamily | str, trained_on: TrainedOn, label: str) -> Scenario:
    """The Scenario a policy will fly for what the caller passed: an id is taken at the trained step."""
    given = scenario
    if isinstance(scenario, str):
        try:
            scenario = get_scenario(scenario)
        except ValueError as exc:
            raise ModelLoadError(f"{label}: {exc}") from None
        if isinstance(scenario, Scenario) and scenario.control_step != trained_on.control_step:
            scenario = scenario.replace(control_step=trained_on.control_step)
    if isinstance(scenario, ScenarioFamily):
        raise ModelLoadError(f"{label} flies one scenario at a time; {given!r} names the family {scenario.name!r}: "
                             "pass a member of it (family.sample(rng))")
    if not isinstance(scenario, Scenario):
        raise ModelLoadError(f"{label}: expected a Scenario or a scenario id, got {type(scenario).__name__}")
    return scenario


def shipped_model_dir(scenario_id: str, variant: str | None = None) -> Path:
    """Where the shipped model for a scenario id lives (``variant``: e.g. "realistic", the model
    trained under that perturbation preset, beside the nominal one)."""
    if scenario_id not in ENV_IDS:
        raise ModelLoadError(f"no Gymnasium id for scenario {scenario_id!r}")
    return MODELS_DIR / (_run_folder_name(ENV_IDS[scenario_id]) + (f"__{variant}" if variant else ""))


def _shipped_folder(name: str, variant: str | None = None) -> Path:
    folder = shipped_model_dir(name, variant)
    if not (folder / "model.zip").is_file():
        expected = (folder / "model.zip").relative_to(MODELS_DIR.parents[1])
        kind = f"{variant} PPO model" if variant else "PPO model"
        raise ModelLoadError(f"no shipped {kind} for {name!r} (expected {expected}); "
                             "train one with python train.py, see the README")
    return folder


def _shipped_trained_on(name: str, variant: str | None = None) -> TrainedOn:
    return read_run(_shipped_folder(name, variant))[1]


class ShippedPolicies:
    """The ``ppo`` method (the instance :data:`shipped_policy`): ``shipped_policy(scenario)`` is the
    :class:`PPOPolicy` of the model shipped for it; with ``variant`` ("realistic": the method
    ``ppo_realistic``, :data:`shipped_realistic_policy`) the model trained under that perturbation
    preset, shipped beside it; "residual": the method ``ppo_residual``, :data:`shipped_residual_policy`,
    the model of the floor-residual recipe; "robust": the method ``ppo_robust``,
    :data:`shipped_robust_policy`, the residual on the Kalman-filtered floor tracking trained under
    ``realistic`` (``agents/hyperparams/ppo_robust.yml``).

    ``scenario`` is a registry id (flown at the model's control step) or a Scenario, which must
    be the one the model was trained on, at its control step (``scenario_for_protocol`` gives it);
    a variant (``SCENARIOS["paper-leo"].replace(thrust_limit=...)``) raises
    :class:`ScenarioMismatchError`. The harness calls it as it calls a controller class.
    """

    def __init__(self, variant: str | None = None, *, zeroed: bool = False):
        self.variant = variant
        self.zeroed = bool(zeroed)
        self.name = "ppo" + (f"_{variant}" if variant else "") + ("_zeroed" if zeroed else "")

    def trained_on(self, scenario_id: str) -> TrainedOn:
        """What the shipped model for ``scenario_id`` was trained on."""
        return _shipped_trained_on(scenario_id, self.variant)

    def scenario_for_protocol(self, scenario: Scenario, protocol: str) -> Scenario:
        """``scenario`` on the model's control grid (the agent acts on the grid it was trained on;
        delta-V and the success criterion are the same under either protocol)."""
        step = _shipped_trained_on(_registry_name(scenario), self.variant).control_step
        if isinstance(scenario, Scenario) and scenario.control_step != step:
            return scenario.replace(control_step=step)
        return scenario

    def __call__(self, scenario: Scenario | str) -> PPOPolicy:
        name = _registry_name(scenario)
        folder = _shipped_folder(name, self.variant)
        kind = f"PPO model ({self.variant})" if self.variant else "PPO model"
        policy = PPOPolicy.from_run_folder(folder, scenario, label=f"the shipped {kind} for {name!r}")
        policy.name = self.name
        policy.network_zeroed = self.zeroed
        return policy


class RunPolicies:
    """A user's model as a method (``orbit-env evaluate --model PATH``, method name ``model:PATH``):
    ``RunPolicies(path)(scenario)`` is the :class:`PPOPolicy` of the model ``path`` names (a run
    folder, its ``best/`` folder or a checkpoint ``.zip``), flown on its run's control grid."""

    #: Method names of this kind start with it.
    PREFIX = "model:"

    def __init__(self, path: str | Path):
        import importlib.util

        from agents.loading import check_statistics, model_files

        if importlib.util.find_spec("stable_baselines3") is None:
            raise ImportError("stable-baselines3 is not installed")
        self.path = str(path)
        self.name = self.PREFIX + self.path
        from agents.archive import check_model_archive

        self._folder, model, statistics = model_files(path)
        check_statistics(read_run(self._folder)[0], model, statistics)
        check_model_archive(model)  # a truncated archive fails here, before any flight

    def scenario_for_protocol(self, scenario: Scenario, protocol: str) -> Scenario:
        """``scenario`` on the run's control grid (as :meth:`ShippedPolicies.scenario_for_protocol`)."""
        step = read_run(self._folder)[1].control_step
        if isinstance(scenario, Scenario) and scenario.control_step != step:
            return scenario.replace(control_step=step)
        return scenario

    def __call__(self, scenario: Scenario | str) -> PPOPolicy:
        policy = PPOPolicy.from_path(self.path, scenario)
        policy.name = self.name
        return policy


#: The ``orbit_env.methods`` entry point ``ppo``: the models trained on the nominal model.
shipped_policy = ShippedPolicies()
#: The entry point ``ppo_realistic``: the models trained under the ``realistic`` perturbations.
shipped_realistic_policy = ShippedPolicies("realistic")
#: The entry point ``ppo_residual``: the models that correct the floor's plan
#: (``agents/hyperparams/ppo_residual.yml``).
shipped_residual_policy = ShippedPolicies("residual")
#: The entry point ``ppo_robust``: the residual on the floor tracked with a Kalman filter, trained
#: under the ``realistic`` perturbations (``agents/hyperparams/ppo_robust.yml``).
shipped_robust_policy = ShippedPolicies("robust")
#: The entry points ``ppo_residual_zeroed`` and ``ppo_robust_zeroed``: the same models and flights
#: with the network's output replaced by zeros, so a residual row stands beside what its base
#: flies alone on the same grid.
shipped_residual_zeroed_policy = ShippedPolicies("residual", zeroed=True)
shipped_robust_zeroed_policy = ShippedPolicies("robust", zeroed=True)


def _registry_name(scenario: Scenario | ScenarioFamily | str) -> str:
    """The registry id whose shipped model would fly ``scenario``: its own name, or, for a member
    of a registered family under another name, the family's."""
    if isinstance(scenario, str):
        return scenario
    if scenario.name in ENV_IDS or not isinstance(scenario, Scenario):
        return scenario.name
    from orbit_env import SCENARIOS

    for family_id, family in SCENARIOS.items():
        contains = getattr(family, "contains", None) if isinstance(family, ScenarioFamily) else None
        if family_id in ENV_IDS and contains is not None and contains(scenario):
            return family_id
    return scenario.name
