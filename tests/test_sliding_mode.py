"""The sliding-mode controllers: the paper's runs (Lee & Cochran 1997, Section VI) and the strict variant."""

import math

import numpy as np
import pytest

from baselines.harness import run_episode
from baselines.paper import PRINTED_DELTA_V
from baselines.sliding_mode import (
    PLANNED_THRUST_FRACTION,
    TABLE2,
    SlidingModeController,
    SlidingModeParameters,
    StrictSlidingModeController,
    paper_protocol_scenario,
    plan_finite_burns,
)
from orbit_env import SCENARIOS, OrbitTransferEnv

PAPER = ("paper-leo", "paper-geo")

#: Example 1 (Table 3, SLD 0.338109 km/s). Our impulsive Lambert delta-V for the same boundary
#: conditions is itself 0.96 % above the printed 0.321066 km/s (the paper's constants and t_f are
#: rounded), so agreement much finer than 1 % cannot be asked of any method.
SLD_EXAMPLE1_TOLERANCE = 0.01
#: Example 2 (Section VI, SLD 1.383 km/s). The printed value is 1.1 % above the printed impulsive
#: 1.368 km/s; our run spends within 0.01 % of the impulsive value (a 140 s burn at GEO loses almost
#: nothing to gravity), so it sits about 1.1 % below the printed number: 1.5 % covers that gap,
#: which the paper does not explain.
SLD_EXAMPLE2_TOLERANCE = 0.015
TOLERANCE = {"paper-leo": SLD_EXAMPLE1_TOLERANCE, "paper-geo": SLD_EXAMPLE2_TOLERANCE}

#: "At the bound": the magnitude within this fraction of thrust_limit.
AT_BOUND = 0.99
#: A step counts as thrusting when |u| exceeds this fraction of thrust_limit.
THRUSTING = 0.05


class _Recorder:
    """A predictor that passes actions through and keeps every one it returned."""

    def __init__(self, policy):
        self.policy, self.name, self.actions = policy, policy.name, []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.policy.predict(observation, state, episode_start, deterministic)
        self.actions.append(np.array(action, dtype=float))
        return action, state

    def episode_extras(self):
        return self.policy.episode_extras()


def _fly(cls, scenario):
    recorder = _Recorder(cls(scenario))
    result = run_episode(recorder, scenario)
    return result, np.array(recorder.actions)


@pytest.fixture(scope="module")
def paper_runs():
    runs = {}
    for name in PAPER:
        scenario = paper_protocol_scenario(name)
        runs[name] = _fly(SlidingModeController, scenario)
    return runs


@pytest.fixture(scope="module")
def strict_runs():
    return {name: _fly(StrictSlidingModeController, SCENARIOS[name]) for name in PAPER}


# -- the paper protocol ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER)
def test_paper_protocol_reproduces_the_printed_delta_v(paper_runs, name):
    result, _ = paper_runs[name]
    printed = PRINTED_DELTA_V[name]["sliding_mode"]
    assert result.delta_v_km_s == pytest.approx(printed, rel=TOLERANCE[name])


@pytest.mark.parametrize("name", PAPER)
def test_paper_protocol_ends_on_the_final_orbit(paper_runs, name):
    result, _ = paper_runs[name]
    scenario = result.scenario
    assert scenario.overrun > 0.0 and scenario.enforced == (True, False, True, True)
    assert result.end_reason == "final_time"
    assert result.times[-1] == pytest.approx(scenario.t_end)
    assert result.success


def test_example1_paper_run_is_not_on_target_at_t_f(paper_runs):
    # Why the paper protocol needs its overrun: the final burn only starts when the reference
    # switches to the final orbit at t_f.
    result, _ = paper_runs["paper-leo"]
    at_t_f = result.states[np.searchsorted(result.times, result.scenario.t_f)]
    assert not SCENARIOS["paper-leo"].terminal_error(at_t_f).success


def test_paper_protocol_scenario_rounds_the_overrun_to_whole_steps():
    for name in PAPER:
        scenario = paper_protocol_scenario(name)
        steps = scenario.overrun / scenario.control_step
        assert steps == pytest.approx(round(steps), abs=1e-9)
    assert paper_protocol_scenario("paper-leo", overrun=10.0).overrun == 10.0


def test_scenario_for_protocol():
    leo = SCENARIOS["paper-leo"]
    assert SlidingModeController.scenario_for_protocol(leo, "paper") == paper_protocol_scenario(leo)
    assert SlidingModeController.scenario_for_protocol(leo, "strict") == leo
    assert StrictSlidingModeController.scenario_for_protocol(leo, "paper") == leo
    with pytest.raises(ValueError):
        SlidingModeController.scenario_for_protocol(leo, "other")


# -- bang-bang and the bound ----------------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER)
def test_thrust_is_bang_bang(paper_runs, name):
    result, _ = paper_runs[name]
    limit = result.scenario.thrust_limit
    magnitude = np.hypot(result.thrusts[:, 0], result.thrusts[:, 1])
    dt = np.diff(result.times)
    at_bound = magnitude >= AT_BOUND * limit
    thrusting = magnitude > THRUSTING * limit
    # Most of the thrusting time is at the bound, and most of the delta-V is spent there.
    assert np.sum(dt[at_bound]) > 0.5 * np.sum(dt[thrusting])
    assert np.sum((magnitude * dt)[at_bound]) > 0.8 * result.delta_v_km_s


def test_example2_thrust_is_mostly_circumferential(paper_runs):
    # Section VI: "the radial component is very small" (Fig. 8).
    result, _ = paper_runs["paper-geo"]
    dt = np.diff(result.times)
    assert np.sum(np.abs(result.thrusts[:, 0]) * dt) < 0.02 * np.sum(np.abs(result.thrusts[:, 1]) * dt)


@pytest.mark.parametrize("runs", ["paper_runs", "strict_runs"])
@pytest.mark.parametrize("name", PAPER)
def test_thrust_bound_is_never_exceeded(request, runs, name):
    result, actions = request.getfixturevalue(runs)[name]
    assert np.all(np.hypot(actions[:, 0], actions[:, 1]) <= 1.0 + 1e-6)
    limit = result.scenario.thrust_limit
    assert np.all(np.hypot(result.thrusts[:, 0], result.thrusts[:, 1]) <= limit * (1.0 + 1e-9))


def test_thrust_request_far_from_the_reference_is_bounded():
    controller = SlidingModeController("paper-leo")
    obs, _ = OrbitTransferEnv("paper-leo").reset(seed=0)
    controller.predict(obs, episode_start=True)
    memory = controller._memory[0]
    state = np.array([7000.0, 1.0, 2.0, 2e-3])  # hundreds of km and km/s off the reference
    thrust = controller._thrust(state, 100.0, memory)
    assert math.hypot(*thrust) == pytest.approx(controller.scenario.thrust_limit, rel=1e-12)


# -- the sliding variables (Fig. 11) --------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER)
def test_sliding_variables_converge(paper_runs, name):
    result, _ = paper_runs[name]
    p = TABLE2[name]
    s1, s2 = result.extras["s1"], result.extras["s2"]
    assert s1.shape == s2.shape == (len(result.thrusts),)
    # Well inside the boundary layer and still shrinking. Example 1's radial surface relaxes at
    # eta_1/Phi_1 = 1.75e-3 /s, and the overrun gives it three such time constants: about e^-3.
    for s, phi in ((s1, p.phi_r), (s2, p.phi_theta)):
        assert abs(s[-1]) < 0.1 * phi
        assert abs(s[-1]) < 0.05 * np.max(np.abs(s))
        assert abs(s[-1]) <= abs(s[int(0.9 * len(s))]) + 1e-9 * phi  # (or at round-off)


def test_example2_s1_diverges_at_first_then_converges(paper_runs):
    # Section VI on Fig. 11: "The time history of s1 diverges at first and finally converges to
    # zero". The kick starts on the radial surface, leaves it while the thrust is mostly
    # circumferential, and comes back.
    result, _ = paper_runs["paper-geo"]
    s1 = np.abs(result.extras["s1"])
    peak = int(np.argmax(s1))
    assert s1[0] < 1e-3 * s1[peak] and 0 < peak < len(s1) - 1
    assert s1[-1] < 1e-3 * s1[peak]


@pytest.mark.parametrize("name", PAPER)
def test_table2_units_arc_length_channel_crosses_its_boundary_layer(paper_runs, name):
    # The unit reading: with s_2 in km/s (arc length), |s_2| starts well outside Phi_2, so the
    # switching term acts and the layer is crossed. Read in rad/s, the same run's angular-rate
    # error never reaches 1 % of Phi_2: eta_2 and Phi_2 would do nothing.
    result, _ = paper_runs[name]
    p = TABLE2[name]
    s2 = np.abs(result.extras["s2"])
    assert s2.max() > 5.0 * p.phi_theta and s2[-1] < p.phi_theta
    rate_error = s2 / result.states[:-1, 0]  # rad/s
    assert rate_error.max() < 1e-2 * p.phi_theta


# -- the strict variant ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER)
def test_strict_variant_meets_the_criterion_at_t_f(strict_runs, name):
    result, _ = strict_runs[name]
    assert result.scenario == SCENARIOS[name] and result.scenario.overrun == 0.0
    assert result.times[-1] == pytest.approx(result.scenario.t_f)
    assert result.success, result.terminal_error
    assert result.extras["s1"].shape == (len(result.thrusts),)


@pytest.mark.parametrize("name", PAPER)
def test_planned_reference_is_feasible_and_reaches_the_target(name):
    scenario = SCENARIOS[name]
    plan = plan_finite_burns(scenario)
    assert np.all(np.hypot(plan.thrusts[:, 0], plan.thrusts[:, 1])
                  <= PLANNED_THRUST_FRACTION * scenario.thrust_limit * (1.0 + 1e-12))
    error = scenario.terminal_error(plan.states[-1])
    assert error.position_km < 1e-3 * scenario.position_tolerance
    assert error.velocity_km_s < 1e-3 * scenario.velocity_tolerance
    # Past t_f the plan coasts on the final (circular) orbit.
    x_d, xdd_d = plan(scenario.t_f + 100.0)
    r_f, _, _, theta_dot_f = scenario.target_state
    assert x_d[0] == pytest.approx(r_f, abs=1e-3 * scenario.position_tolerance)
    assert x_d[0] * x_d[3] == pytest.approx(r_f * theta_dot_f, abs=1e-3 * scenario.velocity_tolerance)
    assert abs(xdd_d[0]) < 1e-9


def test_planned_burns_that_do_not_fit_are_refused():
    with pytest.raises(ValueError, match="do not fit"):
        plan_finite_burns(SCENARIOS["paper-geo"], thrust_fraction=0.5)


# -- construction and the predictor interface -----------------------------------------------------
def test_parameters_come_from_table2_or_must_be_given():
    assert SlidingModeController("paper-leo").parameters == TABLE2["paper-leo"]
    assert StrictSlidingModeController("paper-geo").parameters == TABLE2["paper-geo"]
    other = SCENARIOS["paper-leo"].replace(name="my-leo")
    with pytest.raises(ValueError, match="Table 2"):
        SlidingModeController(other)
    with pytest.raises(ValueError):
        SlidingModeController("random-leo")
    given = SlidingModeParameters(0.1, 0.05, 1e-4, 1e-4, 0.1, 0.01)
    assert SlidingModeController(other, parameters=given).parameters is given
    with pytest.raises(ValueError):
        SlidingModeParameters(0.1, 0.05, -1e-4, 1e-4, 0.1, 0.01)


def test_controller_built_for_another_episode_length_refuses():
    obs, _ = OrbitTransferEnv(paper_protocol_scenario("paper-leo")).reset(seed=0)
    with pytest.raises(ValueError, match="t_f"):
        SlidingModeController("paper-leo").predict(obs, episode_start=True)


@pytest.mark.parametrize("cls", [SlidingModeController, StrictSlidingModeController])
def test_predict_single_and_batched(cls):
    scenario = SCENARIOS["paper-geo"]
    env = OrbitTransferEnv(scenario)
    obs0, _ = env.reset(seed=0)
    observations = [obs0]
    for _ in range(5):
        obs, *_ = env.step(np.array([0.0, 1.0]))
        observations.append(obs)

    single = cls(scenario)
    first, _ = single.predict(obs0, episode_start=True)
    assert first.shape == (2,) and first.dtype == np.float32
    for obs in observations[1:]:
        later, _ = single.predict(obs, episode_start=False)
    assert len(single.episode_extras()["s1"]) == len(observations)

    # A new episode in the same slot starts its memory afresh.
    again, _ = single.predict(obs0, episode_start=True)
    np.testing.assert_array_equal(again, first)
    assert len(single.episode_extras()["s1"]) == 1

    batched = cls(scenario)
    batch = np.stack([obs0, observations[-1], obs0])
    actions, _ = batched.predict(batch, episode_start=np.array([True, True, True]))
    assert actions.shape == (3, 2)
    np.testing.assert_array_equal(actions[0], first)
    np.testing.assert_array_equal(actions[2], first)
    np.testing.assert_allclose(actions[1], later, atol=1e-6)
