"""The learning aids of :mod:`agents.wrappers` and :mod:`agents.features`, for all copies at once.

``train.py`` builds, per copy, ``TargetDistanceShaping`` (potential-based shaping), ``ErrorFeatures``
(log-scale errors, optionally of the state coasted to t_f) and ``ThrottleSteeringActions`` around
each single environment, in a DummyVecEnv. :class:`BatchedLearningAids` computes the same rewards,
observations and actions on :class:`agents.vec_env.OrbitVecEnv` with array operations: every
step's Kepler coasts (the shaping potential's zero-effort miss, the predicted-miss features of
the observations and of finished copies' terminal observations) are one call of
:func:`orbit_env.kepler.coast_batch`. The numbers agree with the per-copy wrappers to
round-off (tests/test_batched_training.py).

Units: km, s, rad, km/s, rad/s, as in the environment.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn, VecEnvWrapper

from orbit_env import kepler
from orbit_env.kepler import coast_batch
from agents.features import feature_space, signed_log, tolerance_errors
from agents.curriculum import PartWayStarts
from agents.vec_env import OrbitVecEnv
from agents.config import floor_aids
from baselines.floor_plan import floor_plan
from agents.wrappers import (ACTION_MODES, FEEDBACK_BASES, check_action_deadzone, deadzone_to_thrust, check_residual_base, check_residual_deadzone, check_residual_scale,
                             LAMBERT_TARGETS, check_lambert_shaping, floor_residual_to_thrust, lambert_potential, residual_options,
                             SHAPING_SCALES, penalty_potential, throttle_steering_to_thrust, tracked_base_thrust)
from orbit_env import ScenarioFamily, decode_observation, get_scenario
from orbit_env.vector import BatchedOrbitTransferEnv
from orbit_env.scenarios import Scenario, state_distance_batch, terminal_penalty

#: The shaping targets computed here (``"reference"`` needs each copy's reference trajectory).
BATCHED_SHAPING_TARGETS = ("target", "coast", "plan", "lambert", "coast_lambert")


class BatchedAidsError(ValueError):
    """An argument :class:`BatchedLearningAids` cannot take; the message names it, its value and what is allowed."""


class _CopyParameters:
    """What the aids need of each copy's scenario, as arrays (n,): target, tolerances, enforced."""

    def __init__(self, scenarios: list[Scenario], target: np.ndarray):
        self.scenarios = scenarios
        self.target = target  # (n, 4)
        first = scenarios[0]
        #: The scenario every copy flies, or None (checked once here: a loop over the copies).
        self.one = first if all(s is first for s in scenarios) else None
        if self.one is not None:
            self.position_tolerance = first.position_tolerance
            self.velocity_tolerance = first.velocity_tolerance
            self.enforced = np.array(first.enforced, dtype=bool)
        else:
            self.position_tolerance = np.array([s.position_tolerance for s in scenarios])
            self.velocity_tolerance = np.array([s.velocity_tolerance for s in scenarios])
            self.enforced = np.array([s.enforced for s in scenarios], dtype=bool)

    @property
    def along_track(self):
        return bool(self.enforced[1]) if self.enforced.ndim == 1 else self.enforced[:, 1]

    def kernel_rows(self) -> tuple[np.ndarray, ...]:
        """(target, enforced, position tolerance, velocity tolerance, along-track weight), each
        with one contiguous row per copy, as the compiled kernel takes them; made once."""
        rows = getattr(self, "_kernel_rows", None)
        if rows is None:
            n = len(self.scenarios)
            enforced = np.ascontiguousarray(np.broadcast_to(self.enforced, (n, 4)))
            rows = self._kernel_rows = (
                np.ascontiguousarray(self.target, dtype=np.float64), enforced,
                np.ascontiguousarray(np.broadcast_to(np.asarray(self.position_tolerance, dtype=np.float64), (n,))),
                np.ascontiguousarray(np.broadcast_to(np.asarray(self.velocity_tolerance, dtype=np.float64), (n,))),
                enforced[:, 1].astype(np.float64))
        return rows

    def rows(self, index: np.ndarray) -> "_CopyParameters":
        out = object.__new__(_CopyParameters)
        kept = getattr(self, "_kernel_rows", None)
        if kept is not None:
            out._kernel_rows = tuple(column[index] for column in kept)
        out.scenarios = [self.scenarios[i] for i in index.tolist()]
        out.one = self.one
        out.target = self.target[index]
        if self.enforced.ndim == 1:
            out.position_tolerance, out.velocity_tolerance, out.enforced = (
                self.position_tolerance, self.velocity_tolerance, self.enforced)
        else:
            out.position_tolerance = self.position_tolerance[index]
            out.velocity_tolerance = self.velocity_tolerance[index]
            out.enforced = self.enforced[index]
        return out


class BatchedLearningAids(VecEnvWrapper):
    """Shaping, error features and the action mode of ``train.py``'s stack, on an OrbitVecEnv.

    Args:
        venv: the :class:`~agents.vec_env.OrbitVecEnv` to wrap (its batched environment is read
            directly: states, times, targets).
        shaping_weight: weight of the potential-based shaping (0: none), as
            :class:`agents.wrappers.TargetDistanceShaping`'s ``weight``.
        gamma: the discount of the shaping term ``gamma * Phi(s') - Phi(s)``.
        towards: what the potential measures, one of :data:`BATCHED_SHAPING_TARGETS`.
        error_features: append :func:`agents.features.error_features` to the observations.
        predicted: with ``error_features``, also the errors of the state coasted to t_f.
        plan: with ``error_features``, also the errors at t_f of flying the rest of each copy's
            floor plan (:func:`agents.features.plan_final_states`).
        action_mode: one of :data:`agents.wrappers.ACTION_MODES`.
        residual_scale: with ``action_mode="floor_residual"``, the steering correction's authority,
            a fraction of pi (:func:`agents.wrappers.floor_residual_to_thrust`); the plan is the
            floor of each copy's scenario (:func:`baselines.floor_plan.floor_plan`).
        residual_base: what the residual corrects, one of :data:`agents.wrappers.RESIDUAL_BASES`
            (``"tracking"``: the floor-tracking thrust from each copy's last observation;
            ``"tracking_kf"``: one Kalman filter per copy, one scenario for all copies).
        residual_deadzone: outputs within it of zero fly the base exactly.

    Rewards are the environment's (float64, from ``venv.last_rewards``) plus the shaping term,
    returned as float32, as a DummyVecEnv stores them. ``infos[i]["episode"]`` keeps the
    environment's own return (the shaping is not in it), as Monitor inside the shaping does.
    ``terminal_observation`` carries its features too.
    """

    def __init__(self, venv: OrbitVecEnv, *, shaping_weight: float = 0.0, gamma: float = 0.99,
                 towards: str = "target", error_features: bool = False, predicted: bool = False,
                 plan: bool = False, action_mode: str = "cartesian", residual_scale: float = 0.1,
                 residual_base: str = "plan", residual_deadzone: float = 0.0, action_deadzone: float = 0.0,
                 shaping_scale: str = "linear"):
        if not isinstance(venv, OrbitVecEnv):
            raise BatchedAidsError(f"venv must be an agents.vec_env.OrbitVecEnv, got {type(venv).__name__}")
        if towards not in BATCHED_SHAPING_TARGETS:
            raise BatchedAidsError(f"shaping_towards {towards!r} is not available on the batched environment; "
                                   f"allowed: {BATCHED_SHAPING_TARGETS} (use vec_env: dummy for 'reference')")
        if action_mode not in ACTION_MODES:
            raise BatchedAidsError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if shaping_weight and towards in LAMBERT_TARGETS:
            try:
                check_lambert_shaping(venv.env.base_scenario)
            except ValueError as exc:
                raise BatchedAidsError(str(exc)) from None
        if predicted and not error_features:
            raise BatchedAidsError("predicted=True needs error_features=True")
        if plan and not error_features:
            raise BatchedAidsError("plan=True needs error_features=True")
        if shaping_scale not in SHAPING_SCALES:
            raise BatchedAidsError(f"shaping_scale must be one of {SHAPING_SCALES}, got {shaping_scale!r}")
        self.shaping_scale = shaping_scale
        self.shaping_weight = float(shaping_weight)
        self.gamma = float(gamma)
        self.towards = towards
        self.error_features = bool(error_features)
        self.predicted = bool(predicted)
        self.plan = bool(plan)
        self.action_mode = action_mode
        try:
            self.action_deadzone = check_action_deadzone(action_deadzone)
            self.residual_scale = check_residual_scale(residual_scale)
            self.residual_base = check_residual_base(residual_base)
            self.residual_deadzone = check_residual_deadzone(residual_deadzone)
        except ValueError as exc:
            raise BatchedAidsError(str(exc)) from None
        observation_space = venv.observation_space
        if self.error_features:
            observation_space = feature_space(observation_space, self.predicted, self.plan)
        action_space = venv.action_space
        if action_mode == "throttle_steering":
            action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        super().__init__(venv, observation_space=observation_space, action_space=action_space)
        self.batched = venv.env
        self._potential = np.zeros(venv.num_envs)
        self._before: _CopyParameters | None = None
        self._cached: _CopyParameters | None = None
        self._observations: np.ndarray | None = None  # the environment's own, as the copies last saw them
        self._kalman = None  # with residual_base "tracking_kf": the filters (one per copy)
        self._kernel = None  # agents._aids_numba where the compiled aids apply, False where not (decided at first use)
        self._raw: np.ndarray | None = None
        self._width = self.observation_space.shape[0]
        self._episode_starts = np.ones(venv.num_envs, dtype=bool)

    # -- the VecEnv protocol -------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        observations = self.venv.reset()
        self._observations = observations
        self._episode_starts[:] = True
        self._cached = None
        parameters = self._parameters()
        observations, _, potential = self._aids(observations, parameters, None, None)
        self._potential = potential
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        if self.action_mode == "throttle_steering":
            actions = throttle_steering_to_thrust(actions)
        elif self.action_mode == "floor_residual":
            actions = floor_residual_to_thrust(actions, self._planned_thrust(), self.residual_scale,
                                               snap=self.residual_base not in FEEDBACK_BASES,
                                               deadzone=self.residual_deadzone)
            if self._kalman is not None:
                self._kalman.record_commands(actions)
        elif self.action_deadzone:
            actions = deadzone_to_thrust(actions, self.action_deadzone)
        # Finished copies are reset inside the step: their terminal observations belong to the
        # scenarios they are flying now.
        self._before = self._parameters() if self.error_features else None
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        observations, _, dones, infos = self.venv.step_wait()
        self._observations = observations
        if self._kalman is not None:  # its filters restart where an episode did
            self._episode_starts = np.asarray(dones, dtype=bool).copy()
        rewards = np.asarray(self.venv.last_rewards, dtype=np.float64)
        done = np.flatnonzero(dones) if dones.any() else np.zeros(0, dtype=np.int64)
        terminal = np.array([infos[i]["terminal_observation"] for i in done.tolist()]) if done.size else None
        observations, terminal, potential = self._aids(observations, self._parameters(), terminal, done)
        if self.shaping_weight:  # gamma Phi(s') - Phi(s), with Phi = 0 at an episode's end
            ahead = np.where(dones, 0.0, potential) if done.size else potential
            rewards = rewards + (self.gamma * ahead - self._potential)
            self._potential = potential
        for k, i in enumerate(done.tolist()):
            if terminal is not None:
                infos[i]["terminal_observation"] = terminal[k]
        return observations, rewards.astype(np.float32), dones, infos

    # -- the aids ------------------------------------------------------------------------------
    def _planned_thrust(self) -> np.ndarray:
        """Each copy's floor thrust / thrust_limit at its current time (with ``residual_base
        "tracking"``, the floor-tracking thrust from its last observation), shape (n, 2)."""
        env = self.batched
        base = env.base_scenario
        tracking = self.residual_base == "tracking"
        scale = env.observation_scale
        if self.residual_base == "tracking_kf":
            if not (isinstance(base, Scenario) and self._parameters().one is base):
                raise BatchedAidsError("residual_base 'tracking_kf' keeps one filter per copy of one scenario; "
                                       "this env flies several (a family or per-copy starts): use 'tracking'")
            if self._kalman is None:
                from baselines.floor_kalman import FloorKalmanController

                self._kalman = FloorKalmanController(base)
            planned, _ = self._kalman.predict(self._observations, episode_start=self._episode_starts)
            self._episode_starts[:] = False
            return planned.astype(np.float64)
        if isinstance(base, Scenario) and self._parameters().one is base:
            plan = floor_plan(base)
            if tracking:
                return tracked_base_thrust(plan, self._observations, scale, base.target_state)
            return plan.thrust_at(env._t)
        planned = np.zeros((self.num_envs, 2))
        for scenario, rows in _rows_by_scenario(env.scenarios):
            plan = floor_plan(scenario)
            planned[rows] = (tracked_base_thrust(plan, self._observations[rows], scale, scenario.target_state)
                             if tracking else plan.thrust_at(env._t[rows]))
        return planned

    def _parameters(self) -> _CopyParameters:
        # One scenario for every copy (reset with no per-copy initial state): nothing changes
        # between steps, since an automatic reset flies the base scenario again.
        base = self.batched.base_scenario
        cached = self._cached
        if cached is not None and isinstance(base, Scenario):
            return cached
        parameters = _CopyParameters(list(self.batched.scenarios), self.batched._target.T.copy())
        if isinstance(base, Scenario) and parameters.one is base:
            self._cached = parameters
        return parameters

    def _potential_of(self, state: np.ndarray, coasted: np.ndarray | None, parameters: _CopyParameters) -> np.ndarray:
        """The shaping potential Phi of each copy (TargetDistanceShaping._phi, on arrays)."""
        lambert = 0.0
        if self.towards in LAMBERT_TARGETS:
            lambert = self._lambert_part(parameters)
            if self.towards == "lambert":
                return lambert
        if self.towards in ("coast", "coast_lambert"):
            position, velocity = state_distance_batch(coasted, parameters.target, parameters.enforced)
        elif self.towards == "plan":
            final = _plan_final_states(state, self.batched._t, parameters.scenarios, one=parameters.one)
            position, velocity = state_distance_batch(final, parameters.target, parameters.enforced)
        else:
            free_angle = parameters.enforced.copy()
            free_angle[..., 1] = False
            position, velocity = state_distance_batch(state, parameters.target, free_angle)
        return lambert + penalty_potential(terminal_penalty(position, velocity, parameters.position_tolerance,
                                                            parameters.velocity_tolerance),
                                           self.shaping_weight, self.batched.terminal_weight, self.shaping_scale)

    def _lambert_part(self, parameters: _CopyParameters) -> np.ndarray:
        """The Lambert term of each copy's potential (:func:`agents.wrappers.lambert_potential`) at its true state."""
        env = self.batched
        return lambert_potential(env._x.T, env._t, env._t_f, parameters.target, env._mu, env._dv_ref,
                                 self.shaping_weight)

    def _aids(self, observations: np.ndarray, parameters: _CopyParameters, terminal: np.ndarray | None,
              done: np.ndarray | None):
        """Observations (and terminal observations) with their features, and the potential Phi.

        By the compiled kernel (:mod:`agents._aids_numba`) where it applies: the environment on
        its Numba backend, no plan features; the few terminal observations of a step then take
        the NumPy path. Everywhere else, and on a step where some coast needs the RK4 fallback,
        all of it by the NumPy path.
        """
        compiled = self._compiled_aids(observations, parameters)
        if compiled is None:
            return self._numpy_aids(observations, parameters, terminal, done)
        observations, potential = compiled
        if self.error_features and terminal is not None and done is not None and done.size:
            before = self._before.rows(done)
            features = self._compiled_aids(terminal, before, shaping=False)
            terminal = (features[0] if features is not None else
                        self._numpy_aids(terminal, before, None, None, shaping=False)[0])
        return observations, terminal, potential

    def _compiled_aids(self, observations: np.ndarray, parameters: _CopyParameters, *, shaping: bool = True):
        """(observations with features, potential) by the compiled kernel, or None where it does not apply
        (with ``shaping=False``: the features of ``observations``, rows of ``parameters``, alone)."""
        env = self.batched
        if self._kernel is None:
            applies = env.backend == "numba" and not self.plan and (self.error_features or self.shaping_weight)
            if applies:
                from agents import _aids_numba

                self._kernel = _aids_numba
            else:
                self._kernel = False
        kernel = self._kernel
        if not kernel:
            return None
        n = len(observations)
        lambert = bool(self.shaping_weight and shaping) and self.towards in LAMBERT_TARGETS
        shaping = (kernel.SHAPING_NONE if not (self.shaping_weight and shaping) or self.towards == "lambert" else
                   kernel.SHAPING_COAST if self.towards in ("coast", "coast_lambert") else kernel.SHAPING_TARGET)
        target, enforced, position_tolerance, velocity_tolerance, along_weight = parameters.kernel_rows()
        scale = env.observation_scale
        if self._raw is None or len(self._raw) < n:
            self._raw = np.empty((n, 8))  # scratch, reused
        raw = self._raw[:n]
        potential = np.empty(n)
        out = np.empty((n, self._width), dtype=np.float32)
        ok = kernel.aids_rows(env._x, env._t, env._t_f, np.ascontiguousarray(observations), target, enforced,
                              position_tolerance, velocity_tolerance, along_weight, scale.length, scale.speed,
                              scale.time, scale.horizon, env._mu, shaping,
                              1.0, self.error_features, self.predicted,
                              kepler._KEPLER_TOL, kepler._KEPLER_MAX_ITER, kepler._PARABOLIC_TOL, raw, potential, out)
        if not ok:
            return None
        # The kernel gives the terminal penalty itself (weight 1); the potential is one formula's.
        potential = (penalty_potential(potential, self.shaping_weight, env.terminal_weight, self.shaping_scale)
                     if shaping != kernel.SHAPING_NONE else potential)
        if lambert:  # the compiled kernel gives the coast part (or none); the Lambert part on arrays
            potential = (0.0 if self.towards == "lambert" else potential) + self._lambert_part(parameters)
        return (out if self.error_features else observations), potential

    def _numpy_aids(self, observations: np.ndarray, parameters: _CopyParameters, terminal: np.ndarray | None,
                    done: np.ndarray | None, *, shaping: bool = True):
        """:meth:`_aids` on arrays (with ``shaping=False``: the features of ``observations`` only).

        One Kepler call coasts the rows of every purpose: the copies' states to their t_f (for
        the shaping), the observed states to the observed t_f and the terminal observations' states
        (for the predicted-miss features).
        """
        n = self.num_envs
        env = self.batched
        rows, durations, scenarios = [], [], []
        state = None
        shaping_weight = self.shaping_weight if shaping else 0.0
        shaping_coast = bool(shaping_weight) and self.towards in ("coast", "coast_lambert")
        if shaping_weight:
            state = env._x.T.copy()
        if shaping_coast:
            rows.append(state)
            durations.append(env._t_f - env._t)
            scenarios += parameters.scenarios
        batches = []
        if self.error_features:
            batches.append((observations, parameters))
            if terminal is not None and done is not None and done.size:
                batches.append((terminal, self._before.rows(done)))
        decoded = []
        for obs, params in batches:
            feature_state, observed_t, to_go = self._decode(obs, params)
            decoded.append((feature_state, observed_t, params))
            if self.predicted:
                rows.append(feature_state)
                durations.append(to_go)
                scenarios += params.scenarios
        coasted = None
        if rows:
            coasted = coast_batch(np.concatenate(rows), np.concatenate(durations), env._mu, scenarios)
        offset = 0
        potential = np.zeros(n)
        if shaping_weight:
            if shaping_coast:
                potential = self._potential_of(state, coasted[:n], parameters)
                offset = n
            else:
                potential = self._potential_of(state, None, parameters)
        out = []
        for (obs, _), (feature_state, observed_t, params) in zip(batches, decoded):
            raw = tolerance_errors(feature_state, params.target, params.position_tolerance,
                                   params.velocity_tolerance, params.along_track)
            if self.predicted:
                count = len(feature_state)
                ahead = coasted[offset:offset + count]
                offset += count
                raw = np.concatenate([raw, tolerance_errors(ahead, params.target, params.position_tolerance,
                                                            params.velocity_tolerance, params.along_track)], axis=-1)
            if self.plan:
                final = _plan_final_states(feature_state, observed_t, params.scenarios,
                                           self.batched.observation_scale.time_resolution, one=params.one)
                raw = np.concatenate([raw, tolerance_errors(final, params.target, params.position_tolerance,
                                                            params.velocity_tolerance, params.along_track)], axis=-1)
            out.append(np.concatenate([obs, signed_log(raw)], axis=-1))
        if not self.error_features:
            return observations, terminal, potential
        return out[0], (out[1] if len(out) > 1 else terminal), potential

    def _decode(self, observations: np.ndarray, parameters: _CopyParameters
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The state the features see (exact target plus the observed errors), the observed time
        and the time to go, s."""
        decoded = decode_observation(observations, self.batched.observation_scale)
        return decoded.state_from_target(parameters.target), decoded.t, decoded.t_f - decoded.t


def _plan_final_states(state: np.ndarray, t: np.ndarray, scenarios: list[Scenario], resolution: float = 0.0,
                       one: Scenario | None = None) -> np.ndarray:
    """Each row's state at t_f if it flew the rest of its scenario's floor plan, to first order (n, 4);
    ``one``: the scenario of every row, where the caller knows it."""
    first = scenarios[0]
    if one is not None or all(s is first for s in scenarios):
        return floor_plan(first if one is None else one).predicted_final_state(state, t, resolution)
    final = np.empty((len(scenarios), 4))
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), (len(scenarios),))
    for scenario, rows in _rows_by_scenario(scenarios):
        final[rows] = floor_plan(scenario).predicted_final_state(state[rows], t[rows], resolution)
    return final


def _rows_by_scenario(scenarios: list[Scenario]) -> list[tuple[Scenario, np.ndarray]]:
    """The rows of each distinct scenario object among ``scenarios`` (a family's training set
    repeats its members), so that each plan is read once per step for all its copies."""
    groups: dict[int, tuple[Scenario, list[int]]] = {}
    for i, scenario in enumerate(scenarios):
        groups.setdefault(id(scenario), (scenario, []))[1].append(i)
    return [(scenario, np.array(rows)) for scenario, rows in groups.values()]


def solve_member_floors(family: ScenarioFamily) -> None:
    """Solve (or read from the floor cache) the floor of each of ``family``'s ``train_members``,
    with a progress bar: the plans its episodes then fly along (~5 s each for random-leo)."""
    from tqdm.auto import tqdm

    for member in tqdm(family.train_set(), desc=f"floors of {family.name}'s training members", unit="member"):
        floor_plan(member)


def batched_training_env(scenario: Any, config: dict[str, Any], n_envs: int, *, render_mode: str | None = None,
                         backend: str = "auto") -> VecEnvWrapper | OrbitVecEnv:
    """An OrbitVecEnv of ``n_envs`` copies with the config's learning aids (no normalization)."""
    env_kwargs = dict(config.get("env_kwargs", {}))
    fraction = float(config.get("start_part_way", 0.0))
    along = str(config.get("start_along", "floor"))
    action_mode = str(config.get("action_mode", "cartesian"))
    members = config.get("train_members")
    if isinstance(get_scenario(scenario), ScenarioFamily):
        family = get_scenario(scenario)
        if config.get("residual_base") == "tracking_kf":
            raise BatchedAidsError(f"residual_base 'tracking_kf' keeps one filter per copy of one scenario; the family "
                                   f"{family.name!r} flies many: use 'tracking'")
        needs_floor = floor_aids(config)
        if needs_floor and not members:
            # Solving a fresh member's floor at every episode (~5 s) is too slow: a finite set, solved first.
            also = f" (so do {', '.join(needs_floor[1:])})" if len(needs_floor) > 1 else ""
            raise BatchedAidsError(f"{needs_floor[0]} needs a single scenario or a finite training set{also}: the "
                                   f"aids fly along each member's floor, and the family {family.name!r} draws a new "
                                   "member every episode; set train_members (its floors are solved before training)"
                                   + ("; or use start_along 'reference'" if "start_along 'floor'" in needs_floor else ""))
        if members:
            step = env_kwargs.get("control_step")
            if step is not None and float(step) != family.control_step:
                family = dataclasses.replace(family, control_step=float(step))  # the members on the run's grid
            scenario = family.with_train_members(int(members))
            if needs_floor:
                solve_member_floors(scenario)
    elif members:
        raise BatchedAidsError(f"train_members draws a family's members; {get_scenario(scenario).name!r} is a single scenario")
    starts = PartWayStarts(fraction, along) if fraction else None
    batched = BatchedOrbitTransferEnv(scenario, n_envs, control_step=env_kwargs.get("control_step"),
                                      terminal_weight=float(env_kwargs.get("terminal_weight", 0.1)), backend=backend,
                                      episode_starts=starts, perturbations=env_kwargs.get("perturbations"),
                                      render_mode=render_mode)
    venv = OrbitVecEnv(env=batched, render_mode=render_mode)
    shaping = float(config.get("shaping_weight", 0.0))
    features = bool(config.get("error_features", False))
    deadzone = float(config.get("action_deadzone", 0.0))
    if not (shaping or features or action_mode != "cartesian" or deadzone):
        return venv
    return BatchedLearningAids(venv, shaping_weight=shaping, gamma=float(config.get("gamma", 0.99)),
                               towards=str(config.get("shaping_towards", "target")), error_features=features,
                               predicted=bool(config.get("predicted_miss_features", False)),
                               plan=bool(config.get("plan_miss_features", False)), action_mode=action_mode,
                               action_deadzone=deadzone, shaping_scale=str(config.get("shaping_scale", "linear")),
                               **{f"residual_{key}": value for key, value in residual_options(config).items()})
