"""Learning aids that leave the environment's own reward definition untouched."""

from __future__ import annotations

import gymnasium as gym

from orbit_env.scenarios import state_distance

#: What the shaping potential measures the distance to: the target orbit (polar angle free), or
#: the scenario's reference trajectory at the current time (phase included).
SHAPING_TARGETS = ("target", "reference")


class TargetDistanceShaping(gym.Wrapper):
    """Potential-based reward shaping towards the target orbit (Ng, Harada & Russell 1999).

    Adds ``gamma * Phi(s') - Phi(s)`` to each reward, with
    ``Phi(s) = -weight * terminal_weight * (radius_error / position_tolerance +
    velocity_error / velocity_tolerance)`` measured against the target with the polar angle
    treated as free: the distance from the current state to the final orbit, in the units of the
    environment's terminal term. With ``towards="reference"`` the distance is to the reference
    trajectory's state x_d(t) at the current time instead, which carries the phase. Potential-based shaping does not change which policies are
    optimal; it gives a dense signal where the terminal term alone is sparse. The potential of a
    terminal state is 0, so an episode's shaping terms add up to ``-Phi(s_0)`` less the
    discounting. The term goes to ``info["reward_shaping"]``.
    """

    def __init__(self, env: gym.Env, weight: float = 1.0, gamma: float = 0.99, *, towards: str = "target"):
        super().__init__(env)
        if towards not in SHAPING_TARGETS:
            raise ValueError(f"towards must be one of {SHAPING_TARGETS}, got {towards!r}")
        self.weight = float(weight)
        self.gamma = float(gamma)
        self.towards = towards
        self._potential = 0.0

    def _phi(self, state, t: float) -> float:
        base = self.env.unwrapped
        scenario = base.scenario
        if self.towards == "reference":
            # Distance to where the reference trajectory x_d(t) is now (phase included).
            position, velocity = state_distance(state, base.reference.state(t), scenario.enforced)
        else:
            free_angle = (scenario.enforced[0], False, *scenario.enforced[2:])
            position, velocity = state_distance(state, scenario.target_state, free_angle)
        return -self.weight * base.terminal_weight * (
            position / scenario.position_tolerance + velocity / scenario.velocity_tolerance
        )

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._potential = self._phi(info["state"], info["t"])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        potential = 0.0 if terminated else self._phi(info["state"], info["t"])
        shaping = self.gamma * potential - self._potential
        self._potential = potential
        info["reward_shaping"] = shaping
        return obs, reward + shaping, terminated, truncated, info
