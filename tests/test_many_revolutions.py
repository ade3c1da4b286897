"""Many revolutions and the half revolution, end to end: the floor and the controllers on the
issue's reproducers (tests/many_revolutions.py), against an independent solution's delta-V.

Lower bounds: Hohmann for circle-to-circle radii (the optimal impulsive transfer between coplanar
circles for ratios below 11.94, over any time and phasing; finite thrust cannot beat impulses).
Upper references: the issue's independent solutions flown through OrbitTransferEnv (continuous
burns, so the floor on its 10 s ZOH grid may exceed them by the grid's cost, FLOOR_GRID_MARGIN).
"""

from __future__ import annotations

import functools

import pytest

from baselines.evaluate import load_method
from baselines.fuel_optimal import fuel_optimal_solution
from baselines.harness import run_episode
from many_revolutions import INDEPENDENT_DELTA_V, half_revolution, phasing
from orbit_env.scenarios import hohmann_delta_v

#: What a 10 s zero-order-hold grid may cost over continuous burns, relative: the grid's cost is
#: second order in the step (paper-leo: 30 s steps cost 0.014 % over 1 s ones, docs/ppo.md), so
#: ~0.002 % at 10 s; ten times that.
FLOOR_GRID_MARGIN = 2e-4

FAST = {"half-rev": half_revolution, "phasing": phasing}


@functools.cache
def _floor(name):
    return fuel_optimal_solution(FAST[name](), use_cache=False)


@pytest.mark.parametrize("name", sorted(FAST))
def test_the_floor_solves_the_reproducer_at_or_below_the_independent_solution(name):
    solution = _floor(name)
    scenario = FAST[name]()
    assert solution.terminal_error.success
    assert solution.delta_v <= INDEPENDENT_DELTA_V[name] * (1.0 + FLOOR_GRID_MARGIN)
    assert solution.delta_v >= hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0])
    conditions = solution.stats["necessary_conditions"]
    assert conditions["primer_violation"] <= conditions["tolerance"]


# Each reproducer with the methods that must fly it at the strict protocol; the misses are listed.
FLOWN = [("half-rev", "sliding_mode_strict"), ("half-rev", "min_energy"), ("half-rev", "fbl_lq"),
         ("phasing", "sliding_mode_strict"), ("phasing", "min_energy"), ("phasing", "fbl_lq")]
EXPECTED_MISSES = {
    ("phasing", "fbl_lq"): "the time-varying LQ on the one-revolution phasing arc lands 11 km off (measured 2026-12-23)",
}


@pytest.mark.parametrize(("name", "method"), FLOWN)
def test_controllers_fly_the_reproducers_and_spend_at_least_the_floor(name, method):
    factory = load_method(method)
    scenario = factory.scenario_for_protocol(FAST[name](), "strict")
    episode = run_episode(factory(scenario), scenario, method=method)
    if (name, method) in EXPECTED_MISSES:
        assert not episode.success, f"{method} now succeeds on {name}: remove it from EXPECTED_MISSES"
        return
    assert episode.success, f"{method} misses {name}: {episode.terminal_error}"
    assert episode.delta_v_t_f_km_s >= _floor(name).delta_v * (1.0 - 1e-9)
