"""Canonical units of the two-body problem: length L, time T = sqrt(L^3 / mu), so that mu = 1.

One home for the nondimensionalization that the observation (``orbit_env.env.ObservationScale``,
L = the larger of the scenario's radii) and the optimal-control solvers (``baselines.min_energy``,
``baselines.fuel_optimal``: L = r(0)) both use. The polar state's components differ by ten orders
of magnitude in km and s (7e3 km against 1e-3 rad/s); in these units they are all of order one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CanonicalUnits:
    """Length ``length`` km and time ``time`` s with sqrt(length^3 / mu) = time (mu = 1 in these units)."""

    length: float
    time: float

    @classmethod
    def for_length(cls, length: float, mu: float) -> "CanonicalUnits":
        """The units with length ``length`` km for the gravitational parameter ``mu`` km^3/s^2."""
        return cls(length=length, time=math.sqrt(length**3 / mu))

    @classmethod
    def for_scenario(cls, scenario) -> "CanonicalUnits":
        """The solvers' units of a scenario: length r(0)."""
        return cls.for_length(scenario.initial_state[0], scenario.mu)

    @property
    def speed(self) -> float:
        """km/s per unit of speed: the circular speed at ``length``."""
        return self.length / self.time

    @property
    def state(self) -> np.ndarray:
        """Physical size of one unit of [r, theta, r_dot, theta_dot]: km, rad, km/s, rad/s."""
        return np.array([self.length, 1.0, self.speed, 1.0 / self.time])

    @property
    def acceleration(self) -> float:
        """km/s^2 per nondimensional acceleration unit."""
        return self.length / self.time**2

    @property
    def costate(self) -> np.ndarray:
        """Physical size of one unit of lambda_i = dJ/dX_i for J = 1/2 int |u|^2 dt (km^2/s^3)."""
        cost = self.acceleration**2 * self.time
        return cost / self.state
