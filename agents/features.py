"""Extra observation features for learning: the errors to the target on a log scale.

The environment's observation normalizes errors by orbit-sized scales, so the 1 km / 1 m/s success
tolerance is ~1e-4 of an entry: too fine for a small MLP to resolve. These features express the
same errors in tolerance units, squashed by ``sign(e) log(1 + |e|)``, which keeps resolution at
every scale from thousands of tolerances down to a fraction of one. Training and evaluation use the
one function :func:`error_features`, so a model always sees what it was trained on.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from orbit_env import ObservationScale, Scenario, decode_observation

#: Number of features appended to the environment's observation.
N_FEATURES = 4


def error_features(observation: np.ndarray, scale: ObservationScale, scenario: Scenario) -> np.ndarray:
    """Signed-log errors [radial, along-track, r_dot, circumferential speed] in tolerance units.

    ``observation`` has shape (..., 12); the result (..., 4), float32. Along-track error is
    ``r_f * (theta - theta_f)`` (0 where the polar angle is free).
    """
    decoded = decode_observation(observation, scale)
    error, target = decoded.error, decoded.target
    state = decoded.state
    along = target[..., 0] * error[..., 1] if scenario.enforced[1] else np.zeros_like(error[..., 1])
    circumferential = state[..., 0] * state[..., 3] - target[..., 0] * target[..., 3]
    raw = np.stack(
        [
            error[..., 0] / scenario.position_tolerance,
            along / scenario.position_tolerance,
            error[..., 2] / scenario.velocity_tolerance,
            circumferential / scenario.velocity_tolerance,
        ],
        axis=-1,
    )
    return (np.sign(raw) * np.log1p(np.abs(raw))).astype(np.float32)


class ErrorFeatures(gym.ObservationWrapper):
    """Appends :func:`error_features` to each observation (the space grows by N_FEATURES)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.observation_space
        bound = np.float32(50.0)  # log1p of 1e21 tolerances: never reached by a bounded state
        self.observation_space = gym.spaces.Box(
            np.concatenate([base.low, np.full(N_FEATURES, -bound, np.float32)]),
            np.concatenate([base.high, np.full(N_FEATURES, bound, np.float32)]),
            dtype=np.float32,
        )

    def observation(self, observation):
        base = self.env.unwrapped
        return np.concatenate([observation, error_features(observation, base.observation_scale, base.scenario)])
