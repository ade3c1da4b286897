"""Canonical units for the optimal-control solvers: mu = 1, length r(0), time 1/n(0)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orbit_env import Scenario


@dataclass(frozen=True)
class CanonicalUnits:
    """Nondimensionalization: length L = r(0) km, time T = sqrt(L^3 / mu) s, so mu = 1.

    Solvers work in these units because the polar state's components differ by ten orders of
    magnitude in km and s (7e3 km against 1e-3 rad/s), which ruins their conditioning.
    """

    length: float
    time: float

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> "CanonicalUnits":
        length = scenario.initial_state[0]
        return cls(length=length, time=math.sqrt(length**3 / scenario.mu))

    @property
    def state(self) -> np.ndarray:
        """Physical size of one unit of [r, theta, r_dot, theta_dot]: km, rad, km/s, rad/s."""
        return np.array([self.length, 1.0, self.length / self.time, 1.0 / self.time])

    @property
    def acceleration(self) -> float:
        """km/s^2 per nondimensional acceleration unit."""
        return self.length / self.time**2

    @property
    def costate(self) -> np.ndarray:
        """Physical size of one unit of lambda_i = dJ/dX_i for J = 1/2 int |u|^2 dt (km^2/s^3)."""
        cost = self.acceleration**2 * self.time
        return cost / self.state
