"""Learning aids that leave the environment's own reward definition untouched."""

from __future__ import annotations

import gymnasium as gym


class TargetDistanceShaping(gym.Wrapper):
    """Potential-based reward shaping towards the target orbit (Ng, Harada & Russell 1999).

    Adds ``gamma * Phi(s') - Phi(s)`` to each reward, with
    ``Phi(s) = -weight * terminal_weight * (radius_error / position_tolerance +
    velocity_error / velocity_tolerance)`` measured against the target with the polar angle
    treated as free: the distance from the current state to the final orbit, in the units of the
    environment's terminal term. Potential-based shaping does not change which policies are
    optimal; it gives a dense signal where the terminal term alone is sparse. The potential of a
    terminal state is 0, so an episode's shaping terms add up to ``-Phi(s_0)`` less the
    discounting. The term goes to ``info["reward_shaping"]``.
    """

    def __init__(self, env: gym.Env, weight: float = 1.0, gamma: float = 0.99):
        super().__init__(env)
        self.weight = float(weight)
        self.gamma = float(gamma)
        self._potential = 0.0

    def _phi(self, state) -> float:
        base = self.env.unwrapped
        scenario = base.scenario
        free_angle = scenario.replace(enforced=(scenario.enforced[0], False, *scenario.enforced[2:])) if scenario.enforced[1] else scenario
        error = free_angle.terminal_error(state)
        return -self.weight * base.terminal_weight * (
            error.position_km / scenario.position_tolerance + error.velocity_km_s / scenario.velocity_tolerance
        )

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._potential = self._phi(info["state"])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        potential = 0.0 if terminated else self._phi(info["state"])
        shaping = self.gamma * potential - self._potential
        self._potential = potential
        info["reward_shaping"] = shaping
        return obs, reward + shaping, terminated, truncated, info
