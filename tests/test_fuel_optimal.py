"""The thrust-bounded minimum-fuel floor: flown through the environment, bang-off-bang, bounded.

Scenarios: the paper's two (from the cached solutions in baselines/data), a small LEO
circle-to-circle transfer with every final condition enforced and its polar-angle-free variant
(solved from scratch here), and an infeasible request.

Lower bounds used (the finite-thrust optimum can never beat the best impulsive transfer, since
impulses are the limit u_max -> infinity of bounded thrust):
* Hohmann, for every circle-to-circle transfer: for radius ratios below 11.94 it is the optimal
  impulsive transfer between two coplanar circles over any time and phasing, so it bounds both the
  angle-enforced and the angle-free problems.
* The scenario's Lambert figure, where every final condition is enforced: the two-impulse
  Lambert rendezvous is the best impulsive rendezvous when its primer vector stays within 1
  (Lawden's necessary conditions), which is checked here.
* The apogee kick's single tangential burn: between an ellipse and the circle tangent to it at
  apoapsis (ratio 5.5 here, below 11.94), the one impulse at the common apsis is the optimal
  impulsive orbit-to-orbit transfer, and with the polar angle free the problem is orbit-to-orbit.
For an angle-free scenario the Lambert figure of the nominal target angle is no bound at all: a
test shows the floor below it.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from baselines.methods import METHODS, load_method
from baselines.fuel_optimal import (
    FuelOptimalController,
    FuelOptimalError,
    FuelOptimalInfeasibleError,
    cache_path,
    cached_scenarios,
    load_solution,
    scenario_key,
    solve_fuel_optimal,
)
from baselines.harness import run_episode
from orbit_env import G0, SCENARIOS, Scenario, circular_state, polar_to_cartesian
from orbit_env.scenarios import circle_to_circle_time, hohmann_delta_v

#: Cached data files stay small.
MAX_FILE_BYTES = 300 * 1024
#: The floor's speed target: one LEO scenario from scratch in under two minutes (solve times: docs/floor.md).
MAX_LEO_SOLVE_SECONDS = 120.0
#: Necessary conditions: coasting |p| <= 1, full throttle p . d >= 1, switching |p| = 1, burns
#: along p. IPOPT (tol 1e-10) meets them to about 1e-10 (directions to 1e-15 rad); the apogee
#: kick's primer comes within 6e-8 of 1 on its coast, so the tolerance must be well below that.
PRIMER_TOLERANCE = 1e-8
DIRECTION_TOLERANCE_RAD = 1e-6
#: Float32 actions: the flown delta-V matches the plan to about 1e-8 relative.
FLOWN_DELTA_V_RELATIVE = 1e-6
#: A regenerated solution matches the cached one to solver precision.
REGENERATE_DELTA_V_KM_S = 1e-9
REGENERATE_THROTTLE = 1e-6


def small_leo(**changes) -> Scenario:
    """7000 -> 7300 km circle to circle over 2.6 rad in the paper's time (2490 s), 0.1 g, 10 s steps."""
    fields = dict(
        name="small-leo",
        initial_state=circular_state(7000.0, 0.0),
        target_state=circular_state(7300.0, 2.6),
        t_f=circle_to_circle_time(7000.0, 2.6, r_final=7300.0),
        thrust_limit=0.1 * G0,
        control_step=10.0,
        max_integration_step=10.0,
    )
    fields.update(changes)
    return Scenario(**fields)


def small_leo_theta_free() -> Scenario:
    """small_leo with the polar angle free; the nominal angle (2.0 rad) is far from the natural one,
    so its Lambert figure is large and says nothing about the angle-free floor."""
    return small_leo(name="small-leo-theta-free", target_state=circular_state(7300.0, 2.0),
                     enforced=(True, False, True, True))


PAPER = {s.name: s for s in cached_scenarios()}
SMALL = {"small-leo": small_leo(), "small-leo-theta-free": small_leo_theta_free()}
ALL = {**PAPER, **SMALL}
#: Bang-off-bang with one switching step per interior switch: each transfer here burns twice,
#: from t = 0 and up to t_f (the primer is largest at the ends), so two switches.
EXPECTED_BURNS = {"paper-leo": 2, "paper-geo": 2, "small-leo": 2, "small-leo-theta-free": 2}


@functools.cache
def solution(name: str):
    if name in PAPER:
        cached = load_solution(PAPER[name])
        assert cached is not None, (
            f"no cached solution matches {name!r}; regenerate: python -m baselines.fuel_optimal --regenerate"
        )
        return cached
    return solve_fuel_optimal(SMALL[name])


@functools.cache
def episode(name: str):
    return run_episode(FuelOptimalController(ALL[name]), ALL[name])


def is_circular(state, mu: float) -> bool:
    r, _, r_dot, theta_dot = state
    return abs(r_dot) < 1e-12 and math.isclose(theta_dot, math.sqrt(mu / r**3), rel_tol=1e-12)


def lambert_primer_max(scenario: Scenario, samples: int = 400) -> float:
    """max |p(t)| on the Lambert coast arc, with p(0), p(t_f) the unit impulse directions.

    The primer obeys p'' = G(r) p along the coast, G = mu / r^3 (3 r r^T / r^2 - I); its state
    transition matrix is integrated with the arc.
    """
    reference = scenario.reference_trajectory
    mu = scenario.mu
    position, velocity = polar_to_cartesian(np.asarray(reference.arc_states[0]))

    def rhs(_t, y):
        r, v, phi = y[:2], y[2:4], y[4:].reshape(4, 4)
        rn = np.linalg.norm(r)
        gradient = mu / rn**3 * (3.0 * np.outer(r, r) / rn**2 - np.eye(2))
        a = np.zeros((4, 4))
        a[:2, 2:] = np.eye(2)
        a[2:, :2] = gradient
        return np.concatenate([v, -mu * r / rn**3, (a @ phi).ravel()])

    times = np.linspace(0.0, scenario.t_f, samples)
    y0 = np.concatenate([position, velocity, np.eye(4).ravel()])
    sol = solve_ivp(rhs, (0.0, scenario.t_f), y0, t_eval=times, rtol=1e-11, atol=1e-12, method="DOP853")
    phis = sol.y[4:].T.reshape(-1, 4, 4)
    dv1, dv2 = reference.burn_delta_v
    p0, pf = dv1 / np.linalg.norm(dv1), dv2 / np.linalg.norm(dv2)
    final = phis[-1]
    p_dot0 = np.linalg.solve(final[:2, 2:], pf - final[:2, :2] @ p0)
    primer = phis[:, :2, :2] @ p0 + phis[:, :2, 2:] @ p_dot0
    return float(np.max(np.linalg.norm(primer, axis=-1)))


# -- the cache -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PAPER))
def test_cached_file_is_small_and_matches_the_scenario(name):
    path = cache_path(PAPER[name])
    assert path.is_file(), f"missing {path}: python -m baselines.fuel_optimal --regenerate"
    assert path.stat().st_size <= MAX_FILE_BYTES
    cached = solution(name)
    assert cached.from_cache
    assert cached.times[-1] == PAPER[name].t_f
    assert cached.terminal_error.success


def test_cache_key_covers_every_field_but_the_labels():
    base = PAPER["paper-leo"]
    assert scenario_key(base.replace(name="other", description="other")) == scenario_key(base)
    for change in (dict(t_f=math.nextafter(base.t_f, math.inf)), dict(thrust_limit=base.thrust_limit * 1.001),
                   dict(control_step=2.0), dict(enforced=(True, False, True, True)), dict(overrun=1.0)):
        changed = base.replace(**change)
        assert scenario_key(changed) != scenario_key(base), change
        assert load_solution(changed, cache_path(base)) is None, change


@pytest.mark.parametrize("name", sorted(PAPER))
def test_regenerating_reproduces_the_cache(name):
    """The documented regeneration (solve_fuel_optimal from scratch) gives the cached solution,
    and a LEO solve takes under two minutes."""
    started = time.perf_counter()
    fresh = solve_fuel_optimal(PAPER[name])
    seconds = time.perf_counter() - started
    cached = solution(name)
    assert not fresh.from_cache
    assert abs(fresh.delta_v - cached.delta_v) <= REGENERATE_DELTA_V_KM_S
    assert np.max(np.abs(fresh.throttle - cached.throttle)) <= REGENERATE_THROTTLE
    if name == "paper-leo":
        assert seconds < MAX_LEO_SOLVE_SECONDS


# -- flown through the environment ----------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(ALL))
def test_flown_through_the_environment_meets_the_success_criterion(name):
    scenario, planned, flown = ALL[name], solution(name), episode(name)
    assert flown.success, flown.terminal_error
    assert flown.end_reason == "final_time"
    assert flown.terminal_error["position_km"] <= scenario.position_tolerance
    assert flown.terminal_error["velocity_km_s"] <= scenario.velocity_tolerance
    assert flown.delta_v_km_s == pytest.approx(planned.delta_v, rel=FLOWN_DELTA_V_RELATIVE)
    # The plan's own propagation (the env's RK4 on float64 thrusts) lands far inside the tolerance.
    assert planned.terminal_error.position_km < 1e-3 * scenario.position_tolerance
    assert planned.terminal_error.velocity_km_s < 1e-3 * scenario.velocity_tolerance


# -- switching structure and necessary conditions -------------------------------------------------
@pytest.mark.parametrize("name", sorted(ALL))
def test_thrust_is_bang_off_bang(name):
    scenario, planned, flown = ALL[name], solution(name), episode(name)
    throttle = planned.throttle
    full, off = throttle == 1.0, throttle == 0.0
    switching = ~(full | off)
    assert len(planned.burns) == EXPECTED_BURNS[name]
    # One intermediate step per switch at most (none where a burn starts at 0 or ends at t_f).
    interior_switches = sum((b.first_step > 0) + (b.last_step < throttle.size - 1) for b in planned.burns)
    assert switching.sum() <= interior_switches
    assert np.array_equal(np.flatnonzero(switching), planned.switching_steps)
    # The env applied the same structure (float32 actions: |u| within 1e-6 of the bound or 0).
    magnitude = np.hypot(flown.thrusts[:, 0], flown.thrusts[:, 1]) / scenario.thrust_limit
    n = throttle.size
    assert np.all(np.abs(magnitude[:n][full] - 1.0) < 1e-6)
    assert np.all(magnitude[:n][off] == 0.0)
    # Burns account for all the delta-V and switching times lie inside their steps.
    assert sum(b.delta_v for b in planned.burns) == pytest.approx(planned.delta_v, rel=1e-12)
    for burn in planned.burns:
        assert planned.times[burn.first_step] <= burn.start < burn.end <= planned.times[burn.last_step + 1]


@pytest.mark.parametrize("name", sorted(ALL))
def test_switching_agrees_with_the_primer(name):
    """Discrete Pontryagin: coast where |p| < 1, full thrust along p where |p| > 1, switch at 1."""
    planned = solution(name)
    p, throttle, angle = planned.primer, planned.throttle, planned.angle
    magnitude = np.hypot(p[:, 0], p[:, 1])
    direction = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    along = np.sum(p * direction, axis=-1)
    off, full = throttle == 0.0, throttle == 1.0
    switching = ~(off | full)
    assert np.all(magnitude[off] <= 1.0 + PRIMER_TOLERANCE)
    assert np.all(along[full] >= 1.0 - PRIMER_TOLERANCE)
    assert np.all(np.abs(magnitude[switching] - 1.0) <= PRIMER_TOLERANCE)
    thrusting = ~off
    misalignment = np.arccos(np.clip(along[thrusting] / magnitude[thrusting], -1.0, 1.0))
    assert np.all(misalignment <= DIRECTION_TOLERANCE_RAD)
    assert planned.stats["primer_violation"] <= PRIMER_TOLERANCE


# -- bounds ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(ALL))
def test_delta_v_lies_above_the_valid_impulsive_lower_bound(name):
    scenario, planned = ALL[name], solution(name)
    impulsive = scenario.reference_trajectory.impulsive_delta_v
    if is_circular(scenario.initial_state, scenario.mu) and is_circular(scenario.target_state, scenario.mu):
        r1, r2 = scenario.initial_state[0], scenario.target_state[0]
        assert max(r1, r2) / min(r1, r2) < 11.94
        assert planned.delta_v > hohmann_delta_v(r1, r2, scenario.mu)
    if all(scenario.enforced):
        # The Lambert two-impulse rendezvous meets Lawden's conditions, so it is the impulsive floor.
        assert lambert_primer_max(scenario) <= 1.0 + 1e-9
        assert planned.delta_v > impulsive
    elif name == "paper-geo":
        assert planned.delta_v > impulsive
    else:
        # Angle free with an arbitrary nominal angle: the Lambert figure is not a bound.
        assert planned.delta_v < impulsive


def test_theta_free_floor_is_at_most_the_enforced_one():
    """Freeing a final condition can only lower the floor."""
    assert solution("small-leo-theta-free").delta_v <= solution("small-leo").delta_v + 1e-12


def _comparison_cases():
    for name in sorted(ALL):
        for method in METHODS:
            # (floor_tracking and floor_tracking_kf fly the floor itself, to the float32 rounding
            # of their actions, which can land 1e-9 below it: tests/test_floor_tracking.py and
            # tests/test_floor_kalman.py compare them with it)
            if method not in ("impulsive", "fuel_optimal", "floor_tracking", "floor_tracking_kf"):
                yield name, method


#: (scenario, method) pairs that miss the strict success criterion at t_f, and why: a miss cannot
#: be compared with the floor, so each is listed here rather than skipped, and a listed pair that
#: starts to succeed fails the test (take it off the list; its delta-V is then compared).
EXPECTED_MISSES = {
    ("paper-leo", "fbl_lq"): "the printed S_f is a soft terminal weight: 0.318 km, 1.038 m/s at t_f",
    ("paper-leo", "sliding_mode"): "the paper's impulsive reference cannot be followed by t_f (13 km)",
    ("small-leo", "sliding_mode"): "the paper's impulsive reference cannot be followed by t_f",
    ("small-leo-theta-free", "sliding_mode"): "the paper's impulsive reference cannot be followed by t_f",
    # The Q-law is a many-revolution low-thrust law that does not phase; in under a revolution at
    # 0.1-1 g it does not arrive by t_f (measured 2026-12-23: 1.0 km on paper-geo, 62-67 km in
    # radius on the LEO cases).
    ("paper-geo", "q_law"): "the 200 s apogee kick ends 1.0 km below the circle",
    ("paper-leo", "q_law"): "the angle is enforced and the law does not phase; 67 km low in radius",
    ("small-leo", "q_law"): "the angle is enforced and the law does not phase; 62 km low in radius",
    ("small-leo-theta-free", "q_law"): "under a revolution at 0.1 g it does not arrive: 62 km low in radius",
}


@pytest.mark.parametrize("name,method", list(_comparison_cases()))
def test_delta_v_at_most_every_other_successful_controller(name, method, paper_episode):
    """Strict protocol: a method that meets the success criterion at t_f spends at least the floor."""
    scenario = ALL[name]
    if name in SCENARIOS and SCENARIOS[name] == scenario:
        other = paper_episode(method, name, "strict").episode  # flown once for the whole session
    else:
        factory = load_method(method)
        flown_scenario = factory.scenario_for_protocol(scenario, "strict")
        other = run_episode(factory(flown_scenario), flown_scenario, method=method)
    if (name, method) in EXPECTED_MISSES:
        assert not other.success, f"{method} now succeeds on {name}: remove it from EXPECTED_MISSES"
        return
    assert other.success, f"{method} misses on {name}: {other.terminal_error}"
    assert solution(name).delta_v <= other.delta_v_t_f_km_s


# -- infeasible requests ---------------------------------------------------------------------------
@pytest.mark.parametrize("enforced", [(True, True, True, True), (True, False, True, True)])
def test_infeasible_request_raises_a_clear_error(enforced):
    # 0.005 g over 2490 s: u_max t_f = 0.122 km/s, below even the Hohmann 0.157 km/s.
    scenario = small_leo(thrust_limit=0.005 * G0, enforced=enforced)
    assert scenario.thrust_limit * scenario.t_f < hohmann_delta_v(7000.0, 7300.0, scenario.mu)
    with pytest.raises(FuelOptimalInfeasibleError, match="infeasible") as info:
        solve_fuel_optimal(scenario)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, FuelOptimalError)
    assert "t_f" in str(info.value) and "thrust bound" in str(info.value)
    # The evidence: the least miss the bound can reach, flown through the environment, is named
    # in the message and is far outside the tolerances.
    least = info.value.least_miss
    assert least is not None and not least.success
    assert least.position_km > scenario.position_tolerance or least.velocity_km_s > scenario.velocity_tolerance
    assert f"{least.position_km:.4g} km" in str(info.value)
    with pytest.raises(FuelOptimalInfeasibleError):
        FuelOptimalController(scenario)


# -- the controller --------------------------------------------------------------------------------
def test_controller_follows_the_plan_and_coasts_after_t_f():
    scenario = ALL["small-leo"].replace(overrun=30.0)
    controller = FuelOptimalController(scenario)
    flown = run_episode(controller, scenario)
    n = controller.solution.throttle.size
    assert np.allclose(flown.thrusts[:n], controller.step_thrusts, rtol=0.0, atol=1e-7 * scenario.thrust_limit)
    assert np.all(flown.thrusts[n:] == 0.0)
    assert flown.delta_v_km_s == pytest.approx(controller.solution.delta_v, rel=FLOWN_DELTA_V_RELATIVE)


def test_controller_is_registered_under_its_name():
    assert FuelOptimalController.name == "fuel_optimal"
    controller = FuelOptimalController("paper-leo")
    assert controller.solution.from_cache


def test_the_cache_key_hashes_every_field_but_the_name_and_description():
    import dataclasses

    from baselines.fuel_optimal import KEY_FIELDS

    names = {f.name for f in dataclasses.fields(Scenario)} - {"name", "description"}
    assert len(KEY_FIELDS) == len(set(KEY_FIELDS)) and set(KEY_FIELDS) == names
