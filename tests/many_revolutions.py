"""The many-revolution reproducers of the issue "Many revolutions" (scenarios a low-thrust user writes
down first), shared by the reference, floor and controller tests.

Each carries the delta-V of an independent solution flown through OrbitTransferEnv (the issue's
measurement, km/s): the floor must succeed at or below it, up to FLOOR_GRID_MARGIN.
"""

from __future__ import annotations

import math

from orbit_env import Scenario
from orbit_env.constants import G0
from orbit_env.kepler import circular_state
from orbit_env.scenarios import circle_to_circle_time


def multi_revolution() -> Scenario:
    """7000 -> 7400 km circle to circle in 2.5 revolutions (theta_f = 15.558 rad), 0.01 g, 10 s grid."""
    return Scenario(name="multi-rev", initial_state=circular_state(7000.0, 0.0),
                    target_state=circular_state(7400.0, 15.558), t_f=15055.0, thrust_limit=0.01 * G0,
                    control_step=10.0, max_integration_step=10.0,
                    description="2.5 revolutions, 7000 -> 7400 km, 0.01 g")


def phasing() -> Scenario:
    """One circle, 7000 km, a whole turn plus 0.3 rad ahead (theta_f = 2 pi + 0.3), 0.05 g, 10 s grid."""
    return Scenario(name="phasing", initial_state=circular_state(7000.0, 0.0),
                    target_state=circular_state(7000.0, 2.0 * math.pi + 0.3), t_f=5829.0, thrust_limit=0.05 * G0,
                    control_step=10.0, max_integration_step=10.0,
                    description="phasing on 7000 km: one turn and 0.3 rad, 0.05 g")


def half_revolution() -> Scenario:
    """6600 -> 6800 km with theta_f = pi exactly (the Hohmann geometry) at the Hohmann time, 0.05 g."""
    return Scenario(name="half-rev", initial_state=circular_state(6600.0, 0.0),
                    target_state=circular_state(6800.0, math.pi),
                    t_f=circle_to_circle_time(6600.0, math.pi, r_final=6800.0), thrust_limit=0.05 * G0,
                    control_step=10.0, max_integration_step=10.0,
                    description="half a revolution, 6600 -> 6800 km, 0.05 g")


#: The independent solutions' delta-V, km/s (the issue's measurements, flown through OrbitTransferEnv).
INDEPENDENT_DELTA_V = {"multi-rev": 0.206749, "phasing": 0.252659, "half-rev": 0.116202}
#: Whole revolutions each asks for besides its transfer angle.
REVOLUTIONS = {"multi-rev": 2, "phasing": 1, "half-rev": 0}
REPRODUCERS = (multi_revolution, phasing, half_revolution)
