"""The minimum-fuel floor (baselines.fuel_optimal) against an independent solution.

The independent solution (tests/independent_min_fuel.py) is a parametric N-burn shooting on the
continuous-time equations with SciPy only (solve_ivp + SLSQP): no CasADi, no environment
integrator, no starting point from the floor. The floor is the optimum of the environment's ZOH /
RK4 discretization, so the two differ by the discretization's O(dt^2) cost, which is also
predicted here from the floor's own switching steps (see :func:`predicted_zoh_gap`) and checked.

Units: km, s, rad, km/s, km/s^2.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import independent_min_fuel as imf
from baselines.fuel_optimal import fuel_optimal_solution, solve_fuel_optimal
from benchmarks.floor_speed import cases
from orbit_env import MU_EARTH, SCENARIOS
from orbit_env.kepler import circular_state
from orbit_env.scenarios import circle_to_circle_time

#: The project's accuracy requirement: the ZOH grid and RK4 differ from the continuous optimum by
#: O(dt^2) (measured: 3e-7 on the 1 s grid of Example 1, 7e-5 on a 10 s grid).
RELATIVE_TOLERANCE = 1e-4
#: The measured gap (floor - independent) must match the first-order model of the ZOH switching
#: loss to this fraction of the model, plus an absolute slack (relative to delta-V) for the
#: model's higher-order terms and the two solvers' tolerances.
GAP_MODEL_FRACTION = 0.2
GAP_MODEL_SLACK = 2e-8
#: The independent solution's own final-state miss when flown by a second integration (Cartesian
#: instead of polar), km and km/s: far below the scenarios' tolerances (1 km, 1e-3 km/s), so the
#: optimizer's constraints are met to integration precision.
FLOWN_POSITION_KM = 1e-6
FLOWN_VELOCITY_KM_S = 1e-9
#: Truncating the direction law's Legendre series at degree 3 vs 4 changes delta-V by less than
#: this (relative): the parametrization is converged.
DEGREE_CONVERGENCE = 1e-9
#: The continuous problem is symmetric under time reversal (and reflection): the inward mirror of
#: Example 1 has the same optimum, to the optimizer's precision (relative).
MIRROR_TOLERANCE = 1e-9

MODULE = Path(__file__).with_name("independent_min_fuel.py")
#: Issue #10's target for a LEO-class transfer on a 1 s grid, on this project's 2-core machines
#: (measured 6-9 s; the full 18,000-step LEO -> GEO case is in benchmarks/floor_speed.py).
LEO_ONE_SECOND_GRID_TARGET_S = 30.0
#: A floor solved through two coarser grids agrees with the cached direct-coarse solve to IPOPT's
#: precision (measured 2e-15 relative on Example 1).
REFINED_AGREES_WITH_CACHE = 1e-9
#: Its target for a raise to GEO over several hours (measured 52 s for the 18,000-step case).
GEO_RAISE_TARGET_S = 300.0
#: The transfers of the floor's speed targets (benchmarks/floor_speed.py).
SPEED_CASES = cases()


def predicted_zoh_gap(solution) -> float:
    """First-order cost (km/s) of the ZOH grid against the continuous optimum, from the floor's steps.

    At a switch the continuous optimum thrusts fully on the fraction s of a step where the primer
    magnitude |p| exceeds 1; a ZOH step can only spread throttle s over the whole step. With |p| - 1
    linear across the step (slope q), the primer's first-order cost of that difference is
    u_max * q * dt^2 * s (1 - s) / 2 per switching step (positive: the grid costs more).
    q is the central difference of |p| over the neighbouring steps.
    """
    magnitude = np.linalg.norm(solution.primer, axis=1)
    dt = np.diff(solution.times)
    total = 0.0
    for k in solution.switching_steps:
        lo, hi = max(k - 1, 0), min(k + 1, magnitude.size - 1)
        slope = abs(magnitude[hi] - magnitude[lo]) / (solution.times[hi] + 0.5 * dt[hi] - solution.times[lo] - 0.5 * dt[lo])
        s = solution.throttle[k]
        total += solution.scenario.thrust_limit * slope * dt[k] ** 2 * s * (1.0 - s) / 2.0
    return total


def assert_matches_floor(floor, independent):
    """Relative agreement, the gap model, and the burn structure of floor vs independent."""
    relative = (floor.delta_v - independent.delta_v) / independent.delta_v
    assert abs(relative) <= RELATIVE_TOLERANCE, (floor.delta_v, independent.delta_v, relative)
    predicted = predicted_zoh_gap(floor) / independent.delta_v
    assert abs(relative - predicted) <= GAP_MODEL_FRACTION * predicted + GAP_MODEL_SLACK, (relative, predicted)
    # Same bang-off-bang structure: the burns switch within one control step of each other.
    burns = [b for b in independent.burns if b[1] - b[0] > 0.0]
    assert len(floor.burns) == len(burns)
    step = floor.scenario.control_step
    for mine, theirs in zip(burns, floor.burns):
        assert abs(mine[0] - theirs.start) <= step and abs(mine[1] - theirs.end) <= step, (mine, theirs)


def assert_flies(independent):
    """The independent solution, flown by a separate Cartesian integration, meets the target."""
    scenario = independent.scenario
    error = scenario.terminal_error(imf.fly_cartesian(independent))
    assert error.success
    assert error.position_km <= min(FLOWN_POSITION_KM, scenario.position_tolerance)
    assert error.velocity_km_s <= min(FLOWN_VELOCITY_KM_S, scenario.velocity_tolerance)


def inward_mirror():
    """Example 1 backwards: 7378 -> 6778 km circular in the same t_f, theta_f = n(a_bar) t_f."""
    leo = SCENARIOS["paper-leo"]
    theta_f = math.sqrt(MU_EARTH / 7078.0**3) * leo.t_f
    return leo.replace(name="leo-inward", initial_state=circular_state(7378.0, 0.0),
                       target_state=circular_state(6778.0, theta_f))


def untuned_leo():
    """A circle-to-circle LEO transfer nobody tuned for: 6900 -> 7400 km over 2.9 rad, 10 s grid."""
    return SCENARIOS["paper-leo"].replace(
        name="leo-6900-7400",
        initial_state=circular_state(6900.0, 0.0),
        target_state=circular_state(7400.0, 2.9),
        t_f=circle_to_circle_time(6900.0, 2.9, r_final=7400.0),
        control_step=10.0,
        max_integration_step=10.0,
    )


@pytest.fixture(scope="module")
def leo_independent():
    return imf.solve_independent(SCENARIOS["paper-leo"])


def test_independent_module_uses_none_of_the_floor():
    tree = ast.parse(MODULE.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
    forbidden = [m for m in imported if m.split(".")[0] in ("baselines", "casadi") or m.startswith("orbit_env")]
    assert not forbidden, forbidden


def test_paper_leo_floor_matches_independent(leo_independent):
    floor = fuel_optimal_solution(SCENARIOS["paper-leo"])
    assert_matches_floor(floor, leo_independent)
    assert_flies(leo_independent)
    # Every final component is enforced: the polar angle lands on the reference revolution.
    assert leo_independent.target[1] == pytest.approx(2.9496, abs=1e-12)
    assert np.all(np.abs(leo_independent.residual) < [1e-8, 1e-11, 1e-11, 1e-14])


def test_paper_leo_direction_law_is_converged(leo_independent):
    """A cubic direction law (the default) is as good as a quartic one, solved from the same guess."""
    quartic = imf.solve_independent(SCENARIOS["paper-leo"], degree=4)
    assert quartic.degree == 4 and leo_independent.degree == 3
    assert abs(quartic.delta_v - leo_independent.delta_v) <= DEGREE_CONVERGENCE * leo_independent.delta_v


def test_paper_leo_floor_controls_fly_continuously():
    """The floor's ZOH history through a continuous integration (not RK4) still meets the target."""
    floor = fuel_optimal_solution(SCENARIOS["paper-leo"])
    final = imf.fly_zoh(floor.scenario, floor.times, floor.controls)
    error = floor.scenario.terminal_error(final)
    assert error.success and error.position_km <= FLOWN_POSITION_KM and error.velocity_km_s <= FLOWN_VELOCITY_KM_S


def test_paper_geo_floor_matches_independent():
    """The apogee kick (theta free, 0.1 s grid): the trim burn before t_f pays, as in the floor."""
    scenario = SCENARIOS["paper-geo"]
    delta_v, details = imf.independent_floor(scenario)
    independent = details["solution"]
    assert not scenario.enforced[1] and independent.residual[1] == 0.0
    assert details["candidates"][1] < details["candidates"][0]
    assert delta_v == details["candidates"][1]
    floor = fuel_optimal_solution(scenario)
    assert_matches_floor(floor, independent)
    assert_flies(independent)


def test_untuned_circle_to_circle_floor_matches_independent():
    scenario = untuned_leo()
    floor = solve_fuel_optimal(scenario)
    independent = imf.solve_independent(scenario)
    assert_matches_floor(floor, independent)
    assert_flies(independent)


def test_inward_mirror_of_example_1(leo_independent):
    """Time reversal: the inward transfer costs what Example 1 does (floor 0.340669 km/s)."""
    independent = imf.solve_independent(inward_mirror())
    assert_flies(independent)
    assert abs(independent.delta_v - leo_independent.delta_v) <= MIRROR_TOLERANCE * leo_independent.delta_v
    floor = fuel_optimal_solution(SCENARIOS["paper-leo"])
    assert abs(floor.delta_v - independent.delta_v) <= RELATIVE_TOLERANCE * independent.delta_v
    # The burns swap: the inward first burn is Example 1's last, reversed.
    (s1, e1), (s2, e2) = independent.burns
    (l1, m1), (l2, m2) = leo_independent.burns
    assert e1 - s1 == pytest.approx(m2 - l2, rel=1e-6) and e2 - s2 == pytest.approx(m1 - l1, rel=1e-6)


def test_one_second_grid_raise_solved_coarse_to_fine_matches_independent():
    """The README's 6900 -> 7400 km raise on its 1 s grid (2,900 steps): solved from the 10 s grid,
    within 1e-4 of the independent solution and on the ZOH gap model."""
    scenario = SPEED_CASES["raise-6900-7400"]
    floor = solve_fuel_optimal(scenario)
    assert floor.stats["stages"]["coarse"]["n_steps"] == 290
    assert floor.stats["solve_seconds"] <= LEO_ONE_SECOND_GRID_TARGET_S
    independent = imf.solve_independent(scenario)
    assert_matches_floor(floor, independent)
    assert_flies(independent)


def test_two_levels_of_coarsening_land_on_the_cached_floor(monkeypatch):
    """Example 1's 2,783-step grid with the direct limit at 250 steps: solved 28 -> 279 -> 2,783,
    the recursion the 18,000-step case below takes, on the cached floor (the default suite's check
    of it; the 18,000-step case itself is marked slow)."""
    from baselines import fuel_optimal

    monkeypatch.setattr(fuel_optimal, "DIRECT_STEPS", 250)
    floor = solve_fuel_optimal(SCENARIOS["paper-leo"], progress=False)
    assert floor.stats["stages"]["coarse"]["n_steps"] == 279
    assert floor.stats["stages"]["coarse"]["stages"]["coarse"]["n_steps"] == 28
    assert floor.delta_v == pytest.approx(fuel_optimal.fuel_optimal_solution(SCENARIOS["paper-leo"]).delta_v,
                                          rel=REFINED_AGREES_WITH_CACHE)


@pytest.mark.slow
def test_leo_to_geo_raise_solved_coarse_to_fine_matches_independent():
    """6778 -> 42164 km in 5 h at 1 g, polar angle free, on a 1 s grid (18,000 steps, solved
    180 -> 1,800 -> 18,000): it raised on this grid before (it solved on a 10 s grid only)."""
    scenario = SPEED_CASES["leo-geo-5h"]
    floor = solve_fuel_optimal(scenario)
    assert floor.stats["n_steps"] == 18_000
    assert floor.stats["stages"]["coarse"]["n_steps"] == 1_800
    assert floor.stats["stages"]["coarse"]["stages"]["coarse"]["n_steps"] == 180
    assert floor.stats["solve_seconds"] <= GEO_RAISE_TARGET_S
    independent = imf.solve_independent(scenario)
    assert_matches_floor(floor, independent)
    assert_flies(independent)
