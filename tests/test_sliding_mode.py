"""The sliding-mode controllers: the paper's runs (Lee & Cochran 1997, Section VI) and the strict variant."""

import math
import re

import numpy as np
import pytest

from baselines.harness import run_episode
from baselines.paper import PRINTED_DELTA_V
from baselines.sliding_mode import (
    PAPER_EXAMPLES,
    PLANNED_THRUST_FRACTION,
    TABLE2,
    ZOH_RATE_STEP_LIMIT,
    BurnPlanError,
    BurnsDoNotFitError,
    SlidingModeController,
    SlidingModeParameters,
    SlidingModeStepError,
    StrictSlidingModeController,
    _BurnPlanner,
    check_control_step,
    derived_parameters,
    paper_example_of,
    paper_protocol_scenario,
    plan_finite_burns,
    similarity_scales,
    table2_parameters,
    transported_parameters,
)
from orbit_env import G0, MU_EARTH, SCENARIOS, OrbitTransferEnv, Scenario, circular_state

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
    controller.predict(obs, episode_start=True)  # plans for the nominal start
    # The same episode seen from a state hundreds of km and km/s off the reference it planned.
    far = [7000.0, 1.0, 2.0, 2e-3]
    obs, _ = OrbitTransferEnv("paper-leo").reset(seed=0, options={"initial_state": far})
    action, _ = controller.predict(obs, episode_start=False)
    assert math.hypot(*action) == pytest.approx(1.0, rel=1e-6)  # float32 actions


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


# -- construction and the predictor interface -----------------------------------------------------
def test_parameters_are_derived_or_given_and_checked():
    assert SlidingModeController("paper-leo").parameters == TABLE2["paper-leo"]
    assert StrictSlidingModeController("paper-geo").parameters == TABLE2["paper-geo"]
    other = SCENARIOS["paper-leo"].replace(name="my-leo")
    assert SlidingModeController(other).parameters == TABLE2["paper-leo"]
    with pytest.raises(ValueError, match="one Scenario"):
        SlidingModeController("random-leo")
    given = SlidingModeParameters(0.1, 0.05, 1e-4, 1e-4, 0.1, 0.01)
    assert SlidingModeController(other, parameters=given).parameters is given
    with pytest.raises(ValueError, match="eta_r"):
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


# -- Table 2 for any scenario: the similarity rule ------------------------------------------------
LEO, GEO = SCENARIOS["paper-leo"], SCENARIOS["paper-geo"]
#: Relative round-off allowed where the rule's arithmetic is compared with a closed form.
RULE_RTOL = 1e-12


@pytest.mark.parametrize("name", PAPER)
def test_rule_reproduces_table2_exactly_on_the_paper_scenarios(name):
    scenario = SCENARIOS[name]
    for variant in (scenario, scenario.replace(name="renamed"), paper_protocol_scenario(scenario)):
        assert transported_parameters(variant) == TABLE2[name]  # float equality, not approx
        assert derived_parameters(variant) == TABLE2[name]
        assert table2_parameters(variant) == TABLE2[name]
        assert paper_example_of(variant).name == name


def test_rule_recognizes_the_physics_not_the_name():
    # Same name, half the thrust: the Lambert reference and its delta-V are unchanged, the time
    # scale T = dV / u_max doubles, so lambda and eta halve and Phi stays.
    half = LEO.replace(thrust_limit=0.05 * G0)
    assert half.name == "paper-leo" and paper_example_of(half) is None
    with pytest.raises(ValueError, match="neither of the paper's examples"):
        table2_parameters(half)
    p, table = derived_parameters(half), TABLE2["paper-leo"]
    for name in ("lambda_r", "lambda_theta", "eta_r", "eta_theta"):
        assert getattr(p, name) == pytest.approx(0.5 * getattr(table, name), rel=RULE_RTOL)
    assert (p.phi_r, p.phi_theta) == (table.phi_r, table.phi_theta)


@pytest.mark.parametrize("kind", ["lambert", "final_orbit"])
def test_rule_keeps_the_examples_dimensionless_parameters(kind):
    example = PAPER_EXAMPLES[kind]
    if kind == "lambert":
        scenario = Scenario(name="other", initial_state=circular_state(6900.0), target_state=circular_state(7400.0, 3.02836),
                            t_f=2900.0, thrust_limit=0.07 * G0)
    else:
        scenario = GEO.replace(initial_state=(42164.0, math.pi, 0.0, 5.0e-5), thrust_limit=0.6 * G0)
    own, ref = similarity_scales(scenario), similarity_scales(example.scenario)
    assert own.delta_v != pytest.approx(ref.delta_v, rel=1e-3) and own.thrust != ref.thrust
    p, q = transported_parameters(scenario), example.parameters
    for channel in ("r", "theta"):
        lam, eta, phi = (getattr(p, f"{n}_{channel}") for n in ("lambda", "eta", "phi"))
        lam0, eta0, phi0 = (getattr(q, f"{n}_{channel}") for n in ("lambda", "eta", "phi"))
        assert lam * own.burn_time == pytest.approx(lam0 * ref.burn_time, rel=RULE_RTOL)
        assert eta / own.thrust == pytest.approx(eta0 / ref.thrust, rel=RULE_RTOL)
        assert phi / own.delta_v == pytest.approx(phi0 / ref.delta_v, rel=RULE_RTOL)


# -- the control step: the zero-order-hold guard ---------------------------------------------------
def _zoh_poles(lam_h: float, k_h: float) -> np.ndarray:
    """Poles of e'' = -(lambda + k) e' - lambda k e under a zero-order hold of one step h,
    from the exact discretization of the double integrator (x = [e, e'], u held over h)."""
    a, b = lam_h + k_h, lam_h * k_h  # in units of 1/h and 1/h^2
    transition = np.array([[1.0, 1.0], [0.0, 1.0]]) - np.outer([0.5, 1.0], [b, a])
    return np.linalg.eigvals(transition)


def test_zoh_limit_is_where_the_discrete_loop_stops_decaying_monotonically():
    # The limit's justification, checked: with (lambda + k) h <= 1 both poles are real and in
    # [0, 1) (monotone decay, like the continuous loop); between 1 and 2 one pole is negative
    # (the error flips sign every step); past 2 the loop is unstable.
    grid = np.linspace(0.05, 0.95, 19)  # both rates > 0 (a zero rate is a pole at exactly 1)
    for share in grid:  # lambda h = share * total, k h = the rest
        for total in (0.05, 0.5, ZOH_RATE_STEP_LIMIT):
            poles = _zoh_poles(share * total, (1.0 - share) * total)
            assert np.all(np.abs(poles.imag) < 1e-12) and np.all(poles.real >= -1e-12) and np.all(poles.real < 1.0)
    ringing = _zoh_poles(1.2, 0.3)  # (lambda + k) h = 1.5
    assert np.min(ringing.real) < 0.0 and np.max(np.abs(ringing)) < 1.0
    assert np.max(np.abs(_zoh_poles(1.8, 0.3))) > 1.0  # 2.1
    assert np.max(np.abs(_zoh_poles(1.05, 1.05))) > 1.0  # 2.1


def test_table2_sits_well_inside_the_limit_on_its_own_grids():
    for name in PAPER:
        products = TABLE2[name].rate_step_products(SCENARIOS[name].control_step)
        assert max(products.values()) < 0.25 * ZOH_RATE_STEP_LIMIT


GEO_10S = GEO.replace(control_step=10.0, max_integration_step=10.0)


def test_derived_parameters_are_capped_for_a_coarse_grid():
    # Table 2's Example 2 column on a 10 s grid has (lambda_1 + eta_1/Phi_1) dt = 21.4.
    assert TABLE2["paper-geo"].rate_step_products(10.0)["r"] > 20.0
    p, table = derived_parameters(GEO_10S), TABLE2["paper-geo"]
    products = p.rate_step_products(GEO_10S.control_step)
    for channel in ("r", "theta"):
        assert products[channel] == pytest.approx(ZOH_RATE_STEP_LIMIT, rel=1e-12)
        # Only the rates slow down: eta (the switching authority) is kept, Phi widens.
        assert getattr(p, f"eta_{channel}") == getattr(table, f"eta_{channel}")
        assert getattr(p, f"phi_{channel}") > getattr(table, f"phi_{channel}")
    check_control_step(p, GEO_10S.control_step)  # the derived ones pass the guard


@pytest.mark.parametrize("cls", [SlidingModeController, StrictSlidingModeController])
def test_explicit_parameters_too_fast_for_the_step_are_refused(cls):
    with pytest.raises(SlidingModeStepError, match=r"lambda_r = 2 1/s .* 10 s .* lambda_r <= ") as info:
        cls(GEO_10S, parameters=TABLE2["paper-geo"])
    assert isinstance(info.value, ValueError) and "ZOH_RATE_STEP_LIMIT" in str(info.value)
    # Example 1's column on a 10 s grid is just over (1.0175): the message gives the largest lambda.
    leo_10s = LEO.replace(control_step=10.0, max_integration_step=10.0)
    with pytest.raises(SlidingModeStepError, match=r"lambda_r <= 0\.09825 1/s"):
        cls(leo_10s, parameters=TABLE2["paper-leo"])


@pytest.mark.parametrize("protocol", ["paper", "strict"])
def test_no_runaway_burn_on_a_coarse_grid(protocol):
    # Table 2's Example 2 column on this grid burnt 176 km/s: lambda_1 dt = 20 overshoots every step.
    cls = SlidingModeController if protocol == "paper" else StrictSlidingModeController
    scenario = cls.scenario_for_protocol(GEO_10S, protocol)
    result = run_episode(cls(scenario), scenario)
    assert result.success, result.terminal_error
    assert result.delta_v_km_s < 1.002 * GEO.reference_trajectory.impulsive_delta_v


# -- the strict planner on scenarios nobody tuned for ---------------------------------------------
_A_BAR = 7078.0  # km, the intermediate circle of the inward mirror of Example 1
#: Scenarios the parameters were never tuned on, each with its thrust-bounded minimum-fuel
#: delta-V (km/s) from baselines.fuel_optimal.solve_fuel_optimal on this project's machine
#: (local optima of a nonconvex problem: the ratio below is against the best one found), or None
#: where that solver raised.
UNTUNED = {
    # (i) the inward mirror of Example 1 (its time reverse: the same floor).
    "inward-7378-6778": (Scenario(
        name="inward-7378-6778", initial_state=circular_state(7378.0),
        target_state=circular_state(6778.0, math.sqrt(MU_EARTH / _A_BAR**3) * LEO.t_f),
        t_f=LEO.t_f, thrust_limit=0.1 * G0, control_step=1.0, max_integration_step=1.0), 0.340669),
    # (ii) another LEO raise, another angle and time.
    "leo-6900-7400": (Scenario(
        name="leo-6900-7400", initial_state=circular_state(6900.0), target_state=circular_state(7400.0, 3.02836),
        t_f=2900.0, thrust_limit=0.1 * G0, control_step=1.0, max_integration_step=1.0), 0.269792),
    # (iii) Example 1 at half the thrust (burns twice as long), under the paper's own name.
    "paper-leo-0.05g": (LEO.replace(thrust_limit=0.05 * G0), 0.373554),
    # (iv) Example 1 on a 10 s grid (Table 2's lambda_1 dt would be 1.0175: capped).
    "paper-leo-10s": (LEO.replace(control_step=10.0, max_integration_step=10.0), 0.340681),
    # (v) the apogee kick with 300 s, with another initial rate, and on a 10 s grid.
    "paper-geo-300s": (GEO.replace(t_f=300.0), 1.368087),
    "paper-geo-rate-5e-5": (GEO.replace(initial_state=(42164.0, math.pi, 0.0, 5.0e-5)), 0.966491),
    "paper-geo-10s": (GEO_10S, 1.368089),
}
#: The aim: the strict variant within this factor of the minimum-fuel floor.
FLOOR_FACTOR = 1.05
#: Feasible transfers where the planned family (two burns at 95 % of the bound, each steered
#: linearly in time) falls short: burns of 900-1100 s, a third of an orbit, where the floor's
#: steering turns far from linear (floors from solve_fuel_optimal as above). A delta-V-minimizing
#: SQP over the same family (tried, not shipped) still ends at 2.08 on the near-pi case and
#: cannot fit the descent below 1.05 x the bound: it is the family, not the Newton method.
HARD = {
    "descent-7386-6727": (Scenario(
        name="descent-7386-6727", initial_state=circular_state(7386.0), target_state=circular_state(6727.0, 2.7297),
        t_f=2396.5, thrust_limit=0.1 * G0, control_step=10.0, max_integration_step=10.0), 1.811706),
    "near-pi-7192-7007": (Scenario(
        name="near-pi-7192-7007", initial_state=circular_state(7192.0), target_state=circular_state(7007.0, 2.9972),
        t_f=3113.0, thrust_limit=0.1 * G0, control_step=10.0, max_integration_step=10.0), 1.768889),
}
_HARD_MARKS = {
    "descent-7386-6727": pytest.mark.xfail(
        raises=BurnsDoNotFitError, strict=True,
        reason="floor 1.812 km/s (burns 0-1074 s, 1623-2396 s); two linearly steered burns at 0.95 of "
        "the bound need the whole 2340 s window"),
    "near-pi-7192-7007": pytest.mark.xfail(
        raises=AssertionError, strict=True,
        reason="succeeds at 2.348 km/s, 1.33 x the floor 1.769 km/s: linear steering over 1200 s burns"),
}


def _run_untuned(name):
    scenario, floor = {**UNTUNED, **HARD}[name]
    return _fly(StrictSlidingModeController, scenario), scenario, floor


@pytest.fixture(scope="module")
def untuned_runs():
    return {name: _run_untuned(name) for name in UNTUNED}


@pytest.mark.parametrize("name", list(UNTUNED) + [pytest.param(n, marks=_HARD_MARKS[n]) for n in HARD])
def test_strict_variant_succeeds_on_untuned_scenarios(untuned_runs, name):
    (result, actions), scenario, floor = untuned_runs[name] if name in untuned_runs else _run_untuned(name)
    assert result.success, result.terminal_error
    assert np.all(np.hypot(actions[:, 0], actions[:, 1]) <= 1.0 + 1e-6)
    assert result.delta_v_t_f_km_s > scenario.reference_trajectory.impulsive_delta_v
    if floor is not None:
        assert result.delta_v_t_f_km_s <= FLOOR_FACTOR * floor


def test_paper_law_on_an_untuned_scenario_ends_on_the_final_orbit():
    scenario = paper_protocol_scenario(UNTUNED["inward-7378-6778"][0])
    result = run_episode(SlidingModeController(scenario), scenario)
    assert result.success, result.terminal_error
    assert result.delta_v_km_s < 1.05 * scenario.reference_trajectory.impulsive_delta_v


def test_planner_steps_never_leave_the_burn_domain():
    # Whatever the Newton direction, the step taken keeps every duration and the coast positive:
    # no burn can start before 0 or overlap the other.
    planner = _BurnPlanner(LEO, PLANNED_THRUST_FRACTION, 20.0)
    rng = np.random.default_rng(0)
    z = planner.impulse_guess(planner.thrust)
    for _ in range(200):
        dz = rng.normal(size=z.shape) * np.where(np.arange(z.size) % 3 == 2, 3000.0, 1.0)
        z_next = z + planner.boundary_step(z, dz) * dz
        assert np.all(z_next[planner.durations] > 0.0) and planner.coast(z_next) > 0.0
        starts = [start for start, _ in planner.windows(z_next)]
        assert min(starts) >= 0.0
        z = z_next


def test_burns_that_truly_do_not_fit_are_reported_as_such():
    # 0.01 g needs 3300 s of burning for the 0.324 km/s of Example 1's impulses: more than t_f.
    # The error says so, with no negative start times and no remedy that cannot work.
    weak = LEO.replace(thrust_limit=0.01 * G0, control_step=10.0, max_integration_step=10.0)
    with pytest.raises(BurnsDoNotFitError, match="do not fit") as info:
        plan_finite_burns(weak)
    message = str(info.value)
    assert isinstance(info.value, BurnPlanError) and isinstance(info.value, ValueError)
    windows = re.findall(r"\[(-?[\d.]+), (-?[\d.]+)\]", message.split("burns [", 1)[1])
    assert windows and all(float(a) >= 0.0 and float(b) >= float(a) for a, b in windows)
    assert "fuel_optimal" in message


def test_a_settling_hold_longer_than_t_f_is_a_burn_plan_error_not_an_internal_message():
    # A request far shorter than the sliding surfaces' time constants (the issue's infeasible
    # 300 s request got "hold must be in [0, t_f)"): the method says the request is too short.
    import dataclasses

    from baselines.sliding_mode import BurnsDoNotFitError, derived_parameters, plan_finite_burns

    scenario = SCENARIOS["paper-leo"]
    slow = dataclasses.replace(derived_parameters(scenario), lambda_r=1e-4, lambda_theta=1e-4)
    with pytest.raises(BurnsDoNotFitError, match="too short for this method"):
        plan_finite_burns(scenario, slow)
