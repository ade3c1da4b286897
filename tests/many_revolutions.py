"""The many-revolution reproducers of the issue "Many revolutions" (docs/scenarios/many-revolutions.yml,
the scenarios a low-thrust user writes down first), shared by the reference, floor and controller tests.

Each carries the delta-V of an independent solution flown through OrbitTransferEnv (the issue's
measurement, km/s): the floor must succeed at or below it, up to the tests' grid margin.
"""

from __future__ import annotations

import functools
from pathlib import Path

from orbit_env import Scenario
from orbit_env.scenarios import load_scenario_file

SCENARIO_FILE = Path(__file__).resolve().parent.parent / "docs" / "scenarios" / "many-revolutions.yml"


@functools.cache
def _scenarios() -> dict[str, Scenario]:
    return {scenario.name: scenario for scenario in load_scenario_file(SCENARIO_FILE)}


def multi_revolution() -> Scenario:
    """7000 -> 7400 km circle to circle in 2.5 revolutions (theta_f = 15.558 rad), 0.01 g, 10 s grid."""
    return _scenarios()["multi-rev"]


def phasing() -> Scenario:
    """One circle, 7000 km, a whole turn plus 0.3 rad ahead (theta_f = 2 pi + 0.3), 0.05 g, 10 s grid."""
    return _scenarios()["phasing"]


def half_revolution() -> Scenario:
    """6600 -> 6800 km with theta_f = pi exactly (the Hohmann geometry) at the Hohmann time, 0.05 g."""
    return _scenarios()["half-rev"]


def spiral_raise() -> Scenario:
    """The 2.5-revolution raise with the polar angle free (orbit to orbit), 0.01 g, 10 s grid."""
    return _scenarios()["spiral-raise"]


#: The independent solutions' delta-V, km/s (the issue's measurements, flown through OrbitTransferEnv).
INDEPENDENT_DELTA_V = {"multi-rev": 0.206749, "phasing": 0.252659, "half-rev": 0.116202}
#: Whole revolutions each asks for besides its transfer angle.
REVOLUTIONS = {"multi-rev": 2, "phasing": 1, "half-rev": 0}
REPRODUCERS = (multi_revolution, phasing, half_revolution)
