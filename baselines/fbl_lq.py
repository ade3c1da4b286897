"""Feedback linearization + time-varying LQ tracking of the Lambert orbit (Lee & Cochran 1997, FBL).

Eq. (43) in the Brunovsky form of Eq. (30), z' = A z + B2 nu with nu = f(X) + B(X) u, tracks the
reference arc with the cost of Eq. (44) (backward Riccati sweep, :func:`solve_tracking`); the
thrust is Eq. (28), u = B(X)^-1 (nu - f(X)), saturated. For any scenario the weights are Example
1's carried by the transfer time (:func:`transported_weights`) and, with theta free, the reference
is the cheapest Lambert arc (:func:`theta_free_reference_scenario`). The derivation, the readings
of the paper (z_df, the 9e-11 r-weight, epsilon(t)) and the rules: docs/paper-notes.md, section
"Feedback linearization + time-varying LQ".

Units: z in km, rad, km/s, rad/s; nu in km/s^2, rad/s^2; t in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from baselines.base import ReferenceController, saturate
from orbit_env import LambertError, Scenario
from orbit_env.dynamics import feedback_linearizing_thrust, thrust_magnitude
from orbit_env.scenarios import paper_leo

#: Q0 of Eq. (44) exactly as printed (Sec. VI), on the [r, theta, r_dot, theta_dot] errors:
#: km^-2, rad^-2, (km/s)^-2, (rad/s)^-2, in units of R's (km/s^2)^-2 and (rad/s^2)^-2.
Q_DIAG_PRINTED = (9.0e11, 7.4e-16, 3.53e-6, 8.0e-5)
#: Q0 this controller uses: the printed one with the r-weight 9e11 read as 9e-11 (a misprinted
#: exponent sign).
#:
#: Why: each channel of Eq. (44) is a double integrator whose optimal closed loop has natural
#: frequency (q_pos / R)^(1/4) and damping ratio sqrt((1 + q_vel / (2 sqrt(q_pos R))) / 2).
#: With 9e-11 the r channel has 3.1e-3 rad/s and damping 0.77: the orbital rate's scale
#: (1.1e-3 rad/s), like the theta_dot channel (sqrt(8e-5) = 8.9e-3 rad/s), and the printed r_dot
#: weight 3.53e-6 shapes it. With 9e11 the r channel would have 974 rad/s (a 1 ms time
#: constant: jumping onto the Lambert arc's r_dot at t = 0 takes ~974 x 0.03 km/s = 30 km/s^2,
#: some 3000 g, and still 0.64 km/s^2 with :class:`PlateauEpsilon`'s ramp), the r_dot weight
#: 3.53e-6 would be irrelevant beside 2 sqrt(9e11) = 1.9e6, and S_f's r-weight 1e-5 would be
#: invisible. Flown in the environment (1 s zero-order hold, |u| <= 0.1 g) the 9e11 loop is
#: unstable: it saturates at every step and misses the target by hundreds of km.
Q_DIAG_PAPER = (9.0e-11, 7.4e-16, 3.53e-6, 8.0e-5)
#: S_f of Eq. (44) as printed, on the final [r, theta, r_dot, theta_dot] errors (same units as Q0
#: times s).
S_F_DIAG_PAPER = (1.0e-5, 3.0e-7, 0.7, 0.7)
#: R of Eq. (44) as printed, on nu = [r_ddot, theta_ddot]: (km/s^2)^-2, (rad/s^2)^-2.
R_DIAG_PAPER = (1.0, 1.0)


class FeedbackLinearizationError(ValueError):
    """The FBL method cannot be applied to this scenario (the message says why)."""


#: The scenario the printed weights belong to: the paper gives Q0, S_f and R for Example 1 only.
WEIGHTS_EXAMPLE: Scenario = paper_leo()
#: Powers of t_f(Example 1) / t_f that carry each weight to another transfer time
#: (:func:`transported_weights`): Q0 on [r, theta, r_dot, theta_dot], then S_f.
_Q_TIME_POWERS = (4, 4, 2, 2)
_S_F_TIME_POWERS = (3, 3, 1, 1)


@dataclass(frozen=True)
class TrackingWeights:
    """Diagonals of Q0, S_f and R of Eq. (44) (units as :data:`Q_DIAG_PAPER`, :data:`S_F_DIAG_PAPER`,
    :data:`R_DIAG_PAPER`)."""

    q_diag: tuple[float, float, float, float]
    s_f_diag: tuple[float, float, float, float]
    r_diag: tuple[float, float]


def transported_weights(scenario: Scenario) -> TrackingWeights:
    """Example 1's weights carried to ``scenario``'s transfer time t_f.

    The rule: with R kept, q_pos t_f^4, q_vel t_f^2, S_f,pos t_f^3 and S_f,vel t_f stay those of
    Example 1 (:data:`WEIGHTS_EXAMPLE`), in both channels. Why: Eq. (30) is two decoupled double
    integrators and the weights are diagonal, so each channel is its own LQ problem; written in
    tau = t / t_f (the time epsilon(t) is already written in), its cost is R / t_f^3 times

        1/2 (S_p t_f^3 / R) e(1)^2 + 1/2 (S_v t_f / R) e'(1)^2
            + 1/2 int_0^1 [(q_p t_f^4 / R) e^2 + (q_v t_f^2 / R) e'^2 + e''^2] dtau,

    so with these four numbers fixed the optimal tracker in tau is Example 1's: closed-loop
    frequencies, damping and terminal pull the same fractions of the transfer. (Lengths cancel
    within a channel, so neither the radius nor the rad-versus-km units enter.) On Example 1 the
    ratio is exactly 1 and the printed weights come back bit for bit (with the r-weight read as
    9e-11, :data:`Q_DIAG_PAPER`).
    """
    ratio = WEIGHTS_EXAMPLE.t_f / scenario.t_f
    return TrackingWeights(
        q_diag=tuple(q * ratio**n for q, n in zip(Q_DIAG_PAPER, _Q_TIME_POWERS)),
        s_f_diag=tuple(s * ratio**n for s, n in zip(S_F_DIAG_PAPER, _S_F_TIME_POWERS)),
        r_diag=tuple(R_DIAG_PAPER),
    )


# -- the reference when the final polar angle is free --------------------------------------------
#: Transfer angles scanned (rad, per revolution) for the cheapest Lambert arc of a theta-free
#: scenario, before a bounded refinement around the best.
_ANGLE_SCAN_POINTS = 180


def theta_free_reference_scenario(scenario: Scenario) -> Scenario:
    """The scenario whose reference the tracker follows: for a theta-free Lambert scenario, a copy
    with the nominal final angle replaced by the one of the cheapest Lambert arc.

    With theta free, the target's polar angle is only nominal, and a Lambert arc to it would pin
    an arbitrary angle: on Example 1 with theta free and a nominal angle of 1 rad the arc costs
    12 km/s impulsively and the tracker misses by 1000 km. The paper's reference is the Lambert
    orbit; with the angle free, the one chosen is the arc of the least impulsive two-burn delta-V
    over all single-revolution transfer angles in the direction of motion (a scan of
    _ANGLE_SCAN_POINTS angles, then Brent's method around the best). Scenarios that enforce theta,
    and "final_orbit" ones (their reference never uses the target angle), come back unchanged.

    Raises:
        FeedbackLinearizationError: when no transfer angle has a Lambert arc.
    """
    if scenario.enforced[1] or scenario.reference != "lambert":
        return scenario
    from scipy.optimize import minimize_scalar

    theta_0, direction = scenario.initial_state[1], math.copysign(1.0, scenario.initial_state[3])
    r_f, _, r_dot_f, theta_dot_f = scenario.target_state

    def candidate(angle: float) -> Scenario | None:
        try:
            return scenario.replace(target_state=(r_f, theta_0 + direction * angle, r_dot_f, theta_dot_f))
        except (ValueError, LambertError):  # e.g. collinear with the focus: no plane, no arc
            return None

    def cost(angle: float) -> float:
        copy = candidate(angle)
        return math.inf if copy is None else copy.reference_trajectory.impulsive_delta_v

    step = 2.0 * math.pi / _ANGLE_SCAN_POINTS
    angles = step * (np.arange(_ANGLE_SCAN_POINTS) + 0.5)
    costs = np.array([cost(a) for a in angles])
    if not np.any(np.isfinite(costs)):
        raise FeedbackLinearizationError(
            f"scenario {scenario.name!r}: theta is free but no transfer angle in (0, 2 pi) has a "
            f"Lambert arc in t_f = {scenario.t_f:g} s; FBL needs a reference arc"
        )
    best = float(angles[int(np.argmin(costs))])
    refined = minimize_scalar(cost, bounds=(best - step, best + step), method="bounded",
                              options={"xatol": 1e-9})
    angle = float(refined.x) if refined.fun <= costs.min() else best
    return candidate(angle)

#: Brunovsky form of Eq. (30): z = [z1, z2], z1 = [r, theta], z2 = [r_dot, theta_dot].
A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
B2 = np.vstack([np.zeros((2, 2)), np.eye(2)])

_UPPER = np.triu_indices(4)


# -- epsilon(t) ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlateauEpsilon:
    """epsilon(t) of Fig. 3: ``floor`` at both ends, 1 in the middle, smooth ramps between.

    Fig. 3 is only a picture; the paper says epsilon(t) was chosen "to obtain a control law with
    a thrust-coast-thrust shape and to avoid extremely steep peaks in commanded accelerations at
    both ends of the trajectory". Q weights the tracking error, so epsilon = 1 in the middle holds
    the craft on the Lambert coast arc, while a small epsilon at the ends lets it leave the
    initial orbit and merge with the final one over a while, instead of being yanked onto the
    arc at t = 0 (on Example 1 a constant epsilon = 1 commands 1.4 times the 0.1 g bound there;
    this shape peaks at 0.6 of it).

    With s = t / t_f and the C^1 ramp h(x) = 3x^2 - 2x^3 on [0, 1] (0 below, 1 above)::

        epsilon(t) = floor + (1 - floor) * h(s / ramp) * h((1 - s) / ramp),

    symmetric about t_f / 2: floor at t = 0 and t_f, 1 on [ramp t_f, (1 - ramp) t_f].

    Parameters chosen so that delta-V is near the printed value (Table 3, 0.430523 km/s on
    Example 1), because Fig. 3 is not numeric: ``ramp = 0.28, floor = 0`` gives 0.4296 km/s.
    Delta-V grows with ``ramp`` by about 0.03 km/s per 0.1 (0.25 gives 0.4208, 0.31 gives
    0.4385) and falls as ``floor`` rises (0.05 gives 0.4206); tests/test_fbl_lq.py reports it.

    Attributes:
        ramp: length of each ramp as a fraction of t_f, in (0, 0.5].
        floor: epsilon at t = 0 and t = t_f, in [0, 1] (dimensionless).
    """

    ramp: float = 0.28
    floor: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 < self.ramp <= 0.5):
            raise ValueError(f"ramp must lie in (0, 0.5], got {self.ramp!r}")
        if not (0.0 <= self.floor <= 1.0):
            raise ValueError(f"floor must lie in [0, 1], got {self.floor!r}")

    def __call__(self, t: float, t_f: float) -> float:
        """epsilon at time ``t`` (s) of a transfer lasting ``t_f`` s (dimensionless)."""
        s = t / t_f
        shape = _smoothstep(s / self.ramp) * _smoothstep((1.0 - s) / self.ramp)
        return self.floor + (1.0 - self.floor) * shape


@dataclass(frozen=True)
class ConstantEpsilon:
    """epsilon(t) = ``value`` at all times (dimensionless): a time-invariant Q."""

    value: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value) and self.value >= 0.0):
            raise ValueError(f"value must be finite and >= 0, got {self.value!r}")

    def __call__(self, t: float, t_f: float) -> float:
        """epsilon at time ``t`` (s): the constant."""
        return self.value


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


#: The epsilon(t) used when none is given.
DEFAULT_EPSILON = PlateauEpsilon()


# -- the LQ tracker ------------------------------------------------------------------------------
class TrackingSolution:
    """P(t) and w(t) = g(t) - P(t) z_d(t) of one backward sweep, as dense interpolants on [0, t_f].

    Built by :func:`solve_tracking`. Units: z in km, rad, km/s, rad/s; t in s; P in the units of
    S_f; nu in km/s^2, rad/s^2.

    Attributes:
        t_f: final time, s.
        S_f, R: the terminal and control weights (4x4, 2x2).
        Q: Q(t) as a callable, 4x4.
        desired: ``desired(t) -> (z_d, a_d)``, the reference and its acceleration.
        z_df: the desired final state.
        n_rhs: right-hand-side evaluations the sweep took.
    """

    def __init__(self, t_f, Q, S_f, R, desired, z_df, dense, n_rhs) -> None:
        self.t_f = float(t_f)
        self.Q, self.S_f, self.R, self.desired, self.z_df = Q, S_f, R, desired, z_df
        self.R_inv = np.linalg.inv(R)
        self.S = B2 @ self.R_inv @ B2.T
        self._dense = dense
        self.n_rhs = int(n_rhs)

    def P(self, t: float) -> np.ndarray:
        """Riccati solution P(t), 4x4 symmetric."""
        return _unpack(self._dense(float(t))[:10])

    def w(self, t: float) -> np.ndarray:
        """w(t) = g(t) - P(t) z_d(t), shape (4,)."""
        return self._dense(float(t))[10:]

    def g(self, t: float) -> np.ndarray:
        """The textbook adjoint g(t) (g(t_f) = S_f z_df): w + P z_d, shape (4,)."""
        y = self._dense(float(t))
        return y[10:] + _unpack(y[:10]) @ self.desired(t)[0]

    def gain(self, t: float) -> np.ndarray:
        """Feedback gain K(t) = R^-1 B2^T P(t), 2x4: nu = -K (z - z_d) + R^-1 B2^T w."""
        return self.R_inv @ B2.T @ self.P(t)

    def nu(self, z, t: float) -> np.ndarray:
        """nu = -R^-1 B2^T (P z - g) at state z (km, rad, km/s, rad/s) and time t (s):
        [r_ddot, theta_ddot] in km/s^2, rad/s^2."""
        y = self._dense(float(t))
        z_d, _ = self.desired(t)
        error = np.asarray(z, dtype=float) - z_d
        return -self.R_inv @ (B2.T @ (_unpack(y[:10]) @ error - y[10:]))

    def riccati_rhs(self, t: float, P: np.ndarray) -> np.ndarray:
        """P' from the Riccati equation, -P' = A^T P + P A - P S P + Q(t)."""
        return -(A.T @ P + P @ A - P @ self.S @ P + self.Q(t))

    def adjoint_rhs(self, t: float, P: np.ndarray, g: np.ndarray) -> np.ndarray:
        """g' from the textbook adjoint equation, -g' = (A - S P)^T g + Q(t) z_d."""
        return -((A - self.S @ P).T @ g + self.Q(t) @ self.desired(t)[0])


def solve_tracking(
    t_f: float,
    Q: Callable[[float], np.ndarray],
    S_f: np.ndarray,
    R: np.ndarray,
    desired: Callable[[float], tuple[np.ndarray, np.ndarray]],
    z_df: np.ndarray,
    *,
    rtol: float = 1e-9,
    atol_P: np.ndarray | None = None,
    atol_w: np.ndarray | None = None,
) -> TrackingSolution:
    """Integrate the tracking Riccati equation and the feed-forward backwards from t_f to 0.

    Args:
        t_f: final time, s.
        Q: ``Q(t)``, 4x4 state weight (positive semidefinite).
        S_f: 4x4 terminal weight (positive semidefinite).
        R: 2x2 control weight (positive definite).
        desired: ``desired(t) -> (z_d, a_d)``: reference state (4,) and its acceleration (2,).
        z_df: desired final state (4,).
        rtol: relative tolerance of SciPy's LSODA (it switches to a stiff method by itself,
            which the printed r-weight 9e11 needs).
        atol_P, atol_w: absolute tolerances on the entries of P (4x4) and w (4,); by default
            1e-3 rtol times each entry's size (its terminal value or the steady state of
            Q(t_f / 2)), and 1e-20.

    Returns:
        The dense solution; raises RuntimeError if the integration fails.
    """
    S_f = np.asarray(S_f, dtype=float)
    R = np.asarray(R, dtype=float)
    z_df = np.asarray(z_df, dtype=float)
    S = B2 @ np.linalg.inv(R) @ B2.T

    def rhs(t, y):
        P = _unpack(y[:10])
        _, a_d = desired(t)
        dP = -(A.T @ P + P @ A - P @ S @ P + Q(t))
        dw = -((A - S @ P).T @ y[10:] + P @ B2 @ a_d)
        return np.concatenate([dP[_UPPER], dw])

    z_d_f, _ = desired(t_f)
    y_f = np.concatenate([S_f[_UPPER], S_f @ (z_df - z_d_f)])
    atol = np.concatenate([
        (atol_P if atol_P is not None else _default_atol_P(Q, S_f, R, t_f, rtol))[_UPPER],
        atol_w if atol_w is not None else np.full(4, 1e-20),
    ])
    # Integrate in the time to go, tau = t_f - t, from 0: the stiff boundary layer at t_f (1 ms
    # wide with the printed 9e11) needs first steps finer than the float spacing of t near t_f.
    sol = solve_ivp(lambda tau, y: -rhs(t_f - tau, y), (0.0, t_f), y_f, method="LSODA",
                    dense_output=True, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"backward Riccati sweep failed: {sol.message}")
    time_to_go = sol.sol
    return TrackingSolution(t_f, Q, S_f, R, desired, z_df, lambda t: time_to_go(t_f - t), sol.nfev)


def _default_atol_P(Q, S_f, R, t_f, rtol) -> np.ndarray:
    # The entries of P span 1e-10 to 1 in these units: scale each by its own size.
    size = np.maximum(np.abs(S_f), np.abs(steady_riccati_scale(Q(0.5 * t_f), R)))
    # Entries that stay 0 (between the r and theta channels) still need a positive tolerance.
    return 1e-3 * rtol * np.maximum(size, 1e-12 * np.max(size))


def steady_riccati_scale(Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Steady Riccati solution of the two decoupled double integrators (r and theta channels),
    using only Q's diagonal: P12 = sqrt(q_pos R), P22 = sqrt(R (2 P12 + q_vel)), P11 = P12 P22 / R.
    Exact for diagonal Q and R; used for tolerances and as a closed-form check."""
    P = np.zeros((4, 4))
    for pos, vel, rho in ((0, 2, R[0, 0]), (1, 3, R[1, 1])):
        p12 = math.sqrt(Q[pos, pos] * rho)
        p22 = math.sqrt(rho * (2.0 * p12 + Q[vel, vel]))
        P[pos, pos] = p12 * p22 / rho
        P[pos, vel] = P[vel, pos] = p12
        P[vel, vel] = p22
    return P


def _unpack(upper: np.ndarray) -> np.ndarray:
    P = np.zeros((4, 4))
    P[_UPPER] = upper
    return P + np.triu(P, 1).T


# -- the controller ------------------------------------------------------------------------------
class ReferenceArc:
    """z_d(t) and a_d(t) of a scenario's reference on [0, t_f], t_f included as the left limit.

    The scenario's reference switches to the final orbit at t_f itself; the tracked arc ends
    there, so t = t_f is evaluated just before the switch. Units km, rad, km/s, rad/s, km/s^2,
    rad/s^2.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.reference = scenario.reference_trajectory
        self._t_last = float(np.nextafter(scenario.t_f, 0.0))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(z_d, a_d) at time ``t`` (s), shapes (4,) and (2,)."""
        return self.reference(min(float(t), self._t_last))

    def target_state(self) -> np.ndarray:
        """z_df: the scenario's target state, with theta on the 2 pi branch nearest the arc's end."""
        return self.scenario.unwrapped_target()


class FeedbackLinearizationLQ(ReferenceController):
    """The paper's FBL method: feedback linearization + time-varying LQ tracking of Eq. (44).

    Args:
        scenario: the scenario (or its id); its reference on [0, t_f] is z_d(t) (with theta free,
            the cheapest Lambert arc: :func:`theta_free_reference_scenario`).
        epsilon: epsilon(t) of Q(t) = epsilon(t) Q0, called as ``epsilon(t, t_f)`` (t, t_f in s);
            default :data:`DEFAULT_EPSILON`.
        q_diag: Q0 on [r, theta, r_dot, theta_dot]: km^-2, rad^-2, (km/s)^-2, (rad/s)^-2;
            default :func:`transported_weights` (the paper's, read with 9e-11, on Example 1).
        s_f_diag: S_f, same units; default :func:`transported_weights`. Components the scenario
            leaves free at t_f get weight 0.
        r_diag: R on nu = [r_ddot, theta_ddot]: (km/s^2)^-2, (rad/s^2)^-2; default (1, 1).
        z_df: desired final state (km, rad, km/s, rad/s); default the target state of the
            reference's scenario.
        rtol: relative tolerance of the backward sweep.

    Raises:
        FeedbackLinearizationError: when the reference's impulses need more time at the thrust
            bound than t_f, or theta is free and no Lambert arc exists at any angle.

    Attributes:
        solution: the sweep for the scenario's own start (:class:`TrackingSolution`: P(t), g(t),
            nu(z, t), ...). An episode starting elsewhere gets a sweep of its own.
        saturated_steps, total_steps: how many thrust commands so far exceeded the bound (and
            were scaled down to it), out of how many.

    After t_f (a scenario with overrun) the command is zero thrust.
    """

    name = "fbl_lq"

    def __init__(
        self,
        scenario: Scenario | str,
        *,
        epsilon: Callable[[float, float], float] | None = None,
        q_diag=None,
        s_f_diag=None,
        r_diag=None,
        z_df=None,
        rtol: float = 1e-9,
    ) -> None:
        super().__init__(scenario)
        self.reference_scenario = theta_free_reference_scenario(self.scenario)
        _check_reference_can_be_flown(self.reference_scenario)
        self.epsilon = DEFAULT_EPSILON if epsilon is None else epsilon
        derived = transported_weights(self.scenario)
        q_diag = derived.q_diag if q_diag is None else q_diag
        s_f_diag = derived.s_f_diag if s_f_diag is None else s_f_diag
        r_diag = derived.r_diag if r_diag is None else r_diag
        self.Q0 = _diagonal("q_diag", q_diag, 4, positive=False)
        enforced = np.asarray(self.scenario.enforced, dtype=float)
        # A free final component (Example 2's polar angle) carries no terminal weight.
        self.S_f = _diagonal("s_f_diag", s_f_diag, 4, positive=False) * np.outer(enforced, enforced)
        self.R = _diagonal("r_diag", r_diag, 2, positive=True)
        if z_df is not None:
            z_df = np.asarray(z_df, dtype=float)
            if z_df.shape != (4,) or not np.all(np.isfinite(z_df)):
                raise ValueError(f"z_df must be 4 finite numbers, got {z_df!r}")
        self.z_df = z_df
        self.rtol = float(rtol)
        self.saturated_steps = 0
        self.total_steps = 0
        self.solution = self._sweep(self.scenario, self.reference_scenario)

    def Q(self, t: float) -> np.ndarray:
        """Q(t) = epsilon(t) Q0 (4x4)."""
        return self.epsilon(t, self.scenario.t_f) * self.Q0

    def _sweep(self, scenario: Scenario, reference: Scenario | None = None) -> TrackingSolution:
        """The backward sweep for an episode of ``scenario`` tracking ``reference``'s arc (by
        default :func:`theta_free_reference_scenario` of it)."""
        desired = ReferenceArc(theta_free_reference_scenario(scenario) if reference is None else reference)
        z_df = desired.target_state() if self.z_df is None else self.z_df
        # nu is wanted to 1e-9 of the thrust bound, so w's rate entries to R times that. Its
        # position entries feed the rate entries, which decay at the closed loop's rate
        # P22 / R (or the orbital rate, if slower): an error there reaches nu divided by it.
        # (With the printed 9e11 a tighter bound only chases round-off: w's position entries
        # integrate the difference of two nearly equal terms of size P12 a_d.)
        a_tol = 1e-9 * scenario.thrust_limit * np.array([1.0, 1.0 / scenario.length_scale]) * np.diag(self.R)
        steady = steady_riccati_scale(self.Q(0.5 * scenario.t_f), self.R)
        rate = np.maximum(math.sqrt(scenario.mu / scenario.length_scale**3),
                          np.diag(steady)[2:] / np.diag(self.R))
        atol_w = np.concatenate([rate * a_tol, a_tol])
        return solve_tracking(scenario.t_f, self.Q, self.S_f, self.R, desired, z_df,
                              rtol=self.rtol, atol_w=atol_w)

    # -- controller hooks ------------------------------------------------------------------------
    def _start_episode(self, state, target, t):
        scenario = super()._start_episode(state, target, t)
        # w and z_d depend on the reference, which another start changes: sweep again.
        solution = self.solution if scenario is self.scenario else self._sweep(scenario)
        return scenario, solution

    def _thrust(self, state, t, memory):
        scenario, solution = memory
        if t >= scenario.t_f:
            return np.zeros(2)
        nu = solution.nu(state, t)
        r, _, r_dot, theta_dot = (float(v) for v in state)
        # Eq. (28): u = B(X)^-1 (nu - f(X)).
        thrust = np.array(feedback_linearizing_thrust(r, r_dot, theta_dot, nu[0], nu[1], scenario.mu))
        self.total_steps += 1
        if thrust_magnitude(thrust[0], thrust[1]) > scenario.thrust_limit:
            self.saturated_steps += 1
        return saturate(thrust, scenario.thrust_limit)


def _check_reference_can_be_flown(reference: Scenario) -> None:
    """Refuse a scenario (``reference``: its reference's scenario) whose reference the bounded
    thrust cannot even approach.

    The tracker follows the reference arc (it does not know the bound); the arc's impulses,
    burnt at the bound, already take |dV| / u_max. When that exceeds t_f the thrust saturates
    for the whole transfer and the tracking law means nothing: the method does not apply.
    """
    delta_v = reference.reference_trajectory.impulsive_delta_v
    burn_time = delta_v / reference.thrust_limit
    if burn_time >= reference.t_f:
        raise FeedbackLinearizationError(
            f"scenario {reference.name!r}: the reference's impulses (|dV| = {delta_v:.6g} km/s) take "
            f"{burn_time:.6g} s at the thrust bound {reference.thrust_limit:.6g} km/s^2, not less than "
            f"t_f = {reference.t_f:g} s: FBL tracks that reference and cannot apply; a longer t_f "
            "or a higher thrust_limit is needed"
        )


def _diagonal(name: str, values, size: int, *, positive: bool) -> np.ndarray:
    d = np.asarray(values, dtype=float).reshape(-1)
    if d.shape != (size,) or not np.all(np.isfinite(d)):
        raise ValueError(f"{name} must be {size} finite numbers, got {values!r}")
    if not np.all(d > 0.0 if positive else d >= 0.0):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'}, got {values!r}")
    return np.diag(d)
