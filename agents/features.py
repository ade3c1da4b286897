"""Extra observation features for learning: the errors to the target on a log scale.

The environment's observation normalizes errors by orbit-sized scales, so the 1 km / 1 m/s success
tolerance is ~1e-4 of an entry: too fine for a small MLP to resolve. These features express the
same errors in tolerance units, squashed by ``sign(e) log(1 + |e|)``, which keeps resolution at
every scale from thousands of tolerances down to a fraction of one.

With ``predicted=True`` four more features give the same errors of the state the spacecraft would
reach at t_f if it coasted from now on (the zero-effort miss of guidance theory): what the
terminal term will charge unless the policy acts, which the current errors show only after the
orbit has carried them there. With ``plan=True`` four more give the errors at t_f if the rest of
the minimum-fuel floor's plan is flown from here (:meth:`baselines.floor_plan.FloorPlan.predicted_final_state`,
the "plan miss"): what a policy that corrects the plan (``action_mode: floor_residual``) has to undo.
Training and evaluation use the one function :func:`error_features`, so a model always sees what
it was trained on.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from orbit_env import ObservationScale, Scenario, decode_observation
from orbit_env.env import encode_observations

#: Number of features per error set (current, or predicted at t_f).
N_ERRORS = 4


def n_features(predicted: bool, plan: bool = False) -> int:
    """How many features :func:`error_features` appends."""
    return N_ERRORS * (1 + bool(predicted) + bool(plan))




def _tolerance_errors(state: np.ndarray, target: np.ndarray, scenario: Scenario) -> np.ndarray:
    """[radial, along-track, r_dot, circumferential speed] errors in tolerance units, shape (..., 4)."""
    return tolerance_errors(state, target, scenario.position_tolerance, scenario.velocity_tolerance,
                            scenario.enforced[1])


def tolerance_errors(state: np.ndarray, target: np.ndarray, position_tolerance, velocity_tolerance,
                     along_track) -> np.ndarray:
    """[radial, along-track, r_dot, circumferential speed] errors in tolerance units, shape (..., 4).

    ``state``, ``target``: polar states (..., 4) (km, rad, km/s, rad/s); the tolerances (km,
    km/s) and ``along_track`` (whether the polar angle is enforced) are one scenario's values or
    arrays of the leading shape, one per row (the copies of a batched environment).
    """
    entries = tolerance_error_entries(np.moveaxis(state, -1, 0), np.moveaxis(target, -1, 0), position_tolerance,
                                      velocity_tolerance, np.asarray(along_track, dtype=np.float64))
    return np.stack(entries, axis=-1)


def tolerance_error_entries(s, g, position_tolerance, velocity_tolerance, along_weight) -> tuple:
    """The four entries of :func:`tolerance_errors` for a state ``s`` and target ``g`` given as
    4 entries each (plain floats, a compiled kernel's rows, or arrays of many rows).

    ``along_weight`` is 1.0 where the polar angle is enforced and 0.0 where it is free (the
    along-track error is then 0). Arithmetic only, so one formula serves arrays and kernels.
    """
    along = g[0] * (s[1] - g[1]) * along_weight
    return ((s[0] - g[0]) / position_tolerance, along / position_tolerance, (s[2] - g[2]) / velocity_tolerance,
            (s[0] * s[3] - g[0] * g[3]) / velocity_tolerance)


def signed_log(raw: np.ndarray) -> np.ndarray:
    """``sign(e) log(1 + |e|)`` as float32: the squashing of every error feature."""
    return (np.sign(raw) * np.log1p(np.abs(raw))).astype(np.float32)


def feature_space(base: gym.spaces.Box, predicted: bool, plan: bool = False) -> gym.spaces.Box:
    """``base`` (the environment's observation space) grown by the :func:`n_features` entries."""
    count = n_features(predicted, plan)
    bound = np.float32(50.0)  # log1p of 1e21 tolerances: never reached by a bounded state
    return gym.spaces.Box(
        np.concatenate([base.low, np.full(count, -bound, np.float32)]),
        np.concatenate([base.high, np.full(count, bound, np.float32)]),
        dtype=np.float32,
    )


def error_features(observation: np.ndarray, scale: ObservationScale, scenario: Scenario,
                   *, predicted: bool = False, plan: bool = False) -> np.ndarray:
    """Signed-log errors [radial, along-track, r_dot, circumferential speed] in tolerance units.

    ``observation`` has shape (..., 12); the result (..., 4), then four more with ``predicted``
    (the errors of the coasted state at t_f) and four more with ``plan`` (the errors at t_f if
    the rest of the scenario's floor plan is flown, to first order), float32. Along-track error
    is ``r_f * (theta - theta_f)`` (0 where the polar angle is free).
    """
    from orbit_env.kepler import coast

    decoded = decode_observation(observation, scale)
    target = np.broadcast_to(np.asarray(scenario.target_state, dtype=float), decoded.error.shape)
    state = decoded.state_from_target(target)
    raw = _tolerance_errors(state, target, scenario)
    if predicted:
        flat_state = state.reshape(-1, 4)
        to_go = (decoded.t_f - decoded.t).reshape(-1)
        coasted = np.array([coast(x, dt, scenario) for x, dt in zip(flat_state, to_go)]).reshape(state.shape)
        raw = np.concatenate([raw, _tolerance_errors(coasted, target, scenario)], axis=-1)
    if plan:
        raw = np.concatenate([raw, _tolerance_errors(plan_final_states(state, decoded.t, scale, scenario), target,
                                                     scenario)], axis=-1)
    return signed_log(raw)


def plan_final_states(state: np.ndarray, t: np.ndarray, scale: ObservationScale, scenario: Scenario) -> np.ndarray:
    """The states at t_f if ``scenario``'s floor plan is flown from ``state`` (..., 4) at the
    observed time(s) ``t`` (s, read from observations in ``scale``), to first order."""
    from baselines.floor_plan import floor_plan

    return floor_plan(scenario).predicted_final_state(state, t, scale.time_resolution)


class ErrorFeatures(gym.ObservationWrapper):
    """Appends :func:`error_features` to each observation (the space grows by :func:`n_features`)."""

    def __init__(self, env: gym.Env, *, predicted: bool = False, plan: bool = False):
        super().__init__(env)
        self.predicted = bool(predicted)
        self.plan = bool(plan)
        self.observation_space = feature_space(env.observation_space, self.predicted, self.plan)

    def observation(self, observation):
        base = self.env.unwrapped
        features = error_features(observation, base.observation_scale, base.scenario, predicted=self.predicted,
                                  plan=self.plan)
        return np.concatenate([observation, features])


def reencode_observation(observation: np.ndarray, from_scale: ObservationScale, to_scale: ObservationScale,
                         scenario: Scenario) -> np.ndarray:
    """Observation(s) of ``scenario`` encoded with ``from_scale``, encoded again with ``to_scale``.

    A policy trained on a family saw every member in the family's scale (its largest radius and
    longest episode); an environment built on one member encodes in the member's own. Shape
    (..., 12) in and out, float32. As in :func:`error_features`, the state is rebuilt from the
    scenario's exact target plus the error entries, which carry the most precision.
    """
    decoded = decode_observation(observation, from_scale)
    target = np.broadcast_to(np.asarray(scenario.target_state, dtype=float), decoded.error.shape)
    state = decoded.state_from_target(target)
    lead = decoded.error.shape[:-1]
    flat = encode_observations(state.reshape(-1, 4).T, target.reshape(-1, 4).T, decoded.t.reshape(-1),
                               decoded.t_f.reshape(-1), to_scale)
    return flat.reshape(*lead, flat.shape[-1])
