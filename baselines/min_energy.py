"""The paper's "nonlinear optimal control" comparison point (NL of Table 3): minimum energy.

Lee & Cochran (1997), Section VI: "a numerical solution to a nonlinear TPBVP, with no constraints
on thrust acceleration [...]. The performance index was chosen as an integral of the sum of the
squares of the thrust acceleration components." That is

    minimize  J = 1/2 int_0^t_f (u_r^2 + u_theta^2) dt

subject to Eqs. (1)-(2), X(0) and t_f fixed, and the scenario's enforced final components fixed at
t_f (all four for Example 1). Pontryagin's principle with the Hamiltonian

    H = 1/2 |u|^2 + lambda^T [r_dot, theta_dot, f(X) + B(X) u]

gives u* = -B(X)^T [lambda_3, lambda_4] = [-lambda_3, -lambda_4 / r] and the costate equations
lambda_dot = -dH/dX (see :func:`costate_derivative`); a free final component i has
lambda_i(t_f) = 0. The resulting 8-state two-point boundary-value problem is solved once with
``scipy.integrate.solve_bvp``, started from the scenario's Lambert reference with zero costates.

The BVP is solved in nondimensional units: length L = r(0), time T = 1/n0 = sqrt(L^3/mu) (so
mu = 1 and the transfer of Example 1 lasts about 3.15 time units), because in km and s the states
and costates span some fifteen orders of magnitude, which the collocation's relative tolerance and
finite-difference Jacobians handle badly.

:class:`MinimumEnergyController` plays the solution back open-loop, as a time-indexed policy: the
thrust of each control step is the mean of u*(t) over that step, which is what a zero-order hold
should apply to reproduce the continuous control's velocity change to second order. It does not
correct for any error: it is a comparison point, not a guidance law.

Units in the interface: km, s, rad, km/s, rad/s, km/s^2.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp

from baselines.base import ReferenceController, nearest_step_index
from orbit_env.units import CanonicalUnits
from orbit_env import Scenario
from orbit_env.dynamics import equations_of_motion

#: Gauss-Legendre points per control step for the per-step thrust averages. The dense BVP
#: solution is a C1 cubic spline in each state and costate, smooth on the scale of one step, so a
#: handful of points resolves the mean far below the effect of the averaging itself.
_GAUSS_POINTS = 5


class MinimumEnergyError(ValueError):
    """solve_bvp did not converge on the minimum-energy boundary-value problem."""


# -- the optimality system (any consistent units; the solver uses mu = 1) -----------------------
def optimal_thrust(state, costate) -> np.ndarray:
    """u* = -B(X)^T [lambda_3, lambda_4] = [-lambda_3, -lambda_4 / r], shape (2, ...).

    ``state`` [r, theta, r_dot, theta_dot] and ``costate`` [lambda_1..lambda_4] have shape (4, ...);
    the thrust is in the units of r_ddot (lambda_3 carries them, lambda_4 those times a length).
    """
    r = state[0]
    return np.array([-costate[2], -costate[3] / r])


def hamiltonian(state, costate, thrust, mu: float) -> np.ndarray:
    """H = 1/2 |u|^2 + lambda^T X_dot(X, u) for arrays of shape (4, ...), (4, ...), (2, ...)."""
    u_r, u_theta = thrust
    rates = equations_of_motion(*state, u_r, u_theta, mu)
    return 0.5 * (u_r * u_r + u_theta * u_theta) + sum(lam * rate for lam, rate in zip(costate, rates))


def costate_derivative(state, costate, mu: float) -> np.ndarray:
    """lambda_dot = -dH/dX along u = u*(X, lambda), shape (4, ...).

    Written with u* substituted: by dH/du = 0 the partial derivatives of H at fixed u and of
    H(X, lambda, u*(X, lambda)) coincide, and the substituted form has no thrust argument.
    """
    r, _, r_dot, theta_dot = state
    lam_r, lam_theta, lam_r_dot, lam_theta_dot = costate
    u_theta = -lam_theta_dot / r
    return np.array([
        # -dH/dr: gravity-gradient and centrifugal terms, plus the 1/r of the theta equation.
        -lam_r_dot * (theta_dot * theta_dot + 2.0 * mu / r**3)
        + lam_theta_dot * (u_theta - 2.0 * r_dot * theta_dot) / (r * r),
        # theta is cyclic: its costate is constant.
        np.zeros_like(lam_theta),
        -lam_r + 2.0 * lam_theta_dot * theta_dot / r,
        -lam_theta - 2.0 * lam_r_dot * r * theta_dot + 2.0 * lam_theta_dot * r_dot / r,
    ])


def state_costate_derivative(y, mu: float) -> np.ndarray:
    """d/dt [X, lambda] of the optimality system for y of shape (8, ...), under u* (Eqs. 1-2)."""
    state, costate = y[:4], y[4:]
    u_r, u_theta = optimal_thrust(state, costate)
    # Eqs. (1)-(2) from their one home, element-wise over the mesh (r_dot, theta_dot broadcast).
    state_rate = np.broadcast_arrays(*equations_of_motion(*state, u_r, u_theta, mu))
    return np.concatenate([np.array(state_rate), costate_derivative(state, costate, mu)])


# -- the solution ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MinimumEnergySolution:
    """The solved minimum-energy transfer (units km, s, rad, km/s, rad/s, km/s^2).

    Attributes:
        scenario: the transfer solved.
        final_state: X(t_f) of the solution (theta unwrapped like the reference's end angle;
            free components where the optimum put them).
        cost: J = 1/2 int |u|^2 dt of the continuous solution, km^2/s^3.
        delta_v: int |u| dt of the continuous solution, km/s.
        peak_thrust: max |u(t)| over [0, t_f], km/s^2 (unbounded problem: compare with
            ``scenario.thrust_limit``).
        peak_thrust_time: when the peak occurs, s.
        max_residual: largest RMS relative collocation residual over the mesh intervals.
        n_nodes: mesh nodes of the final BVP solution.
        solve_seconds: wall-clock time of the solve, s.
        message: solve_bvp's message.
    """

    scenario: Scenario
    final_state: np.ndarray
    cost: float
    delta_v: float
    peak_thrust: float
    peak_thrust_time: float
    max_residual: float
    n_nodes: int
    solve_seconds: float
    message: str
    _bvp: object = field(repr=False)
    _units: CanonicalUnits = field(repr=False)

    def state(self, t) -> np.ndarray:
        """X(t) [r, theta, r_dot, theta_dot] of the solution at time(s) t (s); shape (..., 4)."""
        y = self._dense(t)
        return np.moveaxis(y[:4], 0, -1) * self._units.state

    def costate(self, t) -> np.ndarray:
        """lambda(t) = dJ/dX at time(s) t (s), J in km^2/s^3; shape (..., 4)."""
        y = self._dense(t)
        return np.moveaxis(y[4:], 0, -1) * self._units.costate

    def thrust(self, t) -> np.ndarray:
        """The optimal thrust u*(t) = [u_r, u_theta] at time(s) t (s), km/s^2; shape (..., 2)."""
        y = self._dense(t)
        return np.moveaxis(optimal_thrust(y[:4], y[4:]), 0, -1) * self._units.acceleration

    def mean_thrust(self, starts, ends) -> np.ndarray:
        """Mean of u*(t) over each interval [starts[k], ends[k]] (s), km/s^2; shape (n, 2).

        Gauss-Legendre quadrature on the dense solution.
        """
        starts, ends = np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)
        nodes, weights = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
        mid, half = 0.5 * (starts + ends), 0.5 * (ends - starts)
        t = mid[:, None] + half[:, None] * nodes[None, :]
        # The weights sum to 2: half of the weighted sum is the mean over the interval.
        return 0.5 * np.einsum("q,nqc->nc", weights, self.thrust(t))

    def _dense(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        tau = np.clip(t / self._units.time, 0.0, self._bvp.x[-1])
        return self._bvp.sol(tau.reshape(-1)).reshape((8,) + t.shape)


def solve_minimum_energy(
    scenario: Scenario, *, tol: float = 1e-8, max_nodes: int = 20000, initial_nodes: int = 101
) -> MinimumEnergySolution:
    """Solve the minimum-energy TPBVP of ``scenario`` with solve_bvp.

    Args:
        scenario: the transfer; its enforced final components are fixed at t_f, the others free.
        tol: solve_bvp's relative collocation tolerance (also its boundary-condition tolerance),
            on the nondimensional problem.
        max_nodes: solve_bvp's mesh limit.
        initial_nodes: uniform mesh of the initial guess (the Lambert reference, zero costates).

    Raises:
        MinimumEnergyError: when solve_bvp does not converge (with its message).
    """
    units = CanonicalUnits.for_scenario(scenario)
    x0 = np.asarray(scenario.initial_state) / units.state
    xf = scenario.unwrapped_target() / units.state
    enforced = np.asarray(scenario.enforced)

    def boundary_residual(y_start, y_end):
        # Free final components satisfy the transversality condition lambda_i(t_f) = 0.
        final = np.where(enforced, y_end[:4] - xf, y_end[4:])
        return np.concatenate([y_start[:4] - x0, final])

    def rhs(_tau, y):
        return state_costate_derivative(y, 1.0)

    tau_f = scenario.t_f / units.time
    tau = np.linspace(0.0, tau_f, initial_nodes)
    guess = np.zeros((8, initial_nodes))
    # The coast arc meets both end positions; its velocity jumps at the ends are what the
    # costates must learn. Zero costates mean zero thrust, consistent with a coast.
    guess[:4] = (scenario.reference_trajectory.state(tau * units.time) / units.state).T

    started = time.perf_counter()
    bvp = solve_bvp(rhs, boundary_residual, tau, guess, tol=tol, bc_tol=tol, max_nodes=max_nodes)
    elapsed = time.perf_counter() - started
    if not bvp.success:
        raise MinimumEnergyError(
            f"minimum-energy BVP for {scenario.name!r} did not converge (status {bvp.status}): "
            f"{bvp.message}"
        )

    # Quadratures of the continuous control, exact to the spline on each mesh interval.
    nodes, weights = np.polynomial.legendre.leggauss(8)
    mid, half = 0.5 * (bvp.x[1:] + bvp.x[:-1]), 0.5 * np.diff(bvp.x)
    tau_q = (mid[:, None] + half[:, None] * nodes[None, :]).reshape(-1)
    y_q = bvp.sol(tau_q)
    magnitude = np.hypot(*optimal_thrust(y_q[:4], y_q[4:])).reshape(mid.size, nodes.size)
    w = half[:, None] * weights[None, :]
    cost = 0.5 * float(np.sum(w * magnitude**2)) * units.acceleration**2 * units.time
    delta_v = float(np.sum(w * magnitude)) * units.acceleration * units.time

    fine = np.linspace(0.0, tau_f, 20 * bvp.x.size)
    y_fine = bvp.sol(fine)
    fine_magnitude = np.hypot(*optimal_thrust(y_fine[:4], y_fine[4:]))
    peak = int(np.argmax(fine_magnitude))
    final_state = bvp.y[:4, -1] * units.state
    return MinimumEnergySolution(
        scenario=scenario,
        final_state=final_state,
        cost=cost,
        delta_v=delta_v,
        peak_thrust=float(fine_magnitude[peak]) * units.acceleration,
        peak_thrust_time=float(fine[peak]) * units.time,
        max_residual=float(np.max(bvp.rms_residuals)),
        n_nodes=int(bvp.x.size),
        solve_seconds=elapsed,
        message=bvp.message,
        _bvp=bvp,
        _units=units,
    )


# -- the controller ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Playback:
    """Per-step thrusts of one solution on the environment's time grid."""

    solution: MinimumEnergySolution
    step_starts: np.ndarray  # s
    step_thrusts: np.ndarray  # km/s^2, shape (n, 2)


class MinimumEnergyController(ReferenceController):
    """The minimum-energy (NL) solution flown open-loop through the environment.

    Args:
        scenario: the scenario (or registered id).
        tol: solve_bvp tolerance (nondimensional, relative).
        max_nodes: solve_bvp mesh limit.

    The BVP is solved once at construction (:attr:`solution`). Each control step gets the mean
    of u*(t) over that step, precomputed on the scenario's time grid (steps of ``control_step``,
    the last shortened to end at t_f); after t_f, in any overrun, the thrust is zero (the target
    orbit has been reached). The plan depends on time only: an episode that starts at t = 0 from
    another initial state gets its own BVP (solved at its first observation, then cached), and a
    batch slot first seen mid-episode follows the plan of the scenario's own initial state.

    Raises:
        MinimumEnergyError: when the BVP does not converge.
    """

    name = "min_energy"

    def __init__(self, scenario: Scenario | str, *, tol: float = 1e-8, max_nodes: int = 20000) -> None:
        super().__init__(scenario)
        self.tol = float(tol)
        self.max_nodes = int(max_nodes)
        self._playbacks: dict[Scenario, _Playback] = {}
        self.playback = self._playback_for(self.scenario)

    @property
    def solution(self) -> MinimumEnergySolution:
        """The solution of the controller's own scenario."""
        return self.playback.solution

    @property
    def step_thrusts(self) -> np.ndarray:
        """Thrust held over each control step up to t_f, km/s^2; shape (n, 2)."""
        return self.playback.step_thrusts

    def _playback_for(self, scenario: Scenario) -> _Playback:
        if scenario not in self._playbacks:
            solution = solve_minimum_energy(scenario, tol=self.tol, max_nodes=self.max_nodes)
            grid = scenario.grid_to_final_time()
            starts, ends = grid[:-1], grid[1:]
            self._playbacks[scenario] = _Playback(solution, starts, solution.mean_thrust(starts, ends))
        return self._playbacks[scenario]

    def _start_episode(self, state: np.ndarray, target: np.ndarray, t: float) -> _Playback:
        # The plan is indexed by time alone: a slot first seen mid-episode follows the plan of
        # the scenario's own start. Only an episode that begins (t = 0) elsewhere gets its own.
        if t > 0.5 * self.scenario.control_step:
            return self.playback
        return self._playback_for(super()._start_episode(state, target, t))

    def _thrust(self, state: np.ndarray, t: float, memory: _Playback) -> np.ndarray:
        """The precomputed mean thrust of the step that starts at ``t`` (s), km/s^2; zero after t_f."""
        if t >= memory.solution.scenario.t_f:
            return np.zeros(2)
        step = nearest_step_index(memory.step_starts, t)
        return memory.step_thrusts[step]
