"""Many revolutions and the half revolution, end to end: the floor and the controllers on the
issue's reproducers (tests/many_revolutions.py), against an independent solution's delta-V.

Lower bounds: Hohmann for circle-to-circle radii (the optimal impulsive transfer between coplanar
circles for ratios below 11.94, over any time and phasing; finite thrust cannot beat impulses).
Upper references: the issue's independent solutions flown through OrbitTransferEnv (continuous
burns, so the floor on its 10 s ZOH grid may exceed them by the grid's cost, FLOOR_GRID_MARGIN).
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np
import pytest

from baselines.methods import load_method
from baselines.fuel_optimal import (FuelOptimalError, FuelOptimalInfeasibleError, FuelOptimalUndecidedError,
                                    fuel_optimal_solution, load_solution, solve_fuel_optimal)
from baselines.harness import run_episode
from independent_min_fuel import fly_zoh
from many_revolutions import INDEPENDENT_DELTA_V, half_revolution, multi_revolution, phasing, spiral_raise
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
#: The expected miss that costs 22 s to show (the burn plan's thrust continuation runs down before
#: it fails) runs with -m slow; it stays listed in EXPECTED_MISSES either way.
SLOW_TO_MISS = {("multi-rev", "sliding_mode_strict")}
FLOWN = [pytest.param(name, method, marks=[pytest.mark.slow] if (name, method) in SLOW_TO_MISS else [])
         for name in ("half-rev", "phasing", "multi-rev") for method in ("sliding_mode_strict", "min_energy", "fbl_lq")]
EXPECTED_MISSES = {
    ("phasing", "fbl_lq"): "the time-varying LQ on the one-revolution phasing arc lands 11 km off (measured 2026-12-23)",
    ("multi-rev", "fbl_lq"): "at 0.01 g over 2.5 revolutions the LQ tracking saturates and falls behind the "
                             "reference by ~1,000 km in radius (6,206 km off at t_f, measured 2026-12-23)",
    ("multi-rev", "sliding_mode_strict"): "its finite-burn plan of the two ~1,000 s burns at 0.01 g does not "
                                          "converge: BurnPlanDivergedError (measured 2026-12-23)",
}


@pytest.mark.parametrize(("name", "method"), FLOWN)
def test_controllers_fly_the_reproducers_and_spend_at_least_the_floor(name, method):
    factory = load_method(method)
    make = {"multi-rev": multi_revolution, **FAST}[name]
    if (name, method) in EXPECTED_MISSES:
        # A miss either flies and misses or says why in one error family (a ValueError).
        try:
            scenario = factory.scenario_for_protocol(make(), "strict")
            episode = run_episode(factory(scenario), scenario, method=method)
        except ValueError:
            return
        assert not episode.success, f"{method} now succeeds on {name}: remove it from EXPECTED_MISSES"
        return
    scenario = factory.scenario_for_protocol(make(), "strict")
    episode = run_episode(factory(scenario), scenario, method=method)
    assert episode.success, f"{method} misses {name}: {episode.terminal_error}"
    floor = _cached_multi_revolution_floor() if name == "multi-rev" else _floor(name)
    assert episode.delta_v_t_f_km_s >= floor.delta_v * (1.0 - 1e-9)


# -- 2.5 revolutions: the floor from its cache (a 1,506-step solve of ~4 minutes here) ------------

MULTI_REVOLUTION_CACHE = Path(__file__).parent / "data" / "fuel_optimal_multi-rev.npz"


@functools.cache
def _cached_multi_revolution_floor():
    solution = load_solution(multi_revolution(), MULTI_REVOLUTION_CACHE)
    assert solution is not None, "tests/data/fuel_optimal_multi-rev.npz is missing or stale (regenerate: pytest -m slow)"
    return solution


def test_the_cached_multi_revolution_floor_flies_and_is_at_or_below_the_independent_solution():
    scenario = multi_revolution()
    solution = _cached_multi_revolution_floor()
    # Flown again on loading by the environment's integrator, and here by a second one
    # (SciPy's DOP853 on the Cartesian equations, tests/independent_min_fuel.py): the target in
    # either, turns included.
    assert solution.terminal_error.success
    arrival = fly_zoh(scenario, solution.times, solution.controls)
    assert scenario.terminal_error(arrival).success
    assert arrival[1] == pytest.approx(scenario.target_state[1], abs=1e-3)
    assert solution.delta_v <= INDEPENDENT_DELTA_V["multi-rev"] * (1.0 + FLOOR_GRID_MARGIN)
    assert solution.delta_v >= hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0])
    conditions = solution.stats["necessary_conditions"]
    assert conditions["primer_violation"] <= conditions["tolerance"]


@pytest.mark.slow
def test_the_multi_revolution_floor_regenerates_its_cache():
    scenario = multi_revolution()
    solved = solve_fuel_optimal(scenario)
    assert solved.delta_v == pytest.approx(_cached_multi_revolution_floor().delta_v, rel=1e-6)


# -- a verdict within a stated time -----------------------------------------------------------------

#: What a solve may overrun its time limit by: the IPOPT call under way is stopped at the limit
#: (max_wall_time) and the stages check it in between; one flight through the integrator after.
TIME_LIMIT_SLACK_S = 5.0


def test_a_solve_that_runs_out_of_time_says_undecided_within_the_limit():
    limit = 0.5
    started = time.perf_counter()
    with pytest.raises(FuelOptimalUndecidedError, match=r"no verdict on 'half-rev' \(time_limit 0.5 s") as caught:
        solve_fuel_optimal(half_revolution(), time_limit=limit)
    assert time.perf_counter() - started < limit + TIME_LIMIT_SLACK_S
    assert caught.value.seconds is not None and not isinstance(caught.value, FuelOptimalInfeasibleError)


def test_running_out_of_iterations_is_undecided_not_a_generic_failure():
    with pytest.raises(FuelOptimalUndecidedError, match="Maximum_Iterations_Exceeded"):
        solve_fuel_optimal(half_revolution(), max_iter=2)


@pytest.mark.parametrize("limit", [0, -1.0, float("nan"), float("inf"), True, "60"])
def test_a_bad_time_limit_is_refused(limit):
    with pytest.raises(FuelOptimalError, match="time_limit"):
        solve_fuel_optimal(half_revolution(), time_limit=limit)


def test_numpy_numbers_are_options_like_python_ones():
    import numpy as np

    # The options are checked on a cache hit too (the paper's cached floor answers at once).
    solution = fuel_optimal_solution("paper-leo", tol=np.float64(1e-10), max_iter=np.int64(3000),
                                     time_limit=np.float32(600.0))
    assert solution.from_cache and solution.terminal_error.success


# -- the Q-law (baselines/q_law.py) ------------------------------------------------------------------


def test_the_q_law_flies_the_angle_free_raise_within_the_bound_and_above_hohmann():
    from baselines.q_law import QLawController

    scenario = spiral_raise()
    episode = run_episode(QLawController(scenario), scenario, method="q_law")
    assert episode.success, episode.terminal_error
    # Finite thrust never beats Hohmann between two circles (any time, any phasing).
    assert episode.delta_v_t_f_km_s >= hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0])
    thrust = np.linalg.norm(np.asarray(episode.thrusts), axis=-1)
    assert np.all(thrust <= scenario.thrust_limit * (1.0 + 1e-12))
    # Measured 0.381 km/s (1.84 x Hohmann, docs/floor.md); a regression past 2 x is a bug here.
    assert episode.delta_v_t_f_km_s <= 2.0 * hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0])


def test_the_q_law_does_not_phase_so_an_enforced_angle_is_missed():
    # Listed, not hidden: the law transfers orbit to orbit; the 2.5-revolution rendezvous arrives
    # on the orbit (radius within a kilometre) but thousands of kilometres from the point.
    from baselines.q_law import QLawController

    scenario = multi_revolution()
    episode = run_episode(QLawController(scenario), scenario, method="q_law")
    assert not episode.success
    assert abs(episode.terminal_error["r_km"]) < scenario.position_tolerance


def test_the_q_law_refuses_a_target_off_a_bound_orbit():
    from baselines.q_law import QLawController, QLawError

    escaping = spiral_raise().replace(target_state=(7400.0, 15.558, 0.0, 0.0016))  # r theta_dot above escape
    with pytest.raises(QLawError, match="not on a bound orbit"):
        QLawController(escaping)
