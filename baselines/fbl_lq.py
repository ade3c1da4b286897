"""Feedback linearization + time-varying LQ tracking of the Lambert orbit (Lee & Cochran 1997, FBL).

The paper's Section IV turns Eq. (43), ``x'' = f(X) + B(X) u``, into the Brunovsky form of
Eq. (30) with the state ``z = X = [r, theta, r_dot, theta_dot]`` (Eq. 29) and the new input
``nu = f(X) + B(X) u`` (Eq. 26)::

    z' = A z + B2 nu,   A = [[0, I], [0, 0]],   B2 = [[0], [I]].

Section VI tracks the Lambert orbit z_d(t) with the cost of Eq. (44)::

    J = 1/2 e(t_f)^T S_f e(t_f) + 1/2 int_0^t_f [ (z - z_d)^T Q(t) (z - z_d) + nu^T R nu ] dt,
    e(t_f) = z(t_f) - z_df,   Q(t) = epsilon(t) Q0,

whose minimizer is the textbook linear tracker (Kirk, *Optimal Control Theory*, Sec. 5.2)::

    nu = -R^-1 B2^T (P z - g),
    -P' = A^T P + P A - P S P + Q,            P(t_f) = S_f,         S = B2 R^-1 B2^T,
    -g' = (A - S P)^T g + Q z_d,              g(t_f) = S_f z_df.

Both are integrated backwards once, at construction, with SciPy. Numerically we carry
``w = g - P z_d`` instead of g: ``P z - g = P (z - z_d) - w`` then has no cancellation between
terms of size P z ~ P * 7000 km, and w obeys (from the two equations above and z_d' = A z_d + B2 a_d)::

    -w' = (A - S P)^T w + P B2 a_d,           w(t_f) = S_f (z_df - z_d(t_f)),

where a_d = [r_ddot_d, theta_ddot_d] is the reference's own acceleration. ``g`` itself is still
available (:meth:`FeedbackLinearizationLQ.adjoint`). The thrust is Eq. (28),
``u = B(X)^-1 (nu - f(X))``, saturated to the scenario's bound.

Units: the weights are read in the paper's units, km, rad, km/s, rad/s for z and km/s^2, rad/s^2
for nu, with time in s (the only reading under which the printed Q, S_f and R give orbital-rate
bandwidths; see :data:`Q_DIAG_PAPER`).

Design choices (each argued in the docstrings below):

* z_df is the scenario's target state (the final circular orbit), as Eq. (44) and the paper's
  "enters the Lambert orbit and then leaves it and merges with the final orbit" say, not the
  Lambert orbit's end velocity;
* the r-weight 9 x 10^11 of the printed Q is read as 9 x 10^-11 (:data:`Q_DIAG_PAPER`);
* epsilon(t) of Fig. 3, printed only as a picture, is :class:`PlateauEpsilon`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from baselines.base import ReferenceController, saturate
from orbit_env import Scenario

#: Q of Eq. (44) as printed (Sec. VI), weights on [r, theta, r_dot, theta_dot] errors in
#: km^-2, rad^-2, (km/s)^-2, (rad/s)^-2 per second of cost rate (R = 1 sets the scale).
Q_DIAG_PRINTED = (9.0e11, 7.4e-16, 3.53e-6, 8.0e-5)
#: The Q this controller uses: the printed one with the r-weight 9e11 read as 9e-11.
#:
#: Evidence that the exponent's sign is a misprint: each channel of Eq. (44) is a double
#: integrator with closed-loop natural frequency (q_pos / R)^(1/4) and damping ratio
#: sqrt((1 + q_vel / (2 sqrt(q_pos R))) / 2). With 9e-11 the r channel has 3.1e-3 rad/s and
#: damping 0.77, the same scale as the theta_dot channel (sqrt(8e-5) = 8.9e-3 rad/s) and as the
#: orbital rate (1.1e-3 rad/s); the printed r_dot weight 3.53e-6 then matters. With 9e11 the r
#: channel would have 974 rad/s (a 1 ms time constant, three orders above anything in the
#: problem, unrealisable with the 1 s zero-order hold), the r_dot weight would be irrelevant
#: (3.53e-6 against 2 sqrt(9e11) = 1.9e6), and S_f's r-weight 1e-5 would be swamped by a factor
#: 1e17. The numbers each reading gives are in the module's report (tests/test_fbl_lq.py).
Q_DIAG_PAPER = (9.0e-11, 7.4e-16, 3.53e-6, 8.0e-5)
#: S_f of Eq. (44) as printed, on [r, theta, r_dot, theta_dot] final errors (km^-2, rad^-2,
#: (km/s)^-2, (rad/s)^-2).
S_F_DIAG_PAPER = (1.0e-5, 3.0e-7, 0.7, 0.7)
#: R of Eq. (44) as printed, on nu = [r_ddot, theta_ddot] ((km/s^2)^-2, (rad/s^2)^-2).
R_DIAG_PAPER = (1.0, 1.0)


@dataclass(frozen=True)
class PlateauEpsilon:
    """epsilon(t) of Fig. 3: ``floor`` near both ends, 1 in the middle, smooth ramps between.

    Fig. 3 is only a picture; the paper says epsilon(t) was chosen "to obtain a control law with
    a thrust-coast-thrust shape and to avoid extremely steep peaks in commanded accelerations at
    both ends of the trajectory". Q weights the tracking error, so a large epsilon in the middle
    holds the craft on the Lambert coast arc, and a small one at the ends lets the craft leave the
    initial orbit and merge with the final one gently, instead of jumping onto the arc.

    With s = t / t_f and the C^1 ramp h(x) = 3x^2 - 2x^3 (0 at x <= 0, 1 at x >= 1)::

        epsilon = floor + (1 - floor) * h((s - start) / (full - start))
                                       * h((1 - start - s) / (full - start)),

    symmetric about t_f / 2: epsilon = floor for s <= start, rises to 1 at s = full, stays 1 to
    s = 1 - full, falls back to floor at s = 1 - start.

    The default parameters were chosen so that the delta-V on the paper's Example 1 is near the
    printed 0.430523 km/s, because Fig. 3 is not numeric; the tests report how sensitive the
    delta-V is to them.

    Attributes:
        start: fraction of t_f where the rise begins (and 1 - start, where the fall ends).
        full: fraction of t_f where epsilon reaches 1 (and 1 - full, where it starts to fall).
        floor: epsilon at both ends, >= 0 (dimensionless).
    """

    start: float = 0.0
    full: float = 0.25
    floor: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.start < self.full <= 0.5):
            raise ValueError(f"need 0 <= start < full <= 0.5, got start={self.start}, full={self.full}")
        if not (0.0 <= self.floor <= 1.0):
            raise ValueError(f"floor must lie in [0, 1], got {self.floor}")

    def __call__(self, t: float, t_f: float) -> float:
        """epsilon at time ``t`` (s) of a transfer of ``t_f`` s (dimensionless)."""
        s = t / t_f
        width = self.full - self.start
        rise = _smoothstep((s - self.start) / width)
        fall = _smoothstep((1.0 - self.start - s) / width)
        return self.floor + (1.0 - self.floor) * rise * fall

    @property
    def knots(self) -> tuple[float, ...]:
        """Fractions of t_f where epsilon's second derivative jumps (integration breakpoints)."""
        return tuple(sorted({self.start, self.full, 1.0 - self.full, 1.0 - self.start} - {0.0, 1.0}))


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class ConstantEpsilon:
    """epsilon(t) = value at all times (dimensionless): the time-invariant Q of a plain tracker."""

    knots: tuple[float, ...] = ()

    def __init__(self, value: float = 1.0) -> None:
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"epsilon must be finite and >= 0, got {value!r}")
        self.value = float(value)

    def __call__(self, t: float, t_f: float) -> float:
        """epsilon at time ``t`` (s): the constant."""
        return self.value

    def __repr__(self) -> str:
        return f"ConstantEpsilon({self.value!r})"


#: The epsilon(t) used when none is given.
DEFAULT_EPSILON = PlateauEpsilon()

#: Brunovsky form of Eq. (30).
A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
B2 = np.vstack([np.zeros((2, 2)), np.eye(2)])


@dataclass(frozen=True)
class TrackingSolution:
    """P(t) and w(t) = g(t) - P(t) z_d(t) of the backward sweep, as dense interpolants.

    Attributes:
        t_f: final time, s.
        dense: SciPy ``OdeSolution`` of y = [upper triangle of P (10), w (4)] on [0, t_f].
        n_rhs: right-hand-side evaluations the integration took.
    """

    t_f: float
    dense: object
    n_rhs: int


class FeedbackLinearizationLQ(ReferenceController):
    """The paper's FBL controller: feedback linearization + time-varying LQ tracking, Eq. (44).

    Args:
        scenario: the scenario (or its id); its reference trajectory is z_d(t) on [0, t_f] and its
            target state is z_df.
        epsilon: the scalar epsilon(t) of Q(t) = epsilon(t) Q0, called as ``epsilon(t, t_f)``
            (t, t_f in s); default :data:`DEFAULT_EPSILON`.
        q_diag: Q0 on [r, theta, r_dot, theta_dot] (km^-2, rad^-2, (km/s)^-2, (rad/s)^-2).
        s_f_diag: S_f, same units. Components the scenario leaves free at t_f get weight 0.
        r_diag: R on nu = [r_ddot, theta_ddot] ((km/s^2)^-2, (rad/s^2)^-2).
        rtol: relative tolerance of the backward Riccati sweep.

    Attributes:
        solution: the nominal sweep (:class:`TrackingSolution`); :meth:`P`, :meth:`w`,
            :meth:`adjoint` and :meth:`nu` read it.
        saturated_steps, total_steps: how many of the thrust commands so far hit the bound.

    After t_f (a scenario with overrun) the command is zero thrust.
    """

    name = "fbl_lq"

    def __init__(
        self,
        scenario: Scenario | str,
        *,
        epsilon=None,
        q_diag=Q_DIAG_PAPER,
        s_f_diag=S_F_DIAG_PAPER,
        r_diag=R_DIAG_PAPER,
        rtol: float = 1e-9,
    ) -> None:
        super().__init__(scenario)
        self.epsilon = DEFAULT_EPSILON if epsilon is None else epsilon
        self.Q0 = _diagonal("q_diag", q_diag, 4, positive=False)
        s_f = _diagonal("s_f_diag", s_f_diag, 4, positive=False)
        # A free final component (Example 2's polar angle) carries no terminal weight.
        self.S_f = s_f * np.outer(self.scenario.enforced, self.scenario.enforced)
        self.R = _diagonal("r_diag", r_diag, 2, positive=True)
        self.R_inv = np.linalg.inv(self.R)
        self.S = B2 @ self.R_inv @ B2.T
        self.rtol = float(rtol)
        self.saturated_steps = 0
        self.total_steps = 0
        self.solution = self._sweep(self.scenario)

    # -- the backward sweep ----------------------------------------------------------------------
    def Q(self, t: float) -> np.ndarray:
        """Q(t) = epsilon(t) Q0 (km^-2, rad^-2, (km/s)^-2, (rad/s)^-2 on the diagonal)."""
        return self.epsilon(t, self.scenario.t_f) * self.Q0

    def riccati_rhs(self, t: float, P: np.ndarray) -> np.ndarray:
        """P'(t) from the Riccati equation, -P' = A^T P + P A - P S P + Q(t)."""
        return -(A.T @ P + P @ A - P @ self.S @ P + self.Q(t))

    def _sweep(self, scenario: Scenario) -> TrackingSolution:
        t_f = scenario.t_f
        desired = _LambertArc(scenario)
        z_df = desired.target_state()
        upper = np.triu_indices(4)

        def rhs(t, y):
            P = np.zeros((4, 4))
            P[upper] = y[:10]
            P = P + np.triu(P, 1).T
            w = y[10:]
            _, a_d = desired(t)
            dP = self.riccati_rhs(t, P)
            dw = -((A - self.S @ P).T @ w + P @ B2 @ a_d)
            return np.concatenate([dP[upper], dw])

        z_d_f, _ = desired(t_f)
        y_f = np.concatenate([self.S_f[upper], self.S_f @ (z_df - z_d_f)])
        # Absolute tolerances per entry: the entries of P span 1e-10 to 1 in these units.
        scale = np.abs(np.concatenate([self.S_f[upper], np.zeros(4)]))
        p_scale = np.abs(_are_scale(self.Q0, self.R)[upper])
        scale[:10] = np.maximum(scale[:10], p_scale)
        scale[10:] = np.maximum(np.abs(y_f[10:]), 1e-3 * np.max(scale[:10]) * np.array([1e2, 1e-2, 1.0, 1e-5]))
        atol = 1e-3 * self.rtol * np.maximum(scale, 1e-30)
        sol = solve_ivp(rhs, (t_f, 0.0), y_f, method="Radau", dense_output=True, rtol=self.rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"{self.name}: backward Riccati sweep failed: {sol.message}")
        return TrackingSolution(t_f=t_f, dense=sol.sol, n_rhs=int(sol.nfev))

    # -- reading the sweep -----------------------------------------------------------------------
    def P(self, t: float, solution: TrackingSolution | None = None) -> np.ndarray:
        """Riccati solution P(t), 4x4 symmetric (units of Q times s)."""
        y = (solution or self.solution).dense(float(t))
        P = np.zeros((4, 4))
        P[np.triu_indices(4)] = y[:10]
        return P + np.triu(P, 1).T

    def w(self, t: float, solution: TrackingSolution | None = None) -> np.ndarray:
        """w(t) = g(t) - P(t) z_d(t), the feed-forward adjoint relative to the reference."""
        return (solution or self.solution).dense(float(t))[10:]

    def adjoint(self, t: float) -> np.ndarray:
        """The textbook adjoint g(t) of the nominal sweep (g(t_f) = S_f z_df): w + P z_d."""
        z_d, _ = _LambertArc(self.scenario)(t)
        return self.w(t) + self.P(t) @ z_d

    def gain(self, t: float) -> np.ndarray:
        """Feedback gain K(t) = R^-1 B2^T P(t), 2x4: nu = -K (z - z_d) + R^-1 B2^T w."""
        return self.R_inv @ B2.T @ self.P(t)

    def nu(self, z: np.ndarray, t: float, scenario: Scenario | None = None,
           solution: TrackingSolution | None = None) -> np.ndarray:
        """Linear-system input nu = -R^-1 B2^T (P z - g) at state z (polar, km, rad, km/s, rad/s)
        and time t (s): [r_ddot, theta_ddot] in km/s^2, rad/s^2."""
        z_d, _ = _LambertArc(scenario or self.scenario)(t)
        P = self.P(t, solution)
        return -self.R_inv @ B2.T @ (P @ (np.asarray(z, dtype=float) - z_d) - self.w(t, solution))

    # -- controller hooks ------------------------------------------------------------------------
    def _start_episode(self, state, target, t):
        scenario = super()._start_episode(state, target, t)
        # P(t) depends only on Q, R, S_f and t_f; w and z_d depend on the reference, so another
        # start means another sweep.
        solution = self.solution if scenario is self.scenario else self._sweep(scenario)
        return scenario, solution

    def _thrust(self, state, t, memory):
        scenario, solution = memory
        if t >= scenario.t_f:
            return np.zeros(2)
        nu = self.nu(state, t, scenario, solution)
        r, _, r_dot, theta_dot = state
        f = np.array([r * theta_dot * theta_dot - scenario.mu / (r * r), -2.0 * r_dot * theta_dot / r])
        # Eq. (28): u = B(X)^-1 (nu - f(X)), with B(X) = diag(1, 1/r).
        thrust = np.array([nu[0] - f[0], r * (nu[1] - f[1])])
        self.total_steps += 1
        if math.hypot(thrust[0], thrust[1]) > scenario.thrust_limit:
            self.saturated_steps += 1
        return saturate(thrust, scenario.thrust_limit)


class _LambertArc:
    """z_d(t) and a_d(t) on [0, t_f], the reference's arc up to and including t_f (left limit)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.reference = scenario.reference_trajectory
        # The reference switches to the final orbit at t_f itself; the tracked arc ends there.
        self._t_last = float(np.nextafter(scenario.t_f, 0.0))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        z_d, a_d = self.reference(min(float(t), self._t_last))
        return z_d, a_d

    def target_state(self) -> np.ndarray:
        """z_df: the scenario's target state, theta on the branch nearest the arc's end (rad)."""
        z_df = np.array(self.scenario.target_state, dtype=float)
        theta_end = self(self.scenario.t_f)[0][1]
        z_df[1] += 2.0 * math.pi * round((theta_end - z_df[1]) / (2.0 * math.pi))
        return z_df


def _are_scale(Q0: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Magnitude of the steady Riccati solution per channel (double integrators), for tolerances."""
    P = np.zeros((4, 4))
    for pos, vel, rho in ((0, 2, R[0, 0]), (1, 3, R[1, 1])):
        q1, q2 = Q0[pos, pos], Q0[vel, vel]
        p12 = math.sqrt(q1 * rho)
        p22 = math.sqrt(rho * (2.0 * p12 + q2))
        P[pos, pos] = p12 * p22 / rho
        P[pos, vel] = P[vel, pos] = p12
        P[vel, vel] = p22
    return P


def _diagonal(name: str, values, size: int, *, positive: bool) -> np.ndarray:
    d = np.asarray(values, dtype=float).reshape(-1)
    if d.shape != (size,) or not np.all(np.isfinite(d)):
        raise ValueError(f"{name} must be {size} finite numbers, got {values!r}")
    if positive and not np.all(d > 0.0):
        raise ValueError(f"{name} must be > 0, got {values!r}")
    if not positive and not np.all(d >= 0.0):
        raise ValueError(f"{name} must be >= 0, got {values!r}")
    return np.diag(d)
