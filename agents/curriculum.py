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

from baselines.floor_plan import floor_plan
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

    def __call__(self, scenario: Scenario, rng: np.random.Generator):
        if rng.random() >= self.fraction:
            return None
        if self.along == "reference":
            return float(rng.uniform(0.0, scenario.t_f)), None
        plan = floor_plan(scenario)
        k = int(rng.integers(len(plan.times) - 1))  # a grid time before t_f
        return float(plan.times[k]), plan.states[k]
