"""Families feasible by construction, their held-out test splits, the floors cached for them, and
the floor on the feasible problems where it used to fail."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from baselines import fuel_optimal
from baselines.fuel_optimal import (
    NECESSARY_CONDITION_TOLERANCE,
    TEST_SPLIT_SIZE,
    fuel_optimal_solution,
    load_family_solution,
    save_family_solutions,
    solve_fuel_optimal,
)
from orbit_env import ENV_IDS, MU_EARTH, SCENARIOS, Scenario, ScenarioFamily, circular_state
from orbit_env.scenarios import circle_to_circle_time, hohmann_delta_v

FAMILIES = {name: s for name, s in SCENARIOS.items() if isinstance(s, ScenarioFamily)}
#: The floors of these test splits are still being solved (resume with
#: `python -m baselines.fuel_optimal --regenerate --family ID`); the completeness test of each
#: is an expected failure until its file holds all TEST_SPLIT_SIZE members.
INCOMPLETE_TEST_SPLITS: set[str] = set()
#: A floor is solved to IPOPT's 1e-10; two solves of one problem agree far below this.
FLOOR_RELATIVE = 1e-6


def _cached_count(family: ScenarioFamily) -> int:
    """How many of the test split's first members have a cached floor (the file keeps them in order)."""
    count = 0
    for member in family.members("test", TEST_SPLIT_SIZE):
        if load_family_solution(member) is None:
            break
        count += 1
    return count


def test_three_families_each_with_a_gymnasium_id():
    assert {"random-leo", "random-leo-lower", "random-meo"} <= set(FAMILIES)
    for name in FAMILIES:
        env = gym.make(ENV_IDS[name])
        obs, info = env.reset(seed=3)
        assert env.observation_space.contains(obs)
        assert FAMILIES[name].contains(env.unwrapped.scenario)
        env.close()


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_every_draw_meets_the_documented_margins(name):
    family = FAMILIES[name]
    rng = np.random.default_rng(123)
    for _ in range(40):
        scenario = family.sample(rng)
        figures = family.margins(scenario)
        assert figures["impulsive_ratio"] <= family.max_impulsive_ratio
        assert figures["burn_fraction"] <= family.max_burn_fraction
        # Hohmann is a lower bound on any transfer between the two circles.
        assert scenario.reference_trajectory.impulsive_delta_v >= hohmann_delta_v(
            scenario.initial_state[0], scenario.target_state[0]) * (1 - 1e-12)
        assert family.contains(scenario)


def test_direction_of_the_leo_families():
    for scenario in FAMILIES["random-leo"].members("test", 10):
        assert scenario.target_state[0] > scenario.initial_state[0]
    for scenario in FAMILIES["random-leo-lower"].members("test", 10):
        assert scenario.target_state[0] < scenario.initial_state[0]


def test_splits_are_deterministic_named_and_disjoint():
    family = FAMILIES["random-leo"]
    test = family.members("test", 20)
    again = family.members("test", 20)
    assert [s.initial_state + s.target_state for s in test] == [s.initial_state + s.target_state for s in again]
    assert test[7].name == "random-leo/test/7"
    train = family.members("train", 200)
    test_points = {(s.initial_state[0], s.target_state[0], s.t_f) for s in test}
    assert not test_points & {(s.initial_state[0], s.target_state[0], s.t_f) for s in train}
    # Train member i is the draw of reset(seed=i), the one training sees.
    env = gym.make(ENV_IDS["random-leo"])
    env.reset(seed=11)
    drawn = env.unwrapped.scenario
    assert drawn.target_state == train[11].target_state and drawn.t_f == train[11].t_f
    env.close()


def test_family_membership_rejects_other_physics():
    family = FAMILIES["random-leo"]
    member = family.member("test", 0)
    assert family.contains(member.replace(control_step=1.0))  # the grid is checked elsewhere
    assert not family.contains(member.replace(thrust_limit=0.05 * member.thrust_limit / 0.1))
    assert not family.contains(member.replace(t_f=member.t_f * 1.2))
    assert not FAMILIES["random-leo-lower"].contains(member)
    assert not family.contains(SCENARIOS["paper-geo"])


def test_impossible_margins_are_a_clear_error():
    family = FAMILIES["random-leo"]
    import dataclasses

    tight = dataclasses.replace(family, max_impulsive_ratio=0.5)  # below Hohmann: nothing qualifies
    with pytest.raises(ValueError, match="missed the feasibility margins"):
        tight.sample(np.random.default_rng(0))
    with pytest.raises(ValueError, match="split must be one of"):
        family.member("validation", 0)
    with pytest.raises(ValueError, match=r"index must be in \[0, "):
        family.member("test", -1)


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_cached_test_floors_match_their_members_and_are_flown(name):
    """Every cached floor is hash-checked against its member and meets the criterion when flown."""
    family = FAMILIES[name]
    count = _cached_count(family)
    members = family.members("test", count)
    for scenario in members:
        solution = load_family_solution(scenario)
        assert solution is not None, f"{scenario.name}: cached floor does not match the member"
        assert solution.terminal_error.success
        assert np.all(np.hypot(*solution.controls.T) <= scenario.thrust_limit * (1 + 1e-12))
        # Never below the impulsive bound between the two circles.
        assert solution.delta_v >= hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0])
    # Another member's key does not match: the cache is keyed by the physics, not the name.
    if count >= 2:
        impostor = members[1].replace(name=members[0].name)
        assert load_family_solution(impostor) is None


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.xfail(strict=True, reason="floors still being regenerated"))
    if n in INCOMPLETE_TEST_SPLITS else n for n in sorted(FAMILIES)
])
def test_test_split_floors_are_all_cached(name):
    """The aim: the floor solves every member of every test split (so the split is feasible)."""
    assert _cached_count(FAMILIES[name]) == TEST_SPLIT_SIZE


# -- the floor on feasible problems where it used to fail ----------------------------------------
def _old_random_leo_seed_20() -> Scenario:
    """`RandomLEO-v0` reset(seed=20) before the families were made feasible (10 s grid)."""
    r0, rf, angle, t_f = 6924.060770104127, 7068.917367842354, 2.121719692576442, 1975.5984168090822
    return Scenario(name="old-random-leo-20", initial_state=circular_state(r0, 0.0),
                    target_state=circular_state(rf, angle), t_f=t_f, thrust_limit=SCENARIOS["paper-leo"].thrust_limit,
                    control_step=10.0, max_integration_step=10.0)


def _check_floor(solution):
    assert solution.terminal_error.success
    conditions = solution.stats["necessary_conditions"]
    assert conditions["primer_violation"] <= NECESSARY_CONDITION_TOLERANCE
    assert conditions["direction_error_rad"] <= 1e-6
    assert np.all(np.hypot(*solution.controls.T) <= solution.scenario.thrust_limit * (1 + 1e-12))


def test_floor_solves_the_old_random_leo_seed_20():
    """It raised 'did not settle on a switching structure' (a 2-cycle of the polish)."""
    solution = solve_fuel_optimal(_old_random_leo_seed_20())
    _check_floor(solution)
    assert len(solution.burns) == 2
    # A direct grid: both starts ran, each to a checked optimum, and they agree.
    starts = solution.stats["stages"]["starts"]
    assert set(starts["burn_time_s"]) == {"throttle_angle", "smoothing"} and not starts["failed"]
    assert starts["relative_difference"] <= FLOOR_RELATIVE and not starts["disagree"]


def test_disagreeing_starts_are_reported_and_the_cheaper_kept(monkeypatch, capsys):
    """With the agreement threshold at 0 any difference counts: the report path is exercised."""
    monkeypatch.setattr(fuel_optimal, "STARTS_AGREE", 0.0)
    solution = solve_fuel_optimal(FAMILIES["random-leo"].member("test", 10), progress=False)
    starts = solution.stats["stages"]["starts"]
    times = starts["burn_time_s"]
    assert starts["disagree"] and starts["relative_difference"] > 0.0
    assert times[starts["kept"]] == min(times.values())
    assert solution.delta_v == pytest.approx(min(times.values()) * solution.scenario.thrust_limit, rel=1e-12)
    assert "the two starts found different optima" in capsys.readouterr().err


def test_coarse_to_fine_lands_on_the_direct_floor(monkeypatch):
    """A family member's 300-step grid forced coarse to fine (from steps of 100 s) reaches the
    floor the direct solve cached for it."""
    monkeypatch.setattr(fuel_optimal, "DIRECT_STEPS", 100)
    scenario = FAMILIES["random-leo"].member("test", 0)
    solution = solve_fuel_optimal(scenario)
    assert solution.stats["stages"]["coarse"]["n_steps"] == math.ceil(solution.stats["n_steps"] / 10)
    _check_floor(solution)
    assert solution.delta_v == pytest.approx(load_family_solution(scenario).delta_v, rel=FLOOR_RELATIVE)


def test_a_failed_refinement_falls_back_to_the_direct_solve(monkeypatch):
    def fail(*_args):
        raise fuel_optimal.FuelOptimalError("refinement forced to fail")

    monkeypatch.setattr(fuel_optimal, "DIRECT_STEPS", 100)
    monkeypatch.setattr(fuel_optimal, "_solve_refined", fail)
    scenario = FAMILIES["random-leo"].member("test", 0)
    solution = solve_fuel_optimal(scenario)
    assert solution.stats["stages"]["refinement_failed"] == "refinement forced to fail"
    assert "coarse" not in solution.stats["stages"]
    _check_floor(solution)


def test_floor_solves_a_family_member_that_needs_the_second_start():
    """random-leo/test/5: the throttle-angle start stalls; the smoothing continuation solves it."""
    scenario = FAMILIES["random-leo"].member("test", 5)
    solution = solve_fuel_optimal(scenario)
    _check_floor(solution)
    cached = load_family_solution(scenario)
    if cached is not None:
        assert solution.delta_v == pytest.approx(cached.delta_v, rel=FLOOR_RELATIVE)


def test_inward_mirror_of_example_1_has_example_1s_floor():
    """Time reversal: 7378 -> 6778 km in the same time costs what 6778 -> 7378 km does."""
    leo = SCENARIOS["paper-leo"]
    theta_f = math.sqrt(MU_EARTH / 7078.0**3) * leo.t_f
    inward = leo.replace(name="inward-mirror", initial_state=circular_state(7378.0, 0.0),
                         target_state=circular_state(6778.0, theta_f))
    assert inward.t_f == pytest.approx(circle_to_circle_time(6778.0, 2.9496, r_final=7378.0))
    solution = solve_fuel_optimal(inward)
    _check_floor(solution)
    assert solution.delta_v == pytest.approx(fuel_optimal_solution(leo).delta_v, rel=FLOOR_RELATIVE)


def test_a_resumed_regeneration_keeps_the_cached_statistics(tmp_path, monkeypatch):
    """Members kept by a resumed run are saved again with the statistics they were cached with."""
    family = FAMILIES["random-leo"]
    members = family.members("test", 4)
    cached = [load_family_solution(member) for member in members]
    monkeypatch.setattr(fuel_optimal, "DATA_DIR", tmp_path)  # the copy goes to a scratch file
    save_family_solutions(family, "test", cached)  # what a resumed run does with the members it keeps
    again = [load_family_solution(member) for member in members]
    assert [s.stats for s in again] == [s.stats for s in cached]
    assert [s.delta_v for s in again] == [s.delta_v for s in cached]
    assert "starts_relative_difference" in again[3].stats and "first_start_failed" in again[3].stats
