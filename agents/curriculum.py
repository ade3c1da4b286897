"""Start curricula: training episodes that enter the problem part-way.

A policy that must reach 1 km and 1 m/s at t_f sees the end of an episode once per episode, after
hundreds of decisions; entering some episodes late (a reverse curriculum) lets it practise the
last burn as often as the first. :class:`PartWayStarts` is the batched environment's
``episode_starts``: with probability ``fraction`` an episode starts at a time drawn uniformly
from the scenario's [0, t_f), on the minimum-fuel trajectory (``along="floor"``: its state at one
of its grid times, the floor of :mod:`baselines.fuel_optimal`) or on the Lambert reference
(``along="reference"``: x_d(t0)). Checkpoint evaluations and every score still fly the full
episode from the scenario's own start.
"""

from __future__ import annotations

import numpy as np

from orbit_env import Scenario

#: Where the starts lie; agents.config.START_ALONG lists the same names.
ALONG = ("floor", "reference")


class PartWayStarts:
    """``episode_starts`` for :class:`~orbit_env.vector.BatchedOrbitTransferEnv`: see the module docstring.

    Args:
        fraction: probability that an episode enters part-way, in [0, 1].
        along: "floor" or "reference".
    """

    def __init__(self, fraction: float, along: str = "floor"):
        if not (isinstance(fraction, (int, float)) and 0.0 <= fraction <= 1.0):
            raise ValueError(f"fraction must be a number in [0, 1], got {fraction!r}")
        if along not in ALONG:
            raise ValueError(f"along must be one of {ALONG}, got {along!r}")
        self.fraction = float(fraction)
        self.along = along
        self._floors: dict[Scenario, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, scenario: Scenario, rng: np.random.Generator):
        if rng.random() >= self.fraction:
            return None
        if self.along == "reference":
            return float(rng.uniform(0.0, scenario.t_f)), None
        times, states = self._floor(scenario)
        k = int(rng.integers(len(times)))
        return float(times[k]), states[k]

    def _floor(self, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
        """The floor's grid times before t_f and its states there (solved once per scenario)."""
        if scenario not in self._floors:
            from baselines.fuel_optimal import fuel_optimal_solution

            solution = fuel_optimal_solution(scenario)
            self._floors[scenario] = (solution.times[:-1], solution.states[:-1])
        return self._floors[scenario]
