"""Impulsive Lambert transfer (the paper's "LO"): the two-burn solution on the reference orbit.

Its delta-V, the sum of the impulsive burns' magnitudes, is the paper's comparison point
(Table 3: 0.321066 km/s for Example 1; 1.368 km/s for the apogee kick). Impulses violate any thrust
bound, so as a policy it flies the *finite-burn* approximation: each burn at full thrust along the
impulse's inertial direction, for |dv| / u_max seconds, starting at the burn time (the first) or
ending at it (a burn at t_f). The harness reports the analytic figure as this method's delta-V and
the flown episode beside it; the flown episode is not expected to meet the success criterion.
"""

from __future__ import annotations

import math

import numpy as np

from baselines.base import ReferenceController
from orbit_env import Scenario


class ImpulsiveLambert(ReferenceController):
    """The impulsive two-burn transfer along the scenario's reference, flown as finite burns."""

    name = "impulsive"

    def __init__(self, scenario: Scenario | str) -> None:
        super().__init__(scenario)
        self.delta_v_analytic = self.scenario.reference_trajectory.impulsive_delta_v

    def _start_episode(self, state, target, t):
        scenario = super()._start_episode(state, target, t)
        reference = scenario.reference_trajectory
        limit = scenario.thrust_limit
        burns = []
        for time, dv in zip(reference.burn_times, reference.burn_delta_v):
            duration = float(np.linalg.norm(dv)) / limit
            start = time if time < scenario.t_f else time - duration
            burns.append((start, start + duration, np.asarray(dv) / max(np.linalg.norm(dv), 1e-300)))
        return {"burns": burns, "dt": scenario.control_step, "limit": limit}

    def _thrust(self, state, t, memory):
        dt, limit = memory["dt"], memory["limit"]
        thrust_xy = np.zeros(2)
        for start, stop, direction in memory["burns"]:
            overlap = max(0.0, min(stop, t + dt) - max(start, t))
            thrust_xy += direction * limit * min(1.0, overlap / dt)
        theta = float(state[1])
        c, s = math.cos(theta), math.sin(theta)
        # Inertial thrust to the local polar frame at the current position.
        return np.array([thrust_xy[0] * c + thrust_xy[1] * s, -thrust_xy[0] * s + thrust_xy[1] * c])
