"""An independent minimum-fuel solution of a thrust-bounded planar transfer (for the tests only).

Purpose: check ``baselines.fuel_optimal`` (direct multiple shooting of the environment's 1 s ZOH
grid and RK4 with CasADi/IPOPT) against a solution that shares none of its machinery. This module
never imports ``baselines``, CasADi or the environment's integrator (``orbit_env.dynamics`` is
loaded by the package ``__init__`` but never called here). It uses only SciPy (``solve_ivp``,
``scipy.optimize.minimize``) on the continuous-time equations of Lee & Cochran's Eq. (43):

    r'' = r theta'^2 - mu / r^2 + u_r,      theta'' = (u_theta - 2 r' theta') / r,

and takes from ``orbit_env`` only the scenario's data (states, t_f, thrust bound, enforced
components, tolerances), its impulsive reference (burn times and impulses: the starting guess
only) and its ``terminal_error`` (a distance, no dynamics).

Method: parametric N-burn shooting.
    * The thrust history is N burns at full thrust u_max (bang-off-bang: the structure the
      minimum-fuel necessary conditions give for a bounded thrust), burn i on [t_s_i, t_e_i].
    * The thrust direction in burn i is the angle phi from the local horizontal (u_r = u_max
      sin phi, u_theta = u_max cos phi), a Legendre series of degree ``degree`` (default 3) in the
      normalized burn time tau = 2 (t - t_s_i) / (t_e_i - t_s_i) - 1 in [-1, 1]. The optimal
      direction is the primer vector, which over burns short against the orbital period a
      low-order polynomial follows closely; the cost's error from the truncation is second order
      in the direction error, and ``degree`` lets a caller check convergence.
    * Decision variables: all t_s_i, t_e_i and the Legendre coefficients. Objective: delta-V =
      u_max * sum_i (t_e_i - t_s_i) (linear). Constraints: the scenario's ENFORCED final
      components equal the target's (``Scenario.enforced``: all four for circle-to-circle
      rendezvous such as paper-leo; paper-geo enforces r, r_dot, theta_dot and leaves theta
      free), and the segment durations 0 <= t_s_1 <= t_e_1 <= t_s_2 <= ... <= t_e_N <= t_f.
    * Each evaluation propagates the state and its exact first-order sensitivities to every
      parameter (variational equations) with ``solve_ivp`` (DOP853, rtol 1e-12). Every segment
      (coasts included) is integrated in its own normalized time sigma in [0, 1], dX/dsigma =
      D g(X, sigma) with D its duration, so the final state is a smooth function of the switching
      times and the Jacobian needs no finite differences. SLSQP then solves the NLP.
    * Polar angle unwrapping: the target's theta is moved onto the revolution on which the
      scenario's reference arc ends (theta_ref(t_f) + the nearest multiple of 2 pi), the same
      convention the environment's reference uses.
    * Starting guess: the scenario's impulsive reference (Lambert for circle-to-circle), one burn
      per impulse, centred on the impulse's time (shifted to stay inside [0, t_f]), along the
      impulse's direction in the local polar frame, duration |dv| / u_max. Optionally extra
      "trim" burns (``extra_burns``) of a small duration just before t_f; the apogee kick's
      optimum has such a trim burn.

Everything inside is nondimensional: length L = r(0) km, time T = sqrt(L^3 / mu) s (so mu = 1),
velocity L/T, acceleration L/T^2. The interface is in km, s, rad, km/s, km/s^2.

The result is the continuous-time optimum of the burn family (an upper bound of the
continuous-time minimum fuel, up to local optimality); the environment's floor is the optimum
of the 1 s ZOH / RK4 discretization of the same problem, which differs from it by O(dt^2).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import legendre
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

#: solve_ivp tolerances of the optimizer's propagations (nondimensional state, O(1) values).
RTOL = 1e-12
ATOL = 1e-13
#: SLSQP stopping tolerance on the (nondimensional, O(0.1..1)) objective.
FTOL = 1e-14
MAX_ITER = 300
#: A trim burn of the starting guess lasts this fraction of the largest impulse's burn.
TRIM_FRACTION = 0.02


@dataclass(frozen=True)
class IndependentSolution:
    """An N-burn minimum-fuel solution (units km, s, rad, km/s, km/s^2).

    Attributes:
        scenario: the transfer solved (an ``orbit_env.Scenario``).
        delta_v: u_max * total burn time, km/s.
        burns: (start, end) of each burn, s (a trim burn the optimizer did not need ends with
            zero duration).
        coefficients: Legendre coefficients of each burn's thrust angle from the local horizontal
            (u_r = u_max sin phi, u_theta = u_max cos phi), rad; shape (N, degree + 1).
        target: the polar target [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s) with theta
            unwrapped onto the reference arc's final revolution.
        final_state: polar state at t_f from the optimizer's own (polar) propagation.
        residual: final_state - target on the enforced components, 0 elsewhere (km, rad, km/s,
            rad/s).
        stats: optimizer status, message, iterations, evaluations, seconds.
    """

    scenario: object
    delta_v: float
    burns: tuple[tuple[float, float], ...]
    coefficients: np.ndarray
    target: np.ndarray
    final_state: np.ndarray
    residual: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def degree(self) -> int:
        """Degree of the direction law's Legendre series."""
        return self.coefficients.shape[1] - 1

    def thrust_angle(self, burn: int, t) -> np.ndarray:
        """Angle from the local horizontal (rad) of burn ``burn`` at time(s) ``t`` (s)."""
        start, end = self.burns[burn]
        tau = 2.0 * (np.asarray(t, dtype=float) - start) / (end - start) - 1.0
        return legendre.legval(tau, self.coefficients[burn])

    def thrust(self, t: float) -> np.ndarray:
        """Thrust [u_r, u_theta] (km/s^2) at time ``t`` (s): u_max along the law in a burn, else 0."""
        u_max = self.scenario.thrust_limit
        for i, (start, end) in enumerate(self.burns):
            if start <= t <= end and end > start:
                phi = float(self.thrust_angle(i, t))
                return np.array([u_max * math.sin(phi), u_max * math.cos(phi)])
        return np.zeros(2)


# -- the nondimensional problem ------------------------------------------------------------------
class _Problem:
    """The N-burn parametric NLP of one scenario, nondimensional (mu = 1, L = r(0)).

    Parameters p = [t_s_1, t_e_1, ..., t_s_N, t_e_N, c_1 (degree+1), ..., c_N (degree+1)].
    Segments, in order: coast 0 (0 -> t_s_1), burn 1, coast 1, ..., burn N, coast N (t_e_N -> t_f).
    """

    def __init__(self, scenario, n_burns: int, degree: int) -> None:
        self.scenario = scenario
        self.length = float(scenario.initial_state[0])
        self.time_unit = math.sqrt(self.length**3 / scenario.mu)
        self.state_unit = np.array([self.length, 1.0, self.length / self.time_unit, 1.0 / self.time_unit])
        self.accel = scenario.thrust_limit / (self.length / self.time_unit**2)
        self.t_f = scenario.t_f / self.time_unit
        self.n_burns = n_burns
        self.degree = degree
        self.n_params = 2 * n_burns + n_burns * (degree + 1)
        self.x0 = np.asarray(scenario.initial_state, dtype=float) / self.state_unit
        self.target = unwrapped_target(scenario) / self.state_unit
        self.enforced = np.array(scenario.enforced, dtype=bool)
        # Segment duration D_j = dD[j] . p + D0[j] (linear in the switching times).
        n_seg = 2 * n_burns + 1
        self.dD = np.zeros((n_seg, self.n_params))
        self.D0 = np.zeros(n_seg)
        for j in range(n_seg):
            # Segment j spans from boundary j - 1 to boundary j, boundaries being
            # [0, t_s_1, t_e_1, ..., t_e_N, t_f] (indices -1 and 2N are the fixed ends).
            if j < 2 * n_burns:
                self.dD[j, j] += 1.0
            else:
                self.D0[j] += self.t_f
            if j >= 1:
                self.dD[j, j - 1] -= 1.0
        self._cache_key = None
        self._cache = None
        self.evaluations = 0

    def coefficient_slice(self, burn: int) -> slice:
        start = 2 * self.n_burns + burn * (self.degree + 1)
        return slice(start, start + self.degree + 1)

    def _rhs(self, sigma, y, duration, dD, burn_slice, coeffs):
        """d/dsigma of [X, dX/dp] on one segment of duration ``duration`` (nondimensional).

        X = [r, theta, r_dot, theta_dot]; dX/dsigma = D g(X, phi(sigma)) with g Eq. (43) (mu = 1)
        and D = dD . p + const, so d(dX/dp)/dsigma = D (dg/dX) (dX/dp) + g dD^T
        + D (dg/dphi) (dphi/dc) on a burn (dphi/dc_k = P_k(tau), tau = 2 sigma - 1).
        """
        r, r_dot, theta_dot = y[0], y[2], y[3]
        S = y[4:].reshape(4, self.n_params)
        if coeffs is None:
            u_r = u_t = 0.0
        else:
            basis = _legendre_basis(2.0 * sigma - 1.0, self.degree)
            phi = float(basis @ coeffs)
            u_r, u_t = self.accel * math.sin(phi), self.accel * math.cos(phi)
        coriolis = u_t - 2.0 * r_dot * theta_dot
        g = np.array([r_dot, theta_dot, r * theta_dot * theta_dot - 1.0 / (r * r) + u_r, coriolis / r])
        # (dg/dX) S with dg/dX's six non-zero entries.
        dS = np.empty_like(S)
        dS[0] = S[2]
        dS[1] = S[3]
        dS[2] = (theta_dot * theta_dot + 2.0 / r**3) * S[0] + 2.0 * r * theta_dot * S[3]
        dS[3] = (-coriolis / (r * r)) * S[0] - (2.0 * theta_dot / r) * S[2] - (2.0 * r_dot / r) * S[3]
        dS *= duration
        dS += np.outer(g, dD)
        if coeffs is not None:
            dS[2, burn_slice] += (duration * u_t) * basis
            dS[3, burn_slice] -= (duration * u_r / r) * basis
        out = np.empty_like(y)
        out[:4] = duration * g
        out[4:] = dS.ravel()
        return out

    def propagate(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Final state (4,) and its Jacobian dX_f/dp (4, n_params), nondimensional."""
        p = np.asarray(p, dtype=float)
        if self._cache_key is not None and np.array_equal(p, self._cache_key):
            return self._cache
        self.evaluations += 1
        y = np.concatenate([self.x0, np.zeros(4 * self.n_params)])
        durations = self.dD @ p + self.D0
        for j, duration in enumerate(durations):
            if j % 2 == 1:
                burn = j // 2
                sl = self.coefficient_slice(burn)
                coeffs = p[sl]
            else:
                sl, coeffs = None, None
            sol = solve_ivp(
                self._rhs, (0.0, 1.0), y, method="DOP853", rtol=RTOL, atol=ATOL,
                args=(float(duration), self.dD[j], sl, coeffs),
            )
            if not sol.success:
                raise RuntimeError(f"independent_min_fuel: propagation failed: {sol.message}")
            y = sol.y[:, -1]
        result = (y[:4].copy(), y[4:].reshape(4, self.n_params).copy())
        self._cache_key, self._cache = p.copy(), result
        return result

    # SLSQP callbacks
    def cost(self, p):
        return float(np.sum(p[1:2 * self.n_burns:2] - p[0:2 * self.n_burns:2]))

    def cost_grad(self, p):
        g = np.zeros(self.n_params)
        g[1:2 * self.n_burns:2] = 1.0
        g[0:2 * self.n_burns:2] = -1.0
        return g

    def defects(self, p):
        x, _ = self.propagate(p)
        return (x - self.target)[self.enforced]

    def defects_jac(self, p):
        _, S = self.propagate(p)
        return S[self.enforced]


def _legendre_basis(tau: float, degree: int) -> np.ndarray:
    """[P_0(tau), ..., P_degree(tau)] by Bonnet's recurrence."""
    out = np.empty(degree + 1)
    out[0] = 1.0
    if degree >= 1:
        out[1] = tau
    for k in range(1, degree):
        out[k + 1] = ((2 * k + 1) * tau * out[k] - k * out[k - 1]) / (k + 1)
    return out


def unwrapped_target(scenario) -> np.ndarray:
    """The polar target (km, rad, km/s, rad/s), theta moved onto the reference arc's last revolution.

    theta_target + 2 pi k with k the integer nearest (theta_ref(t_f) - theta_target) / (2 pi),
    theta_ref being the scenario's impulsive reference (Kepler arcs; no thrust dynamics).
    """
    target = np.array(scenario.target_state, dtype=float)
    theta_end = float(scenario.reference_trajectory.state(scenario.t_f)[1])
    target[1] += 2.0 * math.pi * round((theta_end - target[1]) / (2.0 * math.pi))
    return target


def _impulsive_guess(problem: _Problem, extra_burns: int) -> np.ndarray:
    """Starting parameters from the scenario's impulsive reference (see the module docstring)."""
    s = problem.scenario
    ref = s.reference_trajectory
    u_max = s.thrust_limit
    burns = []  # (start s, end s, angle rad)
    for t_imp, dv in zip(ref.burn_times, np.asarray(ref.burn_delta_v, dtype=float)):
        theta = float(ref.state(t_imp)[1])
        radial = np.array([math.cos(theta), math.sin(theta)])
        horizontal = np.array([-math.sin(theta), math.cos(theta)])
        duration = float(np.linalg.norm(dv)) / u_max
        start = min(max(t_imp - 0.5 * duration, 0.0), s.t_f - duration)
        burns.append((start, start + duration, math.atan2(dv @ radial, dv @ horizontal)))
    longest = max(b[1] - b[0] for b in burns)
    for k in range(extra_burns):
        # A short trim burn just before t_f (the apogee kick's optimum ends with one), along the
        # local horizontal in the sense of the largest impulse's tangential component.
        d = TRIM_FRACTION * longest
        end = s.t_f - k * 2.0 * d
        angle = 0.0 if math.cos(burns[0][2]) >= 0.0 else math.pi
        burns.append((end - d, end, angle))
    burns.sort()
    times, coeffs = [], []
    for start, end, angle in burns:
        times += [start / problem.time_unit, end / problem.time_unit]
        c = np.zeros(problem.degree + 1)
        c[0] = angle
        coeffs.append(c)
    return np.concatenate([times, *coeffs])


def solve_independent(scenario, *, n_burns: int | None = None, degree: int = 3,
                      extra_burns: int = 0, start: np.ndarray | None = None) -> IndependentSolution:
    """Minimum-fuel N-burn solution of ``scenario`` (see the module docstring).

    Args:
        scenario: an ``orbit_env.Scenario`` (km, s, rad; thrust bound km/s^2).
        n_burns: number of burns; default one per impulse of the reference plus ``extra_burns``.
        degree: degree of each burn's direction law (Legendre series in normalized burn time).
        extra_burns: trim burns added to the impulsive guess just before t_f.
        start: starting parameters (overrides the impulsive guess), nondimensional, laid out as
            ``IndependentSolution.stats["parameters"]`` (a warm start from an earlier solution).

    Returns:
        The solution. Raises RuntimeError when SLSQP does not report success.
    """
    impulses = len(scenario.reference_trajectory.burn_times)
    if n_burns is None:
        n_burns = impulses + extra_burns
    problem = _Problem(scenario, n_burns, degree)
    p0 = _impulsive_guess(problem, n_burns - impulses) if start is None else np.asarray(start, float)
    started = time.perf_counter()
    result = minimize(
        problem.cost, p0, jac=problem.cost_grad, method="SLSQP",
        constraints=[
            {"type": "eq", "fun": problem.defects, "jac": problem.defects_jac},
            {"type": "ineq", "fun": lambda p: problem.dD @ p + problem.D0, "jac": lambda p: problem.dD},
        ],
        bounds=[(0.0, problem.t_f)] * (2 * n_burns) + [(None, None)] * (problem.n_params - 2 * n_burns),
        options={"ftol": FTOL, "maxiter": MAX_ITER},
    )
    seconds = time.perf_counter() - started
    if not result.success:
        raise RuntimeError(f"independent_min_fuel: SLSQP failed on {scenario.name}: {result.message}")
    p = result.x
    x_f, _ = problem.propagate(p)
    T = problem.time_unit
    burns = tuple((float(p[2 * i] * T), float(p[2 * i + 1] * T)) for i in range(n_burns))
    coeffs = np.array([p[problem.coefficient_slice(i)] for i in range(n_burns)])
    final_state = x_f * problem.state_unit
    target = problem.target * problem.state_unit
    residual = np.where(problem.enforced, final_state - target, 0.0)
    return IndependentSolution(
        scenario=scenario,
        delta_v=scenario.thrust_limit * sum(e - s for s, e in burns),
        burns=burns,
        coefficients=coeffs,
        target=target,
        final_state=final_state,
        residual=residual,
        stats={
            "status": int(result.status), "message": str(result.message), "iterations": int(result.nit),
            "evaluations": problem.evaluations, "seconds": seconds, "parameters": p.copy(),
        },
    )


# -- independent flight check --------------------------------------------------------------------
def fly_cartesian(solution: IndependentSolution, *, rtol: float = 1e-12) -> np.ndarray:
    """Fly ``solution``'s thrust history in Cartesian coordinates; polar state at t_f (km, rad, ...).

    A second, separate propagation (dimensional Cartesian equations x'' = -mu x / |x|^3 + u with u
    rotated from the local polar frame; DOP853, burn by burn and coast by coast so the thrust is
    smooth inside each call), for checking the optimizer's polar propagation. theta is unwrapped
    onto the target's revolution.
    """
    s = solution.scenario
    mu = s.mu
    u_max = s.thrust_limit
    r0, th0, rd0, thd0 = (float(v) for v in s.initial_state)
    c, sn = math.cos(th0), math.sin(th0)
    y = np.array([r0 * c, r0 * sn, rd0 * c - r0 * thd0 * sn, rd0 * sn + r0 * thd0 * c])
    scale = np.array([r0, r0, r0 * abs(thd0), r0 * abs(thd0)])

    def rhs(t, y, burn):
        x, v = y[:2], y[2:]
        rr = math.hypot(x[0], x[1])
        a = -mu * x / rr**3
        if burn is not None:
            phi = float(solution.thrust_angle(burn, t))
            radial = x / rr
            horizontal = np.array([-radial[1], radial[0]])
            a = a + u_max * (math.sin(phi) * radial + math.cos(phi) * horizontal)
        return np.concatenate([v, a])

    edges = [(0.0, None)]
    for i, (start, end) in enumerate(solution.burns):
        edges += [(start, i), (end, None)]
    edges.append((s.t_f, None))
    for (t_a, burn), (t_b, _) in zip(edges[:-1], edges[1:]):
        if t_b <= t_a:
            continue
        sol = solve_ivp(rhs, (t_a, t_b), y, method="DOP853", rtol=rtol, atol=1e-3 * rtol * scale, args=(burn,))
        if not sol.success:
            raise RuntimeError(f"fly_cartesian: {sol.message}")
        y = sol.y[:, -1]
    x, v = y[:2], y[2:]
    r = math.hypot(x[0], x[1])
    theta = math.atan2(x[1], x[0])
    theta += 2.0 * math.pi * round((solution.target[1] - theta) / (2.0 * math.pi))
    return np.array([r, theta, (x @ v) / r, (x[0] * v[1] - x[1] * v[0]) / r**2])


def fly_zoh(scenario, times, controls, *, rtol: float = 1e-12) -> np.ndarray:
    """Fly a zero-order-hold thrust history through the continuous equations; polar state at times[-1].

    Args:
        scenario: the transfer (its initial state and mu).
        times: step boundaries, s; shape (n + 1,).
        controls: thrust [u_r, u_theta] held in the local polar frame over each step, km/s^2;
            shape (n, 2) (the frame turns with the spacecraft, as in the environment).
        rtol: solve_ivp's relative tolerance.

    Returns:
        [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s), theta continuous from the start.

    The same Cartesian equations as :func:`fly_cartesian`; consecutive coasting steps are merged
    into one solve_ivp call, each thrusting step gets its own (the thrust jumps between steps).
    """
    mu = scenario.mu
    r0, th0, rd0, thd0 = (float(v) for v in scenario.initial_state)
    c, sn = math.cos(th0), math.sin(th0)
    y = np.array([r0 * c, r0 * sn, rd0 * c - r0 * thd0 * sn, rd0 * sn + r0 * thd0 * c])
    scale = np.array([r0, r0, r0 * abs(thd0), r0 * abs(thd0)])
    times = np.asarray(times, dtype=float)
    controls = np.asarray(controls, dtype=float)

    def rhs(t, y, u_r, u_t):
        x, v = y[:2], y[2:]
        rr = math.hypot(x[0], x[1])
        radial = x / rr
        horizontal = np.array([-radial[1], radial[0]])
        return np.concatenate([v, -mu * x / rr**3 + u_r * radial + u_t * horizontal])

    # Angle swept, for unwrapping theta at the end (the motion turns less than pi per step).
    swept = 0.0
    k, n = 0, controls.shape[0]
    while k < n:
        j = k
        coasting = not np.any(controls[k])
        while coasting and j + 1 < n and not np.any(controls[j + 1]):
            j += 1
        u_r, u_t = (0.0, 0.0) if coasting else (float(controls[k, 0]), float(controls[k, 1]))
        t_a, t_b = float(times[k]), float(times[j + 1])
        sol = solve_ivp(rhs, (t_a, t_b), y, method="DOP853", rtol=rtol, atol=1e-3 * rtol * scale,
                        args=(u_r, u_t), dense_output=False, max_step=max(1.0, 0.01 * (t_b - t_a)))
        if not sol.success:
            raise RuntimeError(f"fly_zoh: {sol.message}")
        # Unwrap theta along the accepted steps of this call.
        angles = np.unwrap(np.arctan2(sol.y[1], sol.y[0]))
        swept += angles[-1] - angles[0]
        y = sol.y[:, -1]
        k = j + 1
    x, v = y[:2], y[2:]
    r = math.hypot(x[0], x[1])
    return np.array([r, th0 + swept, (x @ v) / r, (x[0] * v[1] - x[1] * v[0]) / r**2])


# -- the public entry point ----------------------------------------------------------------------
def independent_floor(scenario, *, degree: int = 3, extra_burns: tuple[int, ...] = (0, 1)) -> tuple[float, dict]:
    """Independent minimum-fuel delta-V of ``scenario`` (km/s) and details.

    Solves the N-burn problem for each number of trim burns in ``extra_burns`` (0: one burn per
    impulse of the reference; 1: plus a trim burn before t_f) and returns the cheapest converged
    solution that meets the scenario's tolerances when flown by :func:`fly_cartesian`.

    Returns:
        (delta_v km/s, details) with details = {"solution": IndependentSolution,
        "flown_error": the scenario's TerminalError of the Cartesian flight, "candidates":
        {extra_burns: delta_v or the error message}}.

    Raises:
        RuntimeError: when no candidate converges to a solution that meets the tolerances.
    """
    best = None
    candidates = {}
    for extra in extra_burns:
        try:
            sol = solve_independent(scenario, degree=degree, extra_burns=extra)
        except RuntimeError as exc:
            candidates[extra] = str(exc)
            continue
        flown = scenario.terminal_error(fly_cartesian(sol))
        candidates[extra] = sol.delta_v
        if flown.success and (best is None or sol.delta_v < best[0].delta_v):
            best = (sol, flown)
    if best is None:
        raise RuntimeError(f"independent_floor: no converged solution for {scenario.name}: {candidates}")
    sol, flown = best
    return sol.delta_v, {"solution": sol, "flown_error": flown, "candidates": candidates}
