"""Scenario validation and the registry."""

import math

import numpy as np
import pytest

from orbit_env import G0, R_EARTH, SCENARIOS, Scenario, ScenarioFamily, circular_state, get_scenario
from orbit_env.scenarios import paper_geo, paper_leo

GOOD = dict(
    name="test",
    initial_state=circular_state(7000.0),
    target_state=circular_state(7500.0, 2.5),
    t_f=2500.0,
    thrust_limit=0.1 * G0,
)


def test_paper_scenarios_are_the_papers():
    leo, geo = paper_leo(), paper_geo()
    # Table 1's printed angular rates are our circular rates rounded to 5 significant digits.
    assert leo.initial_state[3] == pytest.approx(1.1314e-3, rel=5e-5)
    assert leo.target_state[3] == pytest.approx(9.9623e-4, rel=5e-5)
    # The printed t_f = 2782.0 s is the paper's coasting rule rounded to 0.1 s.
    assert leo.t_f == pytest.approx(2782.0, abs=0.05)
    assert leo.thrust_limit == pytest.approx(0.98e-3, rel=1e-3)  # 0.1 g
    assert geo.enforced == (True, False, True, True)
    assert geo.target_state[3] == pytest.approx(7.29212e-5, rel=1e-5)
    assert geo.t_f == 200.0 and geo.thrust_limit == pytest.approx(9.8e-3, rel=1e-3)


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(initial_state=(-7000.0, 0.0, 0.0, 1e-3)), "Earth's surface"),
        (dict(target_state=(R_EARTH - 1.0, 0.0, 0.0, 1e-3)), "Earth's surface"),
        (dict(initial_state=(7000.0, 0.0, 0.0)), "4 numbers"),
        (dict(initial_state=(7000.0, float("nan"), 0.0, 1e-3)), "finite"),
        (dict(t_f=0.0), "t_f"),
        (dict(t_f=-5.0), "t_f"),
        (dict(t_f=float("inf")), "t_f"),
        (dict(thrust_limit=0.0), "thrust_limit"),
        (dict(thrust_limit=-1e-3), "thrust_limit"),
        (dict(control_step=0.0), "control_step"),
        (dict(control_step=1e4), "control_step"),
        (dict(overrun=-1.0), "overrun"),
        (dict(position_tolerance=0.0), "position_tolerance"),
        (dict(enforced=(False, False, False, False)), "enforced"),
        (dict(reference="spline"), "reference"),
        (dict(mu=-1.0), "mu"),
        (dict(initial_state=(7000.0, 0.0, 0.0, 0.0)), "rectilinear"),
        # A whole turn between two radii: no conic joins points on one ray from the focus.
        (dict(target_state=circular_state(7500.0, 2.0 * math.pi)), "collinear"),
        (dict(reference="final_orbit"), "equal initial and target radii"),
    ],
)
def test_invalid_scenarios_raise_clear_errors(change, message):
    with pytest.raises(ValueError, match=message):
        Scenario(**{**GOOD, **change})


def test_scenarios_are_frozen_and_replace_validates():
    scenario = Scenario(**GOOD)
    with pytest.raises(AttributeError):
        scenario.t_f = 1.0
    with pytest.raises(ValueError):
        scenario.replace(t_f=-1.0)
    assert scenario.replace(overrun=100.0).t_end == pytest.approx(2600.0)


def test_registry_lookup():
    for name, scenario in SCENARIOS.items():
        assert get_scenario(name) is scenario
    with pytest.raises(ValueError, match="unknown scenario"):
        get_scenario("mars-transfer")


def test_family_draws_are_seeded_and_valid():
    family = SCENARIOS["random-leo"]
    a = [family.sample(np.random.default_rng(7)) for _ in range(3)]
    b = [family.sample(np.random.default_rng(7)) for _ in range(3)]
    assert a == b
    draws = [family.sample(np.random.default_rng(seed)) for seed in range(20)]
    for s in draws:
        assert family.radius_range[0] <= s.initial_state[0] <= family.radius_range[1]
        assert s.t_end <= family.max_t_end + 1e-9
    assert len({s.initial_state for s in draws}) == 20


def test_family_validation():
    with pytest.raises(ValueError, match="angle_range"):
        ScenarioFamily(name="bad", radius_range=(7000.0, 7500.0), angle_range=(2.0, 4.0))
    with pytest.raises(ValueError, match="radius_range"):
        ScenarioFamily(name="bad", radius_range=(6000.0, 7500.0), angle_range=(2.0, 3.0))


def test_terminal_error_is_zero_at_the_target_and_respects_free_components():
    leo, geo = paper_leo(), paper_geo()
    assert leo.terminal_error(leo.target_state).success
    assert leo.terminal_error(leo.target_state).position_km == pytest.approx(0.0, abs=1e-9)
    off = np.array(leo.target_state) + [0.5, 0.0, 0.0, 0.0]
    assert leo.terminal_error(off).position_km == pytest.approx(0.5)
    # GEO leaves the polar angle free: any angle on the final circle succeeds.
    on_circle = np.array(geo.target_state) + [0.0, 1.0, 0.0, 0.0]
    assert geo.terminal_error(on_circle).success
    assert not leo.terminal_error(np.array(leo.target_state) + [0.0, 1e-3, 0.0, 0.0]).success


def test_grid_to_final_time_ends_exactly_at_t_f():
    scenario = SCENARIOS["paper-leo"].replace(control_step=7.0, max_integration_step=7.0)
    grid = scenario.grid_to_final_time()
    assert grid[0] == 0.0 and grid[-1] == scenario.t_f and np.all(np.diff(grid) > 0.0)
    assert np.allclose(np.diff(grid)[:-1], 7.0) and np.diff(grid)[-1] <= 7.0
    assert list(grid[1:]) == [t for t in scenario.step_end_times() if t <= scenario.t_f]


def test_unwrapped_target_lands_on_the_reference_revolution():
    leo = SCENARIOS["paper-leo"]
    shifted = leo.replace(target_state=(leo.target_state[0], leo.target_state[1] - 4.0 * math.pi, *leo.target_state[2:]))
    target = shifted.unwrapped_target()
    assert target[1] == pytest.approx(leo.target_state[1], abs=1e-12)
    assert target[1] == pytest.approx(float(shifted.reference_trajectory.state(shifted.t_f)[1]), abs=1e-6)
    assert np.array_equal(target[[0, 2, 3]], np.array(leo.target_state)[[0, 2, 3]])


def test_state_distance_on_arrays_is_the_scalar_formula_and_a_cartesian_second_method():
    from orbit_env import polar_to_cartesian
    from orbit_env.scenarios import state_distance, state_distance_batch

    rng = np.random.default_rng(5)
    n = 200
    states = np.column_stack([rng.uniform(6500, 45000, n), rng.uniform(-7, 7, n), rng.uniform(-2, 2, n),
                              rng.uniform(-1e-3, 1e-3, n)])
    goals = states + np.column_stack([rng.normal(0, 50, n), rng.normal(0, 1e-2, n), rng.normal(0, 1e-2, n),
                                      rng.normal(0, 1e-6, n)])
    enforced = rng.random((n, 4)) < 0.8
    position, velocity = state_distance_batch(states, goals, enforced)
    for i in range(n):
        expected = state_distance(states[i], goals[i], tuple(enforced[i]))
        assert position[i] == pytest.approx(expected[0], rel=1e-14, abs=1e-12)
        assert velocity[i] == pytest.approx(expected[1], rel=1e-14, abs=1e-15)
        if enforced[i].all():  # the distances are those of the Cartesian points and velocities
            (pa, va), (pb, vb) = polar_to_cartesian(states[i]), polar_to_cartesian(goals[i])
            assert position[i] == pytest.approx(math.dist(pa, pb), rel=1e-9, abs=1e-9)
            assert velocity[i] == pytest.approx(math.dist(va, vb), rel=1e-9, abs=1e-12)
