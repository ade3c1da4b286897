"""The paper's FBL controller (Lee & Cochran 1997, Secs. IV and VI): the backward Riccati sweep,
the tracking feed-forward, Table 3's delta-V, the thrust-coast-thrust shape, the thrust bound and
the predictor interface. Tests marked "report" print numbers (run with ``-s``) and assert little.
"""

import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from baselines.fbl_lq import (
    A,
    B2,
    Q_DIAG_PAPER,
    Q_DIAG_PRINTED,
    R_DIAG_PAPER,
    S_F_DIAG_PAPER,
    WEIGHTS_EXAMPLE,
    ConstantEpsilon,
    FeedbackLinearizationError,
    FeedbackLinearizationLQ,
    ReferenceArc,
    PlateauEpsilon,
    TrackingWeights,
    solve_tracking,
    steady_riccati_scale,
    theta_free_reference_scenario,
    transported_weights,
)
from baselines.harness import run_episode
from baselines.paper import PRINTED_DELTA_V
from orbit_env import G0, MU_EARTH, SCENARIOS, OrbitTransferEnv, Scenario, circular_state

LEO = SCENARIOS["paper-leo"]
GEO = SCENARIOS["paper-geo"]

#: Table 3's FBL delta-V, 0.430523 km/s, within 2 %. The paper gives epsilon(t) only as the
#: picture of Fig. 3, so PlateauEpsilon's ramp was chosen to come near the printed value; 2 % is
#: what a ramp of 0.25 to 0.31 t_f spans (delta-V moves about 0.003 km/s per 0.01), and the
#: project's Example 1 already differs from the paper's in small ways (t_f = 2782.019 s, MU_EARTH)
#: that move the impulsive delta-V by 1 % (0.32414 against the printed 0.321066 km/s).
FBL_TABLE3_TOLERANCE = 0.02
#: Riccati / adjoint residual, relative to the size of the equation's terms, with the derivative
#: taken by central differences (step RESIDUAL_STEP_S) of the dense solution: the difference's
#: truncation error is ~(h / 100 s)^2 = 1e-8 and the sweep's rtol 1e-9, so 1e-5 leaves margin.
RESIDUAL_TOL = 1e-5
RESIDUAL_STEP_S = 0.01
#: P(0) of a constant-Q sweep over a horizon long against the slowest closed-loop mode
#: (the theta channel's 3e-6 /s: e^-18 of the terminal condition remains) against the ARE.
ARE_HORIZON_S = 3.0e6
ARE_RTOL = 1e-6
#: First-order optimality: for a perturbation alpha * delta(t) of the optimal nu, the odd part of
#: the cost change, (J(+) - J(-)) / 2, is below this fraction of its even part. A feed-forward
#: missing its P B2 a_d term gives a ratio of about 50 here, the right one 7e-6.
STATIONARITY_TOL = 1e-3
#: Thrust-coast-thrust, measurably: the peak |u| over the middle third of [0, t_f] is below this
#: fraction of the peak |u| over the first sixth, and of the peak over the last sixth.
COAST_FRACTION = 0.1
#: Slack on the thrust bound for float32 actions (the env scales action * thrust_limit).
BOUND_SLACK = 1e-6


@pytest.fixture(scope="module")
def leo():
    """The default controller on Example 1 and one episode through the harness, with timings."""
    t0 = time.perf_counter()
    controller = FeedbackLinearizationLQ(LEO)
    t1 = time.perf_counter()
    result = run_episode(controller, LEO)
    t2 = time.perf_counter()
    return controller, result, t1 - t0, t2 - t1


def _relative_residuals(lhs, rhs, terms):
    """|lhs - rhs| / (sum of |terms|), entrywise where the terms are non-zero; exact elsewhere."""
    scale = sum(np.abs(term) for term in terms)
    nonzero = scale > 0.0
    assert np.all(lhs[~nonzero] == rhs[~nonzero])
    return np.abs(lhs - rhs)[nonzero] / scale[nonzero]


# -- the sweep -----------------------------------------------------------------------------------
def test_sweep_starts_from_the_terminal_conditions(leo):
    controller, *_ = leo
    sol = controller.solution
    np.testing.assert_array_equal(sol.P(LEO.t_f), controller.S_f)
    np.testing.assert_array_equal(sol.w(LEO.t_f), controller.S_f @ (sol.z_df - sol.desired(LEO.t_f)[0]))
    z_df = np.array(LEO.target_state)
    np.testing.assert_allclose(sol.z_df, z_df, rtol=1e-15)
    np.testing.assert_allclose(sol.g(LEO.t_f), controller.S_f @ z_df, rtol=1e-12)


def test_riccati_residual_at_sample_times(leo):
    controller, *_ = leo
    sol, h = controller.solution, RESIDUAL_STEP_S
    for t in np.linspace(10.0, LEO.t_f - 10.0, 9):
        P = sol.P(t)
        np.testing.assert_allclose(P, P.T, rtol=0, atol=0)
        assert np.all(np.linalg.eigvalsh(P) > -1e-12 * np.abs(P).max())
        dP = (sol.P(t + h) - sol.P(t - h)) / (2.0 * h)
        terms = (A.T @ P, P @ A, P @ sol.S @ P, sol.Q(t))
        assert _relative_residuals(dP, sol.riccati_rhs(t, P), terms).max() < RESIDUAL_TOL, t


def test_feed_forward_satisfies_the_textbook_adjoint_equation(leo):
    # The sweep carries w = g - P z_d; rebuilt, g must obey -g' = (A - S P)^T g + Q z_d.
    controller, *_ = leo
    sol, h = controller.solution, RESIDUAL_STEP_S
    for t in np.linspace(10.0, LEO.t_f - 10.0, 9):
        P, g = sol.P(t), sol.g(t)
        dg = (sol.g(t + h) - sol.g(t - h)) / (2.0 * h)
        terms = (np.abs((A - sol.S @ P).T) @ np.abs(g), np.abs(sol.Q(t)) @ np.abs(sol.desired(t)[0]))
        assert _relative_residuals(dg, sol.adjoint_rhs(t, P, g), terms).max() < RESIDUAL_TOL, t


@pytest.mark.parametrize("q_diag", [Q_DIAG_PAPER, Q_DIAG_PRINTED], ids=["r-weight 9e-11", "printed 9e11"])
def test_constant_q_long_horizon_reaches_the_algebraic_riccati_solution(q_diag):
    Q, R = np.diag(q_diag), np.diag(R_DIAG_PAPER)
    sweep = solve_tracking(ARE_HORIZON_S, lambda t: Q, np.diag(S_F_DIAG_PAPER), R,
                           lambda t: (np.zeros(4), np.zeros(2)), np.zeros(4))
    P_are = solve_continuous_are(A, B2, Q, R)
    np.testing.assert_allclose(sweep.P(0.0), P_are, rtol=ARE_RTOL, atol=ARE_RTOL * np.abs(P_are).max() * 1e-12)
    # The closed form per channel (used for tolerances) is the same solution.
    np.testing.assert_allclose(steady_riccati_scale(Q, R), P_are, rtol=1e-9, atol=0)


# -- the feed-forward ----------------------------------------------------------------------------
def test_a_free_motion_of_the_linear_system_is_tracked_exactly():
    # The cost of Eq. (44) charges nu itself, so only a reference with a_d = 0 (a free motion of
    # z' = A z) can be followed at zero cost: from a start on it, with z_df at its end, nu = 0.
    t_f, z0 = LEO.t_f, np.array(LEO.initial_state)

    def desired(t):
        return np.array([z0[0] + 0.1 * t, z0[1] + z0[3] * t, 0.1, z0[3]]), np.zeros(2)

    epsilon = PlateauEpsilon()
    sweep = solve_tracking(t_f, lambda t: epsilon(t, t_f) * np.diag(Q_DIAG_PAPER), np.diag(S_F_DIAG_PAPER),
                           np.diag(R_DIAG_PAPER), desired, desired(t_f)[0])
    for t in np.linspace(0.0, t_f, 7):
        z_d, _ = desired(t)
        np.testing.assert_array_equal(sweep.nu(z_d, t), np.zeros(2))
        np.testing.assert_allclose(sweep.g(t), sweep.P(t) @ z_d, rtol=1e-12)


def _linear_cost(sweep, e0, delta, alpha):
    """J of Eq. (44) for the Brunovsky system z' = A z + B2 nu under nu = nu*(z, t) + alpha delta(t),
    integrated in the error e = z - z_d (e' = A e + B2 (nu - a_d)) to keep the precision."""
    def rhs(t, y):
        e = y[:4]
        z_d, a_d = sweep.desired(t)
        nu = sweep.nu(z_d + e, t) + alpha * delta(t)
        return np.concatenate([A @ e + B2 @ (nu - a_d), [0.5 * (e @ sweep.Q(t) @ e + nu @ sweep.R @ nu)]])

    scale = np.array([1e-3, 1e-7, 1e-6, 1e-10, 1e-16])
    sol = solve_ivp(rhs, (0.0, sweep.t_f), np.concatenate([e0, [0.0]]), method="DOP853",
                    rtol=1e-11, atol=1e-3 * scale)
    final_error = sweep.desired(sweep.t_f)[0] + sol.y[:4, -1] - sweep.z_df
    return sol.y[4, -1] + 0.5 * final_error @ sweep.S_f @ final_error


def test_tracking_law_is_stationary_for_the_cost_of_eq_44(leo):
    # nu = -R^-1 B2^T (P z - g) minimizes Eq. (44) for the linear system: a perturbation of it
    # changes J only at second order. This checks P, g and the sign conventions together,
    # from the scenario's own start (off the Lambert arc) with the real z_d, a_d and z_df.
    controller, *_ = leo
    sweep = controller.solution
    t_f = sweep.t_f
    e0 = np.array(LEO.initial_state) - sweep.desired(0.0)[0]

    def delta(t):
        return np.array([1e-5 * math.sin(2.0 * math.pi * t / t_f + 0.3), 1e-9 * math.sin(3.0 * math.pi * t / t_f)])

    j0, j_plus, j_minus = (_linear_cost(sweep, e0, delta, alpha) for alpha in (0.0, 1.0, -1.0))
    even = 0.5 * (j_plus + j_minus) - j0
    odd = 0.5 * (j_plus - j_minus)
    assert even > 0.0
    assert abs(odd) < STATIONARITY_TOL * even, (odd, even)


#: On the arc, nu's radial channel leaves a_d by ~1 % to ~80 % at the paper's r-weight (measured
#: 0.9 %, 82 %, 9 % at t = 0, t_f/2, t_f - 100 s), and matches it to rounding at the printed 9e11.
ARC_GAP_AT_PAPER_WEIGHT = 1e-3
ARC_GAP_AT_PRINTED_WEIGHT = 1e-9


def test_nu_leaves_the_reference_acceleration_unless_the_r_weight_is_huge():
    """From an exact start on the Lambert arc, with z_df its end, nu is not a_d.

    The cost of Eq. (44) charges nu, not nu - a_d: on the arc, J's gradient is R a_d != 0, so the
    optimal tracker leaves the arc a little to save control. Only in the high-gain limit (the
    printed r-weight 9e11) does the radial feed-forward reach a_d.
    """
    arc = ReferenceArc(LEO)
    z_end = arc(LEO.t_f)[0]
    for q_diag, below in ((Q_DIAG_PAPER, False), (Q_DIAG_PRINTED, True)):
        sweep = FeedbackLinearizationLQ(LEO, q_diag=q_diag, epsilon=ConstantEpsilon(1.0), z_df=z_end).solution
        for t in (0.0, 0.5 * LEO.t_f, LEO.t_f - 100.0):
            z_d, a_d = arc(t)
            radial_gap = abs(sweep.nu(z_d, t)[0] - a_d[0]) / abs(a_d[0])
            if below:
                assert radial_gap < ARC_GAP_AT_PRINTED_WEIGHT, (t, radial_gap)
            else:
                assert radial_gap > ARC_GAP_AT_PAPER_WEIGHT, (t, radial_gap)


# -- Example 1 through the environment -------------------------------------------------------------
def test_table3_delta_v_within_tolerance(leo):
    _, result, *_ = leo
    printed = PRINTED_DELTA_V["paper-leo"]["fbl_lq"]
    assert result.end_reason == "final_time"
    assert abs(result.delta_v_km_s - printed) <= FBL_TABLE3_TOLERANCE * printed, result.delta_v_km_s


def test_thrust_coast_thrust_profile(leo):
    _, result, *_ = leo
    t_f = LEO.t_f
    t = result.times[1:]  # each thrust is held over the step ending at t
    magnitude = np.hypot(result.thrusts[:, 0], result.thrusts[:, 1])
    first = magnitude[t <= t_f / 6.0].max()
    middle = magnitude[(t > t_f / 3.0) & (t <= 2.0 * t_f / 3.0)].max()
    last = magnitude[t > 5.0 * t_f / 6.0].max()
    assert middle < COAST_FRACTION * first
    assert middle < COAST_FRACTION * last


def test_thrust_bound_is_never_exceeded(leo):
    _, result, *_ = leo
    magnitude = np.hypot(result.thrusts[:, 0], result.thrusts[:, 1])
    assert magnitude.max() <= LEO.thrust_limit * (1.0 + BOUND_SLACK)
    # Commands far off the arc saturate, and are scaled to the bound, not clipped per axis.
    far_off = FeedbackLinearizationLQ(LEO)
    env = OrbitTransferEnv(LEO)
    obs, _ = env.reset(seed=0, options={"initial_state": [6900.0, 0.3, 0.5, 1.2e-3]})
    action, _ = far_off.predict(obs, episode_start=np.array([True]))
    assert float(np.hypot(*action)) == pytest.approx(1.0, abs=1e-6)
    assert far_off.saturated_steps == far_off.total_steps == 1


def test_example1_never_saturates_at_the_paper_weights(leo):
    # The paper's weights keep FBL-LQ's command inside the 0.1 g bound on every step of Example 1
    # (the printed 9e11 saturates nearly every step: the test below).
    controller, result, *_ = leo
    assert controller.total_steps == len(result.thrusts)
    assert controller.saturated_steps == 0


#: Moving the plateau's ramp by +-0.03 moves Example 1's delta-V by about 2 % (measured -2.0 % and
#: +2.1 %): the reproduction does not hinge on the exact ramp we read off Fig. 3.
EPSILON_RAMP_STEP = 0.03
EPSILON_SENSITIVITY = 0.03


def test_delta_v_moves_a_few_percent_with_the_epsilon_ramp(leo):
    _, nominal, *_ = leo
    base = PlateauEpsilon()
    for ramp in (base.ramp - EPSILON_RAMP_STEP, base.ramp + EPSILON_RAMP_STEP):
        result = run_episode(FeedbackLinearizationLQ(LEO, epsilon=PlateauEpsilon(ramp=round(ramp, 6))), LEO)
        change = (result.delta_v_km_s - nominal.delta_v_km_s) / nominal.delta_v_km_s
        assert 0.0 < abs(change) <= EPSILON_SENSITIVITY, (ramp, change)


def test_printed_r_weight_9e11_saturates_and_misses():
    # Evidence for reading 9e11 as 9e-11: with 9e11 the r channel's closed loop is ~1000 rad/s,
    # which a 1 s zero-order hold cannot realise; the loop saturates and misses by far.
    controller = FeedbackLinearizationLQ(LEO, q_diag=Q_DIAG_PRINTED)
    result = run_episode(controller, LEO)
    assert controller.saturated_steps >= 0.99 * controller.total_steps
    assert not result.success
    assert np.hypot(result.thrusts[:, 0], result.thrusts[:, 1]).max() <= LEO.thrust_limit * (1.0 + BOUND_SLACK)


# -- the predictor interface -----------------------------------------------------------------------
def test_predict_single_and_batched_agree(leo):
    nominal = leo[0]
    off = [LEO.initial_state[0] + 5.0, 0.0, 0.0, LEO.initial_state[3]]
    envs = [OrbitTransferEnv(LEO), OrbitTransferEnv(LEO)]
    obs = [envs[0].reset(seed=0)[0], envs[1].reset(seed=0, options={"initial_state": off})[0]]
    singles = [FeedbackLinearizationLQ(LEO), FeedbackLinearizationLQ(LEO)]
    batched = FeedbackLinearizationLQ(LEO)
    for step in range(4):
        start = step == 0
        single_actions = [c.predict(o, episode_start=np.array([start]))[0] for c, o in zip(singles, obs)]
        batch_actions, state = batched.predict(np.stack(obs), state="kept", episode_start=np.array([start, start]))
        assert state == "kept"
        assert batch_actions.shape == (2, 2) and batch_actions.dtype == np.float32
        assert single_actions[0].shape == (2,)
        np.testing.assert_array_equal(batch_actions, np.stack(single_actions))
        obs = [env.step(a)[0] for env, a in zip(envs, single_actions)]
    assert nominal.name == "fbl_lq"


# -- arguments -------------------------------------------------------------------------------------
def test_epsilon_shape_and_validation():
    epsilon = PlateauEpsilon(ramp=0.25, floor=0.1)
    t_f = 1000.0
    assert epsilon(0.0, t_f) == pytest.approx(0.1) and epsilon(t_f, t_f) == pytest.approx(0.1)
    assert epsilon(250.0, t_f) == pytest.approx(1.0) and epsilon(500.0, t_f) == 1.0
    assert epsilon(100.0, t_f) == pytest.approx(epsilon(900.0, t_f))
    for bad in ({"ramp": 0.0}, {"ramp": 0.6}, {"floor": -0.1}, {"floor": 2.0}):
        with pytest.raises(ValueError):
            PlateauEpsilon(**bad)
    with pytest.raises(ValueError):
        ConstantEpsilon(-1.0)


def test_weights_are_validated_and_free_components_unweighted():
    with pytest.raises(ValueError):
        FeedbackLinearizationLQ(LEO, q_diag=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        FeedbackLinearizationLQ(LEO, r_diag=(1.0, 0.0))
    with pytest.raises(ValueError):
        FeedbackLinearizationLQ(LEO, s_f_diag=(1.0, -1.0, 1.0, 1.0))
    # Example 2 leaves the final polar angle free: no terminal weight on it.
    geo = FeedbackLinearizationLQ("paper-geo")
    assert geo.S_f[1, 1] == 0.0 and geo.S_f[0, 0] == transported_weights(GEO).s_f_diag[0]


# -- weights for any scenario: Example 1's, carried by the transfer time ---------------------------
def test_rule_reproduces_the_printed_weights_on_example1():
    printed = TrackingWeights(Q_DIAG_PAPER, S_F_DIAG_PAPER, R_DIAG_PAPER)
    assert WEIGHTS_EXAMPLE.t_f == LEO.t_f
    # Float equality: the ratio of t_f is exactly 1 on Example 1 (and on a copy of other name or thrust).
    for scenario in (LEO, LEO.replace(name="renamed", thrust_limit=0.05 * G0)):
        assert transported_weights(scenario) == printed
    controller = FeedbackLinearizationLQ(LEO)
    np.testing.assert_array_equal(np.diag(controller.Q0), Q_DIAG_PAPER)
    np.testing.assert_array_equal(np.diag(controller.S_f), S_F_DIAG_PAPER)


#: Relative agreement of the time-scaled gains of two sweeps (each solved to rtol 1e-9).
GAIN_SIMILARITY_RTOL = 1e-5


def test_rule_gives_the_same_tracker_in_units_of_t_f():
    # The claim behind the rule, checked on the Riccati solutions themselves: with the weights
    # transported, K(t) = R^-1 B2^T P(t) at the same fraction of the transfer, times t_f^2 on the
    # position errors and t_f on the rate errors, is Example 1's.
    epsilon = PlateauEpsilon()
    sweeps = {}
    for scenario in (LEO, GEO):
        t_f, w = scenario.t_f, transported_weights(scenario)
        sweeps[t_f] = solve_tracking(t_f, lambda t, t_f=t_f, q=np.diag(w.q_diag): epsilon(t, t_f) * q,
                                     np.diag(w.s_f_diag), np.diag(w.r_diag),
                                     lambda t: (np.zeros(4), np.zeros(2)), np.zeros(4))
    for tau in (0.0, 0.1, 0.5, 0.9, 0.99):
        scaled = []
        for t_f, sweep in sweeps.items():
            K = sweep.gain(tau * t_f)
            scaled.append(np.hstack([K[:, :2] * t_f**2, K[:, 2:] * t_f]))
        np.testing.assert_allclose(scaled[1], scaled[0], rtol=GAIN_SIMILARITY_RTOL,
                                   atol=GAIN_SIMILARITY_RTOL * np.abs(scaled[0]).max())


# -- theta free: a reference that does not pin the nominal angle ------------------------------------
def _theta_free_leo(nominal_angle: float) -> Scenario:
    return LEO.replace(target_state=circular_state(7378.0, nominal_angle), enforced=(True, False, True, True))


def test_theta_free_reference_is_the_cheapest_arc_whatever_the_nominal_angle():
    chosen = [theta_free_reference_scenario(_theta_free_leo(a)) for a in (1.0, 2.9496, 5.5)]
    angles = [s.target_state[1] for s in chosen]
    assert max(angles) - min(angles) < 1e-6
    best = chosen[0].reference_trajectory.impulsive_delta_v
    for offset in (-0.02, 0.02):  # a local minimum of the impulsive delta-V over the angle
        neighbour = LEO.replace(target_state=circular_state(7378.0, angles[0] + offset))
        assert neighbour.reference_trajectory.impulsive_delta_v > best
    # Enforced theta, or a reference that never uses the target angle: unchanged.
    assert theta_free_reference_scenario(LEO) is LEO
    assert theta_free_reference_scenario(GEO) is GEO


def test_theta_free_scenario_with_an_arbitrary_nominal_angle_succeeds():
    # Before: the Lambert arc to the nominal 1 rad cost 12 km/s impulsively and FBL missed by 1000 km.
    scenario = _theta_free_leo(1.0)
    result = run_episode(FeedbackLinearizationLQ(scenario), scenario)
    assert result.success, result.terminal_error
    assert result.delta_v_km_s < 1.5 * LEO.reference_trajectory.impulsive_delta_v


def test_a_reference_the_bound_cannot_follow_is_refused():
    # 0.01 g burns Example 1's 0.324 km/s of impulses in 3305 s, longer than t_f = 2782 s.
    with pytest.raises(FeedbackLinearizationError, match=r"take 330\d\.\d+ s at the thrust bound .* t_f = 2782"):
        FeedbackLinearizationLQ(LEO.replace(thrust_limit=0.01 * G0))


# -- scenarios nobody tuned for ---------------------------------------------------------------------
_A_BAR = 7078.0  # km
UNTUNED = {
    "inward-7378-6778": Scenario(
        name="inward-7378-6778", initial_state=circular_state(7378.0),
        target_state=circular_state(6778.0, math.sqrt(MU_EARTH / _A_BAR**3) * LEO.t_f),
        t_f=LEO.t_f, thrust_limit=0.1 * G0, control_step=1.0, max_integration_step=1.0),
    "leo-6900-7400": Scenario(
        name="leo-6900-7400", initial_state=circular_state(6900.0), target_state=circular_state(7400.0, 3.02836),
        t_f=2900.0, thrust_limit=0.1 * G0, control_step=1.0, max_integration_step=1.0),
    "paper-leo-0.05g": LEO.replace(thrust_limit=0.05 * G0),
    "paper-leo-10s": LEO.replace(control_step=10.0, max_integration_step=10.0),
    "paper-geo-300s": GEO.replace(t_f=300.0),
    "paper-geo-rate-5e-5": GEO.replace(initial_state=(42164.0, math.pi, 0.0, 5.0e-5)),
    "paper-geo-10s": GEO.replace(control_step=10.0, max_integration_step=10.0),
}
_EXPECTED_MISSES = {
    "paper-leo-0.05g": "the transported tracker asks 0.6 of 0.1 g at the ends, 1.2 x this bound: it "
                       "saturates for 282 s and misses by 0.43 km and 2.0 m/s (FBL never looks at the bound)",
    "paper-leo-10s": "as on Example 1 itself (1.04 m/s), the printed S_f is a soft terminal weight: "
                     "0.38 km and 1.1 m/s at t_f",
}
#: FBL on the GEO kick within this factor of the minimum-fuel floor (solve_fuel_optimal: 1.368087,
#: 0.966491 and 1.368089 km/s for the three GEO variants; the 10 s grid pays 1.5 % for its steps).
GEO_FLOOR_FACTOR = 1.02
_GEO_FLOORS = {"paper-geo-300s": 1.368087, "paper-geo-rate-5e-5": 0.966491, "paper-geo-10s": 1.368089}


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=_EXPECTED_MISSES[n])) if n in _EXPECTED_MISSES else n
    for n in UNTUNED
])
def test_fbl_on_untuned_scenarios(name):
    scenario = UNTUNED[name]
    controller = FeedbackLinearizationLQ(scenario)
    result = run_episode(controller, scenario)
    assert np.hypot(result.thrusts[:, 0], result.thrusts[:, 1]).max() <= scenario.thrust_limit * (1.0 + BOUND_SLACK)
    assert result.success, result.terminal_error
    if name in _GEO_FLOORS:
        assert result.delta_v_km_s <= GEO_FLOOR_FACTOR * _GEO_FLOORS[name]
