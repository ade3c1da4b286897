"""Hostile input: for any input, an error of orbit_env's one family or finite outputs in the spaces.

Property tests (Hypothesis) of every public entry point of the core package: Scenario
construction, the environment's constructor, ``reset`` and ``step``, the batched environment,
``lambert`` / ``lambert_batch`` and the Kepler and dynamics helpers; physics invariants as
properties (the thrust bound, energy and angular momentum with no thrust, the Lambert round trip
by Kepler propagation); and one regression test for each hostile input the fuzz of the public
API found (tests named ``test_regression_*``). The longer fuzz is ``scripts/fuzz.py``.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from orbit_env import (
    MU_EARTH,
    BatchedOrbitTransferEnv,
    LambertError,
    OrbitEnvInputError,
    OrbitTransferEnv,
    ResetNeeded,
    Scenario,
    ScenarioFamily,
    cartesian_to_polar,
    circular_state,
    elements_from_polar,
    kepler_propagate,
    lambert,
    lambert_batch,
    polar_to_cartesian,
    propagate,
)
from orbit_env import errors
from orbit_env.constants import G0, R_EARTH
from orbit_env.dynamics import angular_momentum, specific_energy

# Hypothesis's caches go to the temporary directory, not a .hypothesis folder in the checkout.
set_hypothesis_home_dir(str(Path(tempfile.gettempdir()) / "orbit-env-hypothesis"))

FAMILY = (OrbitEnvInputError, ResetNeeded)
FAST = settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=25, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])

#: A short LEO transfer (as Example 1, 600 s): cheap to build and to fly a few steps of.
GOOD = dict(
    name="short-leo",
    initial_state=circular_state(6778.0, 0.0),
    target_state=circular_state(7000.0, 0.6),
    t_f=600.0,
    thrust_limit=0.1 * G0,
    control_step=10.0,
    max_integration_step=10.0,
)
NUMERIC_FIELDS = ("t_f", "thrust_limit", "overrun", "control_step", "max_integration_step",
                  "position_tolerance", "velocity_tolerance", "mu")

#: Floats of every magnitude, NaN and the infinities included.
any_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-12, 1e300, -1e300, 1.7976931348623157e308]),
)
#: Things that are not real numbers.
garbage = st.one_of(
    st.none(), st.text(max_size=4), st.sampled_from(["1", "nan", "7000"]), st.booleans(),
    st.complex_numbers(allow_nan=False, max_magnitude=1e3), st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.just(object()), st.just(np.array([1.0, 2.0])), st.just(b"\x00"),
)
any_number = st.one_of(any_float, st.integers(-10**9, 10**9), garbage)
#: Plausible physical magnitudes, on a log scale, for values that should mostly be accepted.
def log_uniform(low: float, high: float):
    return st.floats(math.log10(low), math.log10(high)).map(lambda x: 10.0**x)


def assert_finite_in_space(observation, reward, space) -> None:
    assert np.all(np.isfinite(observation)), observation
    assert math.isfinite(reward), reward
    assert space.contains(observation), (observation, space)


def fly(env: OrbitTransferEnv, observation, actions) -> None:
    """Step ``env`` with ``actions``; every output finite and in the space; ResetNeeded after the end."""
    assert env.observation_space.contains(observation)
    for action in actions:
        observation, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        assert_finite_in_space(observation, reward, env.observation_space)
        assert np.all(np.isfinite(info["state"])) and not truncated
        if terminated:
            assert all(math.isfinite(v) for v in info["terminal_error"].values())
            with pytest.raises(ResetNeeded):
                env.step(np.zeros(2, dtype=np.float32))
            return


actions_strategy = st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), min_size=1, max_size=8)


# -- the error family ----------------------------------------------------------------------------
def test_the_family():
    assert issubclass(OrbitEnvInputError, ValueError)
    assert issubclass(LambertError, OrbitEnvInputError)
    assert issubclass(ResetNeeded, RuntimeError) and issubclass(ResetNeeded, gymnasium.error.ResetNeeded)


# -- Scenario construction and episodes on it ------------------------------------------------------
@SLOW
@given(changes=st.dictionaries(st.sampled_from(NUMERIC_FIELDS), st.one_of(any_number, log_uniform(1e-3, 1e4)),
                               min_size=1, max_size=3),
       actions=actions_strategy)
def test_any_scenario_fields_give_an_error_or_a_sound_episode(changes, actions):
    try:
        scenario = Scenario(**{**GOOD, **changes})
        env = OrbitTransferEnv(scenario)
        observation, _ = env.reset(seed=0)
    except FAMILY:
        return
    fly(env, observation, actions)


@FAST
@given(field=st.sampled_from(["initial_state", "target_state"]),
       state=st.one_of(st.tuples(any_number, any_number, any_number, any_number), garbage,
                       st.lists(any_float, max_size=6)))
def test_any_scenario_state_gives_an_error_or_a_scenario(field, state):
    try:
        scenario = Scenario(**{**GOOD, field: state})
    except FAMILY:
        return
    assert all(math.isfinite(v) for v in scenario.initial_state + scenario.target_state)


@FAST
@given(value=st.one_of(garbage, st.tuples(garbage, garbage, garbage, garbage), st.text(max_size=4)))
def test_any_enforced_or_reference_gives_an_error_or_a_scenario(value):
    for field in ("enforced", "reference", "name"):
        try:
            Scenario(**{**GOOD, field: value})
        except FAMILY:
            continue


# -- the environment -------------------------------------------------------------------------------
@FAST
@given(control_step=st.one_of(st.none(), any_number, log_uniform(1e-3, 1e3)),
       terminal_weight=st.one_of(any_number, log_uniform(1e-3, 1e3)),
       render_mode=st.one_of(st.none(), st.sampled_from(["rgb_array", "ascii", ""]), garbage),
       scenario=st.one_of(st.sampled_from(["paper-leo", "random-leo", "nowhere"]), garbage))
def test_any_constructor_arguments_give_an_error_or_an_env(control_step, terminal_weight, render_mode, scenario):
    try:
        env = OrbitTransferEnv(scenario, control_step=control_step, terminal_weight=terminal_weight,
                               render_mode=render_mode)
    except FAMILY:
        return
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))


@SLOW
@given(state=st.tuples(st.one_of(log_uniform(6000.0, 1e9), any_number), st.one_of(st.floats(-10.0, 10.0), any_number),
                       st.one_of(st.floats(-20.0, 20.0), any_number), st.one_of(log_uniform(1e-6, 1e-2), any_number)),
       seed=st.one_of(st.none(), st.integers(-5, 2**70), garbage),
       actions=actions_strategy)
def test_any_reset_gives_an_error_or_a_sound_episode(state, seed, actions):
    env = OrbitTransferEnv("paper-leo", control_step=30.0)
    try:
        observation, info = env.reset(seed=seed, options={"initial_state": state})
    except FAMILY:
        with pytest.raises(ResetNeeded):
            env.step(np.zeros(2, dtype=np.float32))
        return
    fly(env, observation, actions)


@FAST
@given(action=st.one_of(
    st.tuples(any_float, any_float), st.lists(any_number, max_size=3), garbage, any_number,
    st.tuples(st.floats(-1e300, 1e300), st.floats(-1e300, 1e300)),
    st.just(np.array([0.5 + 0.5j, 0.1])), st.just(np.array(["0.5", "0.1"])), st.just(np.array([True, False])),
))
def test_any_action_gives_an_error_or_a_bounded_thrust(action):
    env = OrbitTransferEnv("paper-leo", control_step=30.0)
    env.reset(seed=0)
    try:
        observation, reward, _, _, info = env.step(action)
    except FAMILY:
        return
    assert_finite_in_space(observation, reward, env.observation_space)
    assert math.hypot(*info["thrust"]) <= env.scenario.thrust_limit * (1.0 + 1e-12)


@FAST
@given(options=st.one_of(garbage, st.integers(), st.dictionaries(st.text(max_size=12), any_number, max_size=2)))
def test_any_reset_options_give_an_error_or_a_reset(options):
    env = OrbitTransferEnv("paper-leo")
    try:
        observation, _ = env.reset(options=options)
    except FAMILY:
        return
    assert env.observation_space.contains(observation)


# -- the batched environment -----------------------------------------------------------------------
@SLOW
@given(num_envs=st.one_of(st.integers(-2, 4), garbage, st.just(2**40)),
       seed=st.one_of(st.none(), st.integers(-3, 10**6), garbage, st.lists(st.integers(-1, 5), max_size=4)),
       state=st.one_of(st.none(), st.tuples(log_uniform(6000.0, 1e8), st.floats(-5.0, 5.0), st.floats(-15.0, 15.0),
                                            log_uniform(1e-6, 1e-2)), garbage),
       actions=st.one_of(st.floats(-3.0, 3.0), garbage, st.just("auto")))
def test_any_batched_input_gives_an_error_or_sound_steps(num_envs, seed, state, actions):
    try:
        env = BatchedOrbitTransferEnv("paper-leo", num_envs, control_step=30.0, backend="numpy")
        options = None if state is None else {"initial_state": state}
        observations, _ = env.reset(seed=seed, options=options)
    except FAMILY:
        return
    assert env.observation_space.contains(observations)
    batch = np.full((env.num_envs, 2), actions) if isinstance(actions, float) else actions
    for _ in range(3):
        try:
            observations, rewards, *_ = env.step(batch)
        except FAMILY:
            return
        assert np.all(np.isfinite(rewards)) and env.observation_space.contains(observations)


# -- Lambert -------------------------------------------------------------------------------------
position = st.one_of(st.tuples(st.floats(-1e5, 1e5), st.floats(-1e5, 1e5)), st.tuples(any_number, any_number), garbage)


@FAST
@given(r1=position, r2=position, tof=st.one_of(log_uniform(1.0, 1e8), any_number),
       prograde=st.one_of(st.booleans(), garbage, st.integers(0, 1)))
def test_any_lambert_input_gives_an_error_or_a_finite_arc(r1, r2, tof, prograde):
    try:
        solution = lambert(r1, r2, tof, prograde=prograde)
    except LambertError as error:
        scalar_error = error
    else:
        scalar_error = None
        assert np.all(np.isfinite(solution.v1)) and np.all(np.isfinite(solution.v2))
        assert all(math.isfinite(v) for v in (solution.a, solution.e, solution.p, solution.nu1, solution.nu2))
    # The batched solver validates the same way: it accepts exactly what the scalar one does.
    try:
        batch = lambert_batch([r1], [r2], tof, prograde=prograde)
    except LambertError:
        assert scalar_error is not None or _needs_array_inputs(r1, r2)
    else:
        assert scalar_error is None, f"batch accepted what lambert rejected: {scalar_error}"
        np.testing.assert_allclose(batch.v1[0], solution.v1, rtol=1e-9, atol=1e-12)


def _needs_array_inputs(*values) -> bool:
    return any(isinstance(v, np.ndarray) for v in values)


@settings(max_examples=80, deadline=None, database=None)
@given(radius1=st.floats(6600.0, 42000.0), radius2=st.floats(6600.0, 42000.0), angle1=st.floats(0.0, 2 * math.pi),
       sweep=st.floats(0.05, math.pi - 0.05) | st.floats(math.pi + 0.05, 2 * math.pi - 0.05),
       tof=log_uniform(600.0, 86400.0), prograde=st.booleans())
# Found by a clean-clone CI run (2026-12-22): e = 1.00084, where Newton's step on the hyperbolic
# Kepler equation stayed above the tolerance by round-off and kepler_propagate refused the coast.
@example(radius1=6600.0, radius2=6600.0, angle1=0.0, sweep=2.84375, tof=10.0 ** 3.05, prograde=False)
def test_lambert_round_trip_by_kepler_propagation(radius1, radius2, angle1, sweep, tof, prograde):
    # Well-conditioned geometry (as the benchmark's): propagating (r1, v1) for tof reaches r2.
    direction = 1.0 if prograde else -1.0
    r1 = radius1 * np.array([math.cos(angle1), math.sin(angle1)])
    r2 = radius2 * np.array([math.cos(angle1 + direction * sweep), math.sin(angle1 + direction * sweep)])
    solution = lambert(r1, r2, tof, prograde=prograde)
    start = cartesian_to_polar(r1, solution.v1)
    elements = elements_from_polar(start)
    assume(abs(1.0 - elements.e) > 1e-6)  # Kepler propagation excludes the (near-)parabola
    end_position, end_velocity = polar_to_cartesian(kepler_propagate(start, tof))
    assert np.linalg.norm(end_position - r2) <= 1e-8 * radius2
    assert np.linalg.norm(end_velocity - solution.v2) <= 1e-8 * np.linalg.norm(solution.v2)


# -- physics invariants ------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None, database=None)
@given(radius=st.floats(6700.0, 42000.0), speed_factor=st.floats(0.9, 1.1), flight_path=st.floats(-0.1, 0.1),
       theta=st.floats(-10.0, 10.0), prograde=st.booleans())
def test_energy_and_angular_momentum_are_conserved_without_thrust(radius, speed_factor, flight_path, theta, prograde):
    speed = speed_factor * math.sqrt(MU_EARTH / radius)
    rate = speed * math.cos(flight_path) / radius * (1.0 if prograde else -1.0)
    state = (radius, theta, speed * math.sin(flight_path), rate)
    assume(elements_from_polar(state).p / (1.0 + elements_from_polar(state).e) > R_EARTH + 100.0)
    end = propagate(state, (0.0, 0.0), 600.0, 2.0)
    energy = specific_energy(state)
    assert specific_energy(end) == pytest.approx(energy, rel=1e-9)
    assert angular_momentum(end) == pytest.approx(angular_momentum(state), rel=1e-9)


@FAST
@given(actions=st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), min_size=1, max_size=10),
       scenario=st.sampled_from(["paper-leo", "paper-geo", "random-leo"]))
def test_the_thrust_bound_is_never_exceeded(actions, scenario):
    env = OrbitTransferEnv(scenario, control_step=None if scenario != "paper-geo" else 1.0)
    env.reset(seed=1)
    for action in actions:
        observation, reward, terminated, _, info = env.step(np.array(action))
        assert math.hypot(*info["thrust"]) <= env.scenario.thrust_limit * (1.0 + 1e-12)
        assert_finite_in_space(observation, reward, env.observation_space)
        if terminated:
            break


# -- Kepler and dynamics helpers -------------------------------------------------------------------
@FAST
@given(state=st.one_of(st.tuples(any_number, any_number, any_number, any_number), garbage),
       dt=st.one_of(any_number, st.floats(-1e6, 1e6)), mu=st.one_of(st.just(MU_EARTH), any_number))
def test_any_kepler_or_dynamics_input_gives_an_error_or_finite_numbers(state, dt, mu):
    for call in (lambda: kepler_propagate(state, dt, mu), lambda: elements_from_polar(state, mu),
                 lambda: propagate(state, (0.0, 0.0), dt, 10.0, mu), lambda: circular_state(dt, 0.0, mu),
                 lambda: polar_to_cartesian(state), lambda: specific_energy(state, mu)):
        try:
            out = call()
        except FAMILY:
            continue
        values = np.asarray(out if not hasattr(out, "a") else [out.a, out.e, out.p], dtype=float)
        assert np.all(np.isfinite(values)) or np.isinf(values).any() and hasattr(out, "a")


# -- regressions: each hostile input the fuzz of the public API found ---------------------------
@pytest.mark.parametrize("state", [[7000.0, 0.0, 1e200, 1e-3], [7000.0, 0.0, 0.0, 1e300], [7000.0, 1e300, 0.0, 1e-3]])
def test_regression_huge_finite_start_states_are_rejected(state):
    with pytest.raises(OrbitEnvInputError, match="speed|theta"):
        OrbitTransferEnv("paper-leo").reset(options={"initial_state": state})


@pytest.mark.parametrize(("field", "value", "match"), [
    ("target_state", (7378.0, 1e300, 0.0, 1e-3), "theta"),
    ("velocity_tolerance", 1e-300, "velocity_tolerance"),
    ("position_tolerance", 1e-300, "position_tolerance"),
    ("thrust_limit", 1e300, "thrust_limit"),
    ("mu", 0, "mu"),
    ("control_step", "1", "control_step"),
    ("t_f", None, "t_f"),
    ("overrun", "5", "overrun"),
    ("enforced", ("False", True, True, True), "enforced"),
])
def test_regression_scenario_fields(field, value, match):
    with pytest.raises(OrbitEnvInputError, match=match):
        Scenario(**{**GOOD, field: value})


def test_regression_family_with_absurd_thrust_or_mu():
    with pytest.raises(OrbitEnvInputError, match="thrust_limit"):
        ScenarioFamily("f", (7000.0, 7100.0), (2.0, 3.0), thrust_limit=1e300)
    with pytest.raises(OrbitEnvInputError, match="mu"):
        ScenarioFamily("f", (7000.0, 7100.0), (2.0, 3.0), mu=0)


def test_regression_far_start_ends_at_once_with_the_observation_in_the_space():
    env = OrbitTransferEnv("paper-leo")
    observation, _ = env.reset(options={"initial_state": [1e7, 0.0, 0.0, 1e-8]})
    assert env.observation_space.contains(observation)
    observation, reward, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert terminated and info["end_reason"] == "escape"
    assert_finite_in_space(observation, reward, env.observation_space)


def test_regression_no_step_after_an_early_end_or_before_reset():
    env = OrbitTransferEnv("paper-leo")
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))
    env.reset(options={"initial_state": [6400.0, 0.0, -5.0, 1e-3]})
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["end_reason"] == "crash"
    with pytest.raises(ResetNeeded, match="ended"):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2, dtype=np.float32))


@pytest.mark.parametrize(("changes", "limit"), [
    (dict(t_f=1e9), "MAX_STEPS_PER_EPISODE"),
    (dict(control_step=1e-12), "MAX_STEPS_PER_EPISODE"),
    (dict(max_integration_step=1e-12), "MAX_SUBSTEPS_PER_STEP"),
    (dict(max_integration_step=1e4), "max_integration_step"),
])
def test_regression_absurd_sizes_are_refused_quickly(changes, limit):
    start = time.perf_counter()
    with pytest.raises(OrbitEnvInputError, match=limit):
        OrbitTransferEnv(Scenario(**{**GOOD, **changes})).reset()
    with pytest.raises(OrbitEnvInputError, match="MAX_SUBSTEPS_PER_STEP"):
        propagate((7000.0, 0.0, 0.0, 1e-3), (0.0, 0.0), 1e9, 1e-12)
    assert time.perf_counter() - start < 5.0


def test_regression_wrong_types_raise_the_family():
    env = OrbitTransferEnv("paper-leo")
    for options in (5, [("initial_state", 1)], "initial_state"):
        with pytest.raises(OrbitEnvInputError, match="options"):
            env.reset(options=options)
    with pytest.raises(OrbitEnvInputError, match="initial_state"):
        env.reset(options={"initial_state": 5})
    for seed in (1.5, "x", -1, True):
        with pytest.raises(OrbitEnvInputError, match="seed"):
            env.reset(seed=seed)
    env.reset(seed=0)
    for action in ({"a": 1}, np.array([0.5 + 0.5j, 0.1]), [0.5 + 0.5j, 0.1], ["0.5", "0.1"], None):
        with pytest.raises(OrbitEnvInputError, match="action"):
            env.step(action)
    with pytest.raises(OrbitEnvInputError, match="control_step"):
        OrbitTransferEnv("paper-leo", control_step="1")
    with pytest.raises(OrbitEnvInputError, match="mu"):
        kepler_propagate([7000.0, 0.0, 0.0, 1e-3], 10.0, mu=0)
    batched = BatchedOrbitTransferEnv("random-leo", 2, backend="numpy")
    for seed in (1.5, [0, "x"], [0]):
        with pytest.raises(OrbitEnvInputError, match="seed"):
            batched.reset(seed=seed)
    with pytest.raises(OrbitEnvInputError, match="num_envs"):
        BatchedOrbitTransferEnv("paper-leo", True)


def test_regression_lambert_near_collinear_large_radius_ratio_is_refused_by_f_and_g():
    # |theta - pi| = 1e-10 rad with r2/r1 = 1e6: v2 came back 11 % off from the f-g velocities
    # (checked against a 60-digit universal-variable solution); their tolerance scales with the
    # radius ratio. The batch (f and g only) refuses; the single solve takes the planar
    # half-revolution path instead, whose arc must land on r2.
    from orbit_env.kepler import cartesian_to_polar, kepler_propagate, polar_to_cartesian

    angle = math.pi - 1.01e-10
    r1, r2 = np.array([7000.0, 0.0]), 7e9 * np.array([math.cos(angle), math.sin(angle)])
    with pytest.raises(LambertError, match="collinear"):
        lambert_batch(r1[None], r2[None], 1e12)
    solution = lambert(r1, r2, 1e12)
    arrival, velocity = polar_to_cartesian(kepler_propagate(cartesian_to_polar(r1, solution.v1), 1e12))
    assert np.linalg.norm(arrival - r2) < 1e-6 * np.linalg.norm(r2)
    assert np.linalg.norm(velocity - solution.v2) < 1e-6 * np.linalg.norm(solution.v2)
    # At r1 = r2 the tolerance is the unscaled 1e-10 rad, as before.
    lambert(r1, 7000.0 * np.array([math.cos(math.pi - 1e-9), math.sin(math.pi - 1e-9)]), 1500.0)


@pytest.mark.parametrize("prograde", ["False", "True", 0, 1, None, [True]])
def test_regression_lambert_prograde_must_be_a_bool_in_both_paths(prograde):
    with pytest.raises(LambertError, match="prograde"):
        lambert([7000.0, 0.0], [0.0, 8000.0], 1500.0, prograde=prograde)
    if not isinstance(prograde, list):
        with pytest.raises(LambertError, match="prograde"):
            lambert_batch([[7000.0, 0.0], [0.0, 7000.0]], [[0.0, 8000.0], [-8000.0, 0.0]], 1500.0, prograde=prograde)


def test_regression_lambert_rejects_numeric_strings():
    with pytest.raises(LambertError, match="r1"):
        lambert(["7000", "0"], [0.0, 8000.0], 1500.0)
    with pytest.raises(LambertError, match="tof"):
        lambert([7000.0, 0.0], [0.0, 8000.0], "1500")
    with pytest.raises(LambertError, match="r2"):
        lambert_batch([[7000.0, 0.0]], [["0", "8000"]], 1500.0)
    with pytest.raises(LambertError, match="tof"):
        lambert_batch([[7000.0, 0.0]], [[0.0, 8000.0]], ["1500"])


def test_regression_benchmark_seconds_nan_returns_at_once():
    from benchmarks.run import main

    for value in ("nan", "inf", "-1"):
        with pytest.raises(SystemExit):
            main(["--seconds", value])


def test_limits_are_documented_and_consistent():
    assert errors.MU_RANGE[0] < MU_EARTH < errors.MU_RANGE[1]
    assert errors.MAX_THRUST_LIMIT > G0
    assert errors.MIN_VELOCITY_TOLERANCE < 1e-3 and errors.MIN_POSITION_TOLERANCE < 1.0
