"""The thrust-bounded minimum-fuel transfer: the true floor of delta-V on the environment's grid.

Problem (Lee & Cochran's dynamics, Eqs. 1-2, with the thrust bound of their examples):

    minimize  delta-V = int_0^t_f |u| dt
    subject to  X_dot = [r_dot, theta_dot, f(X) + B(X) u],   |u| <= u_max,
                X(0) = X_0,  t_f fixed,  the scenario's enforced components of X(t_f) fixed
                (all four for Example 1; the polar angle free for the apogee kick).

Method: direct multiple shooting on the environment's own time grid (the steps of
``Scenario.step_end_times`` up to t_f), with one zero-order-hold thrust per control step and the
environment's exact RK4 step (same sub-step count, same formula) as the defect constraint
X_{k+1} = RK4(X_k, u_k, dt_k). The optimum of this NLP is therefore the minimum-fuel ZOH control
of the environment itself, feasible for it by construction, not an approximation to be
re-discretized. It is solved with CasADi's automatic derivatives (exact sparse Jacobians and
Hessians) and IPOPT, a maintained interior-point NLP solver, in named stages:

1. minimum energy, sum |a_k|^2 dt_k with the convex, smooth bound |a_k|^2 <= 1 (a = u / u_max),
   started from the scenario's reference arc and zero thrust. It has the same feasible set as the
   fuel problem, so this stage is also the feasibility test: when it is infeasible (t_f too short
   for the thrust bound), :class:`FuelOptimalInfeasibleError` says so, with the least terminal
   miss the bound can reach (a minimum-miss solve) as its evidence.
2. minimum fuel, first start: sum s_k dt_k with a_k = s_k (cos alpha_k, sin alpha_k),
   0 <= s_k <= 1, started from stage 1 (smooth, simple bounds, fast). At s = 0 the angle drops out,
   so steps can stall there pointing away from a primer longer than 1; the polish restarts them.
   When this start still fails (the polish does not settle, or the result fails the check), the
   second start: a smoothing continuation on sum w (sqrt(|a|^2 + delta^2) - delta), delta from 1 to
   1e-3, in Cartesian thrust (no false stationary points; its coasting thrust points along the
   primer), then the polish.
3. polish: throttles within 1e-3 of a bound are fixed on it (and the angles of coasting steps
   fixed), the rest re-solved; steps that violate the discrete primer conditions are freed along
   their primer and stay free; at the end throttles within 1e-5 of a bound are put on it (IPOPT's
   barrier leaves them a hair inside). An interior-point method approaches the bounds only as its
   barrier vanishes, slowly when the switching function is close to 1 (in the apogee kick |p|
   stays within 1e-5 of 1 on the whole coast), which is why the exact bang-off-bang history needs
   this stage.
4. the check: the necessary conditions below are verified on the returned history (figures in
   ``stats["necessary_conditions"]``), and the history is flown through the environment's
   integrator and must meet the success criterion.

Necessary conditions (discrete Pontryagin, the KKT conditions of this NLP): with the defect
multipliers lambda_k, the primer of step k is p_k = (dX_{k+1}/da_k)^T lambda_k / w_k, where w_k
is the cost weight of the step. A step thrusts at full throttle along p_k where |p_k| > 1, coasts
where |p_k| < 1, and takes an intermediate throttle only where |p_k| = 1: bang-off-bang, with one
intermediate (switching) step at each switch. :attr:`FuelOptimalSolution.primer` holds p_k.

Global optimality is not proven: the problem is nonconvex, and IPOPT returns a point that meets
the necessary conditions. Starting the fuel stage from the minimum-energy solution matters: from a
constant or random throttle, or from the impulsive burns, IPOPT stops at worse stationary points
(Example 1: 0.350 to 0.738 km/s against 0.3407 km/s). An independent N-burn shooting solution
(``tests/independent_min_fuel.py``, solve_ivp + SLSQP) agrees to 3e-7 on Example 1.

Units at the interface: km, s, rad, km/s, rad/s, km/s^2. The NLP itself is nondimensional
(length r(0), time sqrt(r(0)^3 / mu), so mu = 1), because in km and s its variables span ten
orders of magnitude; RK4 commutes with that scaling, so the discrete problem is the same.

The solutions of the paper's two scenarios are cached under ``baselines/data/`` and loaded when a
scenario's fields match the cached ones exactly. Regenerate them with

    python -m baselines.fuel_optimal --regenerate
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.base import ReferenceController, nearest_step_index
from baselines.units import CanonicalUnits
from orbit_env import SCENARIOS, Scenario, ScenarioFamily
from orbit_env.scenarios import SPLITS
from orbit_env.dynamics import rk4_zoh, substeps_for

#: Where the cached solutions of the registered scenarios live.
DATA_DIR = Path(__file__).resolve().parent / "data"
#: Bump when the transcription, the solver settings or the file layout change: old files are
#: then ignored (and the test of the cache fails until they are regenerated).
CACHE_VERSION = 1
#: Smoothing continuation of stage 2: the values of delta in sum w (sqrt(|a|^2 + delta^2) - delta),
#: each solve warm-started from the last. At 1e-4 the coasting throttles are ~1e-4 |p| (below SNAP)
#: and the burns saturated, so the polish starts on the final switching structure.
SMOOTHING = (1.0, 0.1, 0.01, 1e-3)
#: Throttles this close to 0 or 1 after the smoothing are fixed on that bound by the polish.
SNAP = 1e-3
#: After the last polish round, throttles this close to a bound are put on it (IPOPT's barrier).
SETTLED = 1e-5
#: A fixed step whose primer violates its side of |p| = 1 by more than this is freed again. The
#: apogee kick's primer comes within 6e-8 of 1 on its coast, so this must be far below that;
#: IPOPT at tol 1e-10 meets the conditions to about 1e-10.
PRIMER_TOLERANCE = 1e-8
#: A freed step restarts this far inside its bound, along its primer.
FREED_THROTTLE = 0.1
#: Polish rounds (each frees the steps that violate the necessary conditions).
MAX_POLISH_ROUNDS = 8
#: The largest grid the NLP is built for: 18,000 steps (a 5 h transfer on a 1 s grid) already take
#: tens of minutes here; beyond this a coarser control step is the answer, not a longer wait.
MAX_STEPS = 20_000
#: The returned history's necessary conditions hold to these (checked before it is returned): the
#: primer's side of 1 on every step, and the burn directions along the primer.
NECESSARY_CONDITION_TOLERANCE = 1e-6
DIRECTION_TOLERANCE_RAD = 1e-6
#: IPOPT statuses that mean the constraints could not be met.
_INFEASIBLE_STATUSES = {
    "Infeasible_Problem_Detected",
    "Restoration_Failed",
    "Error_In_Step_Computation",
}


class FuelOptimalError(ValueError):
    """The minimum-fuel problem could not be solved (solver failure or a result that misses)."""


class FuelOptimalInfeasibleError(FuelOptimalError):
    """No thrust history within the bound reaches the target in t_f (the request is infeasible).

    Attributes:
        least_miss: the scenario's ``TerminalError`` of the thrust history (within the bound) that
            comes closest to the target, flown through the environment's integrator: the evidence.
    """

    least_miss = None


# -- the solution --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Burn:
    """One burn of a bang-off-bang history.

    Attributes:
        start: switch-on time, s (inside the first step of the burn when that step is partial).
        end: switch-off time, s.
        delta_v: int |u| dt over the burn, km/s.
        first_step: index of the first control step with thrust.
        last_step: index of the last control step with thrust.
    """

    start: float
    end: float
    delta_v: float
    first_step: int
    last_step: int

    @property
    def duration(self) -> float:
        """end - start, s."""
        return self.end - self.start


@dataclass(frozen=True, eq=False)
class FuelOptimalSolution:
    """The minimum-fuel ZOH thrust history of one scenario (units km, s, rad, km/s, km/s^2).

    Attributes:
        scenario: the transfer solved.
        times: control-step boundaries from 0 to t_f, s; shape (n + 1,).
        throttle: |u| / u_max on each step, in [0, 1]; shape (n,).
        angle: thrust direction in the local polar frame, atan2(u_theta, u_r), rad; shape (n,)
            (meaningless where the throttle is 0).
        controls: thrust [u_r, u_theta] held over each step, km/s^2; shape (n, 2).
        states: polar states at ``times``, propagated through the environment's own RK4 step
            from the initial state under ``controls``; shape (n + 1, 4).
        primer: the discrete primer vector p_k of each step (polar frame, dimensionless): see the
            module docstring; shape (n, 2).
        delta_v: sum |u_k| dt_k, km/s.
        terminal_error: ``scenario.terminal_error`` of the propagated final state.
        burns: the burns, in time order.
        switching_steps: indices of the steps with a throttle strictly between 0 and 1.
        stats: solver statistics (IPOPT statuses and iterations per stage, solve seconds, the
            largest violation of the necessary conditions, ...).
        from_cache: whether this was loaded from ``baselines/data`` rather than solved now.
    """

    scenario: Scenario
    times: np.ndarray
    throttle: np.ndarray
    angle: np.ndarray
    controls: np.ndarray
    states: np.ndarray
    primer: np.ndarray
    delta_v: float
    terminal_error: object
    burns: tuple[Burn, ...]
    switching_steps: np.ndarray
    stats: dict = field(default_factory=dict)
    from_cache: bool = False

    @property
    def switching_times(self) -> tuple[float, ...]:
        """Switch-on and switch-off times of all burns, in order, s."""
        return tuple(t for burn in self.burns for t in (burn.start, burn.end))

    @property
    def step_starts(self) -> np.ndarray:
        """Start time of each control step, s; shape (n,)."""
        return self.times[:-1]

    def summary(self) -> str:
        """A few lines for people."""
        s = self.scenario
        impulsive = s.reference_trajectory.impulsive_delta_v
        err = self.terminal_error
        # With a free final component the reference's impulsive figure is that of the nominal
        # target, not the best impulsive transfer: say so rather than imply a bound.
        nominal = "" if all(s.enforced) else " (nominal target)"
        lines = [
            f"{s.name}: delta-V {self.delta_v:.6f} km/s = {self.delta_v / impulsive:.5f} x impulsive{nominal} "
            f"{impulsive:.6f} km/s; {len(self.burns)} burns, {self.switching_steps.size} switching steps",
            f"  terminal error {err.position_km * 1e3:.3g} m, {err.velocity_km_s * 1e6:.3g} mm/s"
            f" (success {err.success}); primer violation {self.stats.get('primer_violation', float('nan')):.2g}",
            f"  solve {self.stats.get('solve_seconds', float('nan')):.1f} s "
            f"({'cache' if self.from_cache else 'solved now'}); stages: "
            + ", ".join(f"{k} {v['status']} ({v['iterations']} it)" for k, v in self.stats.get("stages", {}).items()),
        ]
        for burn in self.burns:
            lines.append(
                f"  burn {burn.start:10.3f} s -> {burn.end:10.3f} s ({burn.duration:8.3f} s), "
                f"delta-V {burn.delta_v:.6f} km/s"
            )
        return "\n".join(lines)


# -- grid ----------------------------------------------------------------------------------------
def _grid(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Step boundaries 0..t_f (s) and each step's RK4 sub-step count, as the environment has them."""
    ends = [t for t in scenario.step_end_times() if t <= scenario.t_f]
    times = np.array([0.0, *ends])
    substeps = np.array([substeps_for(d, scenario.max_integration_step) for d in np.diff(times)])
    return times, substeps


def _final_target(scenario: Scenario) -> np.ndarray:
    """The target state, its polar angle on the revolution where the reference arc ends."""
    target = np.array(scenario.target_state, dtype=float)
    theta_end = float(scenario.reference_trajectory.state(scenario.t_f)[1])
    target[1] += 2.0 * math.pi * round((theta_end - target[1]) / (2.0 * math.pi))
    return target


def propagate_controls(scenario: Scenario, times: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """Polar states at ``times`` (s) under ZOH ``controls`` [u_r, u_theta] (km/s^2), shape (n + 1, 4).

    The environment's own step (``rk4_zoh`` with ``substeps_for``) on plain floats, so the states
    are the ones an episode would produce, up to the float32 rounding of the action.
    """
    x = tuple(float(v) for v in scenario.initial_state)
    out = [x]
    for k in range(len(times) - 1):
        duration = float(times[k + 1] - times[k])
        x = rk4_zoh(*x, float(controls[k, 0]), float(controls[k, 1]), duration,
                    substeps_for(duration, scenario.max_integration_step), scenario.mu)
        out.append(x)
    return np.array(out)


def _burns(times: np.ndarray, throttle: np.ndarray, thrust_limit: float) -> tuple[tuple[Burn, ...], np.ndarray]:
    """Burns (maximal runs of thrusting steps) and the switching steps of a throttle history.

    A partial step at the start of a burn is read as thrust at the end of that step, one at the
    end as thrust at its start (what the exact switching time would give); a burn of a single
    partial step is centred in it.
    """
    dt = np.diff(times)
    on = throttle > 0.0
    switching = np.flatnonzero((throttle > 0.0) & (throttle < 1.0))
    burns = []
    k = 0
    n = throttle.size
    while k < n:
        if not on[k]:
            k += 1
            continue
        first = k
        while k + 1 < n and on[k + 1]:
            k += 1
        last = k
        if first == last:
            mid = 0.5 * (times[first] + times[first + 1])
            half = 0.5 * throttle[first] * dt[first]
            start, end = mid - half, mid + half
        else:
            start = times[first + 1] - throttle[first] * dt[first]
            end = times[last] + throttle[last] * dt[last]
        delta_v = float(np.sum(throttle[first:last + 1] * dt[first:last + 1])) * thrust_limit
        burns.append(Burn(float(start), float(end), delta_v, first, last))
        k += 1
    return tuple(burns), switching


def _assemble(scenario: Scenario, times, throttle, angle, primer, stats, from_cache) -> FuelOptimalSolution:
    """The solution record, with the states flown through the environment's integrator."""
    throttle = np.clip(np.asarray(throttle, dtype=float), 0.0, 1.0)
    angle = np.asarray(angle, dtype=float)
    u_max = scenario.thrust_limit
    controls = np.stack([u_max * throttle * np.cos(angle), u_max * throttle * np.sin(angle)], axis=-1)
    states = propagate_controls(scenario, times, controls)
    burns, switching = _burns(times, throttle, u_max)
    return FuelOptimalSolution(
        scenario=scenario,
        times=np.asarray(times, dtype=float),
        throttle=throttle,
        angle=angle,
        controls=controls,
        states=states,
        primer=np.asarray(primer, dtype=float),
        delta_v=float(np.sum(throttle * np.diff(times))) * u_max,
        terminal_error=scenario.terminal_error(states[-1]),
        burns=burns,
        switching_steps=switching,
        stats=stats,
        from_cache=from_cache,
    )


# -- the transcription ---------------------------------------------------------------------------
class _Transcription:
    """The multiple-shooting NLP of one scenario in CasADi (nondimensional).

    Decision vector, stage 1: [X (4 x (n+1), column-major), A (2 x n)];
    stages 2-3: [X, S (n), ALPHA (n)]. The constraints are the n defects (4 each), grouped by
    RK4 sub-step count; stage 1 adds |A_k|^2 <= 1.
    """

    def __init__(self, scenario: Scenario) -> None:
        import casadi as ca  # imported here: loading a cached solution needs no CasADi

        self.ca = ca
        self.scenario = scenario
        self.units = CanonicalUnits.for_scenario(scenario)
        self.times, substeps = _grid(scenario)
        self.n = n = self.times.size - 1
        self.dt = np.diff(self.times) / self.units.time
        # Cost weights: dt_k / dt_max, so a full step costs about 1 and the objective is the burn
        # time in steps. With weights summing to 1 instead, the switching margins of the apogee
        # kick (1e-5 relative) fall below IPOPT's dual tolerance and it stops short of the bounds.
        self.weights = self.dt / self.dt.max()
        self.u_max = scenario.thrust_limit / self.units.acceleration

        x = ca.SX.sym("x", 4)
        a = ca.SX.sym("a", 2)
        h = ca.SX.sym("h")
        self.step = {}
        self.step_jacobian = {}
        for m in sorted(set(int(v) for v in substeps)):
            x_next = self._rk4(x, a, h, m)
            self.step[m] = ca.Function(f"rk4_{m}", [x, a, h], [x_next])
            self.step_jacobian[m] = ca.Function(f"rk4_{m}_da", [x, a, h], [ca.jacobian(x_next, a)])
        # Steps grouped by sub-step count (usually one group, or two when the shortened last step
        # needs fewer sub-steps), each group evaluated with one mapped function.
        self.groups = [(m, np.flatnonzero(substeps == m)) for m in sorted(self.step)]

        self.X = ca.MX.sym("X", 4, n + 1)
        self.A = ca.MX.sym("A", 2, n)
        self.S = ca.MX.sym("S", 1, n)
        self.ALPHA = ca.MX.sym("ALPHA", 1, n)
        self.x0 = np.asarray(scenario.initial_state, dtype=float) / self.units.state
        self.xf = _final_target(scenario) / self.units.state

    def _rk4(self, x, a, h, m):
        """m classical RK4 sub-steps of length h/m under constant thrust a (Eq. 1-2, mu = 1)."""
        ca = self.ca
        u_max = self.u_max

        def f(y):
            r, r_dot, theta_dot = y[0], y[2], y[3]
            return ca.vertcat(
                r_dot,
                theta_dot,
                r * theta_dot * theta_dot - 1.0 / (r * r) + u_max * a[0],
                (u_max * a[1] - 2.0 * r_dot * theta_dot) / r,
            )

        sub = h / m
        y = x
        for _ in range(m):
            k1 = f(y)
            k2 = f(y + 0.5 * sub * k1)
            k3 = f(y + 0.5 * sub * k2)
            k4 = f(y + sub * k3)
            y = y + sub / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        return y

    def defects(self, thrust):
        """The defect constraints X_{k+1} - RK4(X_k, a_k, dt_k) for symbolic thrust (2 x n)."""
        ca = self.ca
        parts = []
        for m, idx in self.groups:
            idx_list = [int(i) for i in idx]
            nxt = [int(i) + 1 for i in idx]
            mapped = self.step[m].map(len(idx_list))
            propagated = mapped(self.X[:, idx_list], thrust[:, idx_list], ca.DM(self.dt[idx]).T)
            parts.append(ca.vec(self.X[:, nxt] - propagated))
        return ca.vertcat(*parts)

    def state_bounds(self, final: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on vec(X): the initial state fixed, the enforced final components fixed (if ``final``)."""
        lb = np.full((self.n + 1, 4), -np.inf)
        ub = np.full((self.n + 1, 4), np.inf)
        lb[0] = ub[0] = self.x0
        for i, keep in enumerate(self.scenario.enforced):
            if keep and final:
                lb[-1, i] = ub[-1, i] = self.xf[i]
        return lb.ravel(), ub.ravel()

    def cartesian_bounds(self, lb_x: np.ndarray, ub_x: np.ndarray) -> dict:
        """IPOPT bounds of the Cartesian-thrust stages: vec(X) in [lb_x, ub_x], |a_k| <= 1
        (components in [-1, 1], the defects zero, then the n constraints |a_k|^2 <= 1)."""
        n = self.n
        return {"lbx": np.concatenate([lb_x, -np.ones(2 * n)]), "ubx": np.concatenate([ub_x, np.ones(2 * n)]),
                "lbg": np.concatenate([np.zeros(4 * n), np.full(n, -np.inf)]),
                "ubg": np.concatenate([np.zeros(4 * n), np.ones(n)])}

    def initial_states(self) -> np.ndarray:
        """vec(X) of the initial guess: the scenario's reference arc at the grid times."""
        guess = self.scenario.reference_trajectory.state(self.times) / self.units.state
        guess[0] = self.x0
        return guess.ravel()

    def primer(self, z_states: np.ndarray, thrust: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        """The discrete primer p_k = (dX_{k+1}/da_k)^T lambda_k / w_k, shape (n, 2).

        CasADi's Lagrangian is f + lam_g^T g with g_k = X_{k+1} - RK4(X_k, a_k), so stationarity
        in a_k reads w_k d|a_k|/da_k = (dRK4/da_k)^T lambda_k: the right side over w_k is what a
        burn aligns with and what must exceed 1 in magnitude for a full-throttle step.
        """
        X = z_states.reshape(self.n + 1, 4)
        out = np.empty((self.n, 2))
        offset = 0
        for m, idx in self.groups:
            lam = lam_g[offset:offset + 4 * idx.size].reshape(idx.size, 4)
            offset += 4 * idx.size
            jac = self.step_jacobian[m].map(idx.size)(X[idx].T, thrust[idx].T, self.dt[idx][None, :])
            jac = np.array(jac).reshape(4, idx.size, 2)  # map() puts the 4 x 2 blocks side by side
            out[idx] = np.einsum("ikj,ki->kj", jac, lam) / self.weights[idx][:, None]
        return out


def _ipopt_options(tol: float, max_iter: int, verbose: bool) -> dict:
    return {
        "print_time": False,
        "ipopt.print_level": 5 if verbose else 0,
        "ipopt.sb": "yes",
        "ipopt.tol": tol,
        # "Acceptable" termination would stop stage 2 with throttles at 0.9999 and 0.003 on the
        # nearly singular apogee kick: insist on the full tolerance.
        "ipopt.acceptable_iter": 0,
        "ipopt.max_iter": max_iter,
        # The KKT matrices are banded but MUMPS's default workspace estimate is too small for
        # them; a larger start avoids its reallocate-and-retry messages.
        "ipopt.mumps_mem_percent": 4000,
        "ipopt.linear_solver": "mumps",
    }


def _stage_failed(tx: "_Transcription", stage: str, status: str) -> "FuelOptimalError":
    """The error for an IPOPT stage that returned ``status`` without success."""
    return FuelOptimalError(f"fuel-optimal solver failed for {tx.scenario.name!r}: IPOPT, {stage}, returned {status}")


def _stage_stats(solver, seconds: float) -> dict:
    stats = solver.stats()
    return {"status": stats["return_status"], "iterations": int(stats["iter_count"]),
            "seconds": round(seconds, 3), "success": bool(stats["success"])}


def solve_fuel_optimal(
    scenario: Scenario, *, tol: float = 1e-10, max_iter: int = 3000, verbose: bool = False,
    progress: bool = False,
) -> FuelOptimalSolution:
    """Solve the thrust-bounded minimum-fuel problem of ``scenario`` from scratch.

    Stages (each a named function below): :func:`_energy_stage` (minimum energy under the bound,
    the feasibility test), :func:`_smoothing_stage` (continuation from a smooth fuel cost to the
    fuel cost; only when the first start, :func:`_throttle_angle_stage`, fails), :func:`_polish_stage` (exact bang-off-bang throttles, checked against the primer),
    then :func:`_check_necessary_conditions` and a flight through the environment's integrator.

    Args:
        scenario: the transfer: its grid (``step_end_times`` up to t_f, RK4 sub-steps no longer
            than ``max_integration_step``), thrust bound, t_f and enforced final conditions.
        tol: IPOPT's tolerance on the nondimensional NLP (each stage).
        max_iter: IPOPT's iteration limit (each stage).
        verbose: print IPOPT's iteration logs.
        progress: print one line per stage to standard error (the solve of a long grid takes
            minutes).

    Returns:
        The solution, with its states flown through the environment's integrator and the figures
        of the necessary-condition check in ``stats["necessary_conditions"]``.

    Raises:
        FuelOptimalInfeasibleError: when no control within the bound meets the final conditions
            (the minimum-energy stage is infeasible); the message and ``least_miss`` carry the
            smallest terminal miss the bound can reach.
        FuelOptimalError: when IPOPT fails otherwise, the result violates the necessary
            conditions beyond their tolerances, or the flown result misses the success criterion.
    """
    scenario = _one_scenario(scenario)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not (0.0 < tol < 1.0):
        raise FuelOptimalError(f"tol must be a number in (0, 1) (IPOPT's tolerance), got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise FuelOptimalError(f"max_iter must be a whole number >= 1, got {max_iter!r}")
    n_steps = sum(1 for t in scenario.step_end_times() if t <= scenario.t_f)
    if n_steps > MAX_STEPS:
        raise FuelOptimalError(
            f"the floor of {scenario.name!r} would have {n_steps} control steps up to t_f; this solver "
            f"handles at most {MAX_STEPS} (t_f / control_step = {scenario.t_f:g} s / {scenario.control_step:g} s): "
            "use a longer control step"
        )
    tx = _Transcription(scenario)
    started = time.perf_counter()
    log = _progress_printer(scenario, tx.n, started) if progress else (lambda _msg: None)
    options = _ipopt_options(tol, max_iter, verbose)
    stages: dict = {}

    states, a = _energy_stage(tx, options, stages)
    log(f"minimum energy: {stages['energy']['status']} ({stages['energy']['iterations']} it)")
    energy = (states, a)
    try:
        states, a, lam_g = _throttle_angle_stage(tx, options, stages, *energy)
        log(f"minimum fuel: {stages['fuel']['status']} ({stages['fuel']['iterations']} it)")
        z, lam_g, result = _polish_stage(tx, options, stages, states, a, lam_g)
        conditions = _check_necessary_conditions(tx, z, lam_g)
    except FuelOptimalError as exc:
        # The second start: slower, but it cannot stall on the throttle-angle form's false
        # stationary points. Why the first failed stays in the statistics.
        stages["first_start_failed"] = str(exc)
        log(f"first start failed ({exc}); smoothing continuation from the minimum-energy solution")
        states, a, lam_g = _smoothing_stage(tx, options, stages, *energy)
        log(f"smoothing continuation: {stages['smoothing']['status']} ({stages['smoothing']['iterations']} it)")
        z, lam_g, result = _polish_stage(tx, options, stages, states, a, lam_g)
        conditions = _check_necessary_conditions(tx, z, lam_g)
    log(f"polish: {stages['polish']['rounds']} rounds ({stages['polish']['iterations']} it)")

    n_states = 4 * (tx.n + 1)
    throttle = np.clip(z[n_states:n_states + tx.n], 0.0, 1.0)
    angle = z[n_states + tx.n:]
    primer = tx.primer(z[:n_states], _polar_thrust(throttle, angle), lam_g)
    stats = {
        "method": "direct multiple shooting on the environment grid (ZOH, the env's RK4), CasADi + IPOPT",
        "solver": "ipopt",
        "casadi_version": tx.ca.__version__,
        "n_steps": tx.n,
        "stages": stages,
        "solve_seconds": round(time.perf_counter() - started, 3),
        "necessary_conditions": conditions,
        "primer_violation": conditions["primer_violation"],
        "primer_direction_error_rad": conditions["direction_error_rad"],
        "max_defect": float(np.max(np.abs(np.array(result["g"]).ravel()))),
    }
    solution = _assemble(scenario, tx.times, throttle, angle, primer, stats, from_cache=False)
    if not solution.terminal_error.success:
        err = solution.terminal_error
        raise FuelOptimalError(
            f"fuel-optimal history for {scenario.name!r} misses the target when flown through the "
            f"environment's integrator ({err.position_km:.3g} km, {err.velocity_km_s * 1e3:.3g} m/s)"
        )
    log(f"done: delta-V {solution.delta_v:.6f} km/s, {len(solution.burns)} burns")
    return solution


def _one_scenario(scenario) -> Scenario:
    """A Scenario (or the registered one of an id); a family or anything else is a clear error."""
    from orbit_env import get_scenario

    resolved = get_scenario(scenario)
    if not isinstance(resolved, Scenario):
        raise FuelOptimalError(f"the floor is solved for one Scenario at a time, not the family {resolved.name!r}: "
                               "pass one of its members (family.member('test', i))")
    return resolved


def _progress_printer(scenario: Scenario, n_steps: int, started: float):
    def log(message: str) -> None:
        print(f"[fuel_optimal {scenario.name}, {n_steps} steps, {time.perf_counter() - started:6.1f} s] "
              f"{message}", file=sys.stderr, flush=True)
    return log


def _polar_thrust(throttle: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Nondimensional thrust a = s (cos alpha, sin alpha), shape (n, 2)."""
    return np.stack([throttle * np.cos(angle), throttle * np.sin(angle)], axis=-1)


def _energy_stage(tx: "_Transcription", options: dict, stages: dict) -> tuple[np.ndarray, np.ndarray]:
    """Stage 1: minimum energy sum w |a|^2 under |a| <= 1, from the reference arc: the feasibility test.

    Returns vec(X) and a (n, 2). Raises :class:`FuelOptimalInfeasibleError` with the least
    reachable miss when IPOPT finds the constraints cannot be met.
    """
    ca, n = tx.ca, tx.n
    lb_x, ub_x = tx.state_bounds()
    nlp = {"x": ca.veccat(tx.X, tx.A), "f": ca.sum2(tx.weights[None, :] * ca.sum1(tx.A**2)),
           "g": ca.vertcat(tx.defects(tx.A), ca.sum1(tx.A**2).T)}
    solver = ca.nlpsol("fuel_optimal_energy", "ipopt", nlp, options)
    t0 = time.perf_counter()
    result = solver(
        x0=np.concatenate([tx.initial_states(), np.zeros(2 * n)]),
        **tx.cartesian_bounds(lb_x, ub_x),
    )
    stages["energy"] = _stage_stats(solver, time.perf_counter() - t0)
    if not stages["energy"]["success"]:
        status = stages["energy"]["status"]
        if status in _INFEASIBLE_STATUSES:
            raise _infeasible_error(tx, options, status)
        raise _stage_failed(tx, "minimum-energy (feasibility) stage", status)
    z = np.array(result["x"]).ravel()
    n_states = 4 * (n + 1)
    return z[:n_states], z[n_states:].reshape(n, 2)


def _throttle_angle_stage(tx: "_Transcription", options: dict, stages: dict, states: np.ndarray,
                          a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2 (first start): minimum fuel sum w s with a = s (cos alpha, sin alpha), from stage 1.

    Throttle and angle make |u| = u_max s smooth and leave only simple bounds, so the constraint
    qualification holds at coasting steps (the epigraph form |a| <= s loses it at a = 0). Its
    weakness: at s = 0 the angle drops out, so a step can stop there with its direction pointing
    away from a primer longer than 1 (a stationary point of this form that is none of the
    problem's); the polish turns such steps onto the primer. Returns vec(X), a, lam_g.
    """
    ca, n = tx.ca, tx.n
    lb_x, ub_x = tx.state_bounds()
    thrust = ca.vertcat(tx.S * ca.cos(tx.ALPHA), tx.S * ca.sin(tx.ALPHA))
    nlp = {"x": ca.veccat(tx.X, tx.S, tx.ALPHA), "f": ca.sum2(tx.weights[None, :] * tx.S),
           "g": tx.defects(thrust)}
    solver = ca.nlpsol("fuel_optimal_fuel", "ipopt", nlp, options)
    t0 = time.perf_counter()
    result = solver(x0=np.concatenate([states, np.hypot(a[:, 0], a[:, 1]), np.arctan2(a[:, 1], a[:, 0])]),
                    lbx=np.concatenate([lb_x, np.zeros(n), np.full(n, -np.inf)]),
                    ubx=np.concatenate([ub_x, np.ones(n), np.full(n, np.inf)]), lbg=0.0, ubg=0.0)
    stages["fuel"] = _stage_stats(solver, time.perf_counter() - t0)
    if not stages["fuel"]["success"]:
        raise _stage_failed(tx, "minimum-fuel stage", stages["fuel"]["status"])
    z = np.array(result["x"]).ravel()
    n_states = 4 * (n + 1)
    return z[:n_states], _polar_thrust(z[n_states:n_states + n], z[n_states + n:]), np.array(result["lam_g"]).ravel()


def _smoothing_stage(tx: "_Transcription", options: dict, stages: dict, states: np.ndarray,
                     a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2: continuation on sum w (sqrt(|a|^2 + delta^2) - delta), delta -> SMOOTHING[-1].

    The smoothed cost is convex and smooth in each a_k, so the thrust stays in Cartesian
    components and no step can stall at a = 0 with a direction pointing away from the primer
    (the spurious stationary point of the throttle-angle form that made the old polish cycle).
    Its stationarity reads a_k / sqrt(|a_k|^2 + delta^2) = p_k: on coasts the small a_k points
    along the primer, so the polish starts with the right directions. Returns vec(X), a, lam_g.
    """
    ca, n = tx.ca, tx.n
    lb_x, ub_x = tx.state_bounds()
    delta = ca.MX.sym("delta")
    norm2 = ca.sum1(tx.A**2)
    nlp = {"x": ca.veccat(tx.X, tx.A), "p": delta,
           "f": ca.sum2(tx.weights[None, :] * (ca.sqrt(norm2 + delta**2) - delta)),
           "g": ca.vertcat(tx.defects(tx.A), norm2.T)}
    warm = dict(options, **{"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                            "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9})
    solver = ca.nlpsol("fuel_optimal_smoothing", "ipopt", nlp, warm)
    bounds = tx.cartesian_bounds(lb_x, ub_x)
    z = np.concatenate([states, a.ravel()])
    lam_g = lam_x = None
    steps = []
    t0 = time.perf_counter()
    for value in SMOOTHING:
        extra = {} if lam_g is None else {"lam_g0": lam_g, "lam_x0": lam_x}
        result = solver(x0=z, p=value, **bounds, **extra)
        step = _stage_stats(solver, 0.0)
        steps.append({"delta": value, "status": step["status"], "iterations": step["iterations"]})
        if not step["success"]:
            raise _stage_failed(tx, f"smoothing continuation at delta = {value:g}", step["status"])
        z = np.array(result["x"]).ravel()
        lam_g = np.array(result["lam_g"]).ravel()
        lam_x = np.array(result["lam_x"]).ravel()
    stages["smoothing"] = {"status": steps[-1]["status"], "iterations": sum(s["iterations"] for s in steps),
                           "seconds": round(time.perf_counter() - t0, 3), "success": True, "steps": steps}
    n_states = 4 * (n + 1)
    # The defect multipliers of the smoothed problem are those of the fuel problem's polish
    # start; the |a|^2 <= 1 ones have no counterpart there and are dropped.
    return z[:n_states], z[n_states:].reshape(n, 2), lam_g[:4 * n]


def _polish_stage(tx: "_Transcription", options: dict, stages: dict, states: np.ndarray,
                  a: np.ndarray, lam_g: np.ndarray):
    """Stage 3: throttle-angle form, throttles near a bound fixed on it, violators freed.

    Throttles the smoothing left within SNAP of 0 or 1 are fixed on that bound (and the angles of
    coasting steps fixed), the rest re-solved. After each round the discrete primer checks every
    fixed step: a coasting step with |p| > 1 is freed with its angle turned onto p and a throttle
    to start from (so that the descent direction is open to IPOPT), a full-throttle step with
    p . d < 1 is freed likewise; free steps that ended on a bound are fixed there. Returns the
    decision vector, the defect multipliers and IPOPT's last result.
    """
    ca, n = tx.ca, tx.n
    n_states = 4 * (n + 1)
    lb_x, ub_x = tx.state_bounds()
    thrust = ca.vertcat(tx.S * ca.cos(tx.ALPHA), tx.S * ca.sin(tx.ALPHA))
    fuel_nlp = {"x": ca.veccat(tx.X, tx.S, tx.ALPHA), "f": ca.sum2(tx.weights[None, :] * tx.S),
                "g": tx.defects(thrust)}
    polish_options = dict(options, **{"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-9,
                                      "ipopt.warm_start_bound_push": 1e-12,
                                      "ipopt.warm_start_mult_bound_push": 1e-12})
    polish = ca.nlpsol("fuel_optimal_polish", "ipopt", fuel_nlp, polish_options)
    throttle = np.hypot(a[:, 0], a[:, 1])
    angle = np.arctan2(a[:, 1], a[:, 0])
    fixed_off = throttle < SNAP
    fixed_on = throttle > 1.0 - SNAP
    rounds = []
    for _ in range(MAX_POLISH_ROUNDS):
        s0 = np.where(fixed_off, 0.0, np.where(fixed_on, 1.0, throttle))
        lb_s = np.where(fixed_on, 1.0, 0.0)
        ub_s = np.where(fixed_off, 0.0, 1.0)
        # A coasting step's angle does not enter the problem: fix it too (its Hessian is zero).
        lb_a = np.where(fixed_off, angle, -np.inf)
        ub_a = np.where(fixed_off, angle, np.inf)
        t0 = time.perf_counter()
        result = polish(x0=np.concatenate([states, s0, angle]),
                        lbx=np.concatenate([lb_x, lb_s, lb_a]), ubx=np.concatenate([ub_x, ub_s, ub_a]),
                        lbg=0.0, ubg=0.0, lam_g0=lam_g)
        round_stats = _stage_stats(polish, time.perf_counter() - t0)
        rounds.append(round_stats)
        if not round_stats["success"]:
            raise _stage_failed(tx, f"polish round {len(rounds)}", round_stats["status"])
        z = np.array(result["x"]).ravel()
        lam_g = np.array(result["lam_g"]).ravel()
        states = z[:n_states]
        throttle = np.clip(z[n_states:n_states + n], 0.0, 1.0)
        angle = z[n_states + n:].copy()
        primer = tx.primer(states, _polar_thrust(throttle, angle), lam_g)
        magnitude = np.hypot(primer[:, 0], primer[:, 1])
        along = primer[:, 0] * np.cos(angle) + primer[:, 1] * np.sin(angle)
        # Coasting needs |p| <= 1; a full-throttle step p . d >= 1 (its angle is optimized, so
        # p . d = |p| there); a free step |p| = 1 where its throttle is interior.
        bad_off = fixed_off & (magnitude > 1.0 + PRIMER_TOLERANCE)
        bad_on = fixed_on & (along < 1.0 - PRIMER_TOLERANCE)
        # A free step can stall near s = 0 the same way (its angle barely enters the problem
        # there): it is restarted along its primer like a freed one.
        bad_off |= ~(fixed_off | fixed_on) & (throttle < SNAP) & (magnitude > 1.0 + PRIMER_TOLERANCE)
        if not (bad_off.any() or bad_on.any()):
            break
        # Freed steps restart along their primer, away from the bound they were held on, and stay
        # free: fixing them again as soon as they touch a bound makes the switching structure
        # oscillate by a step or two per round instead of settling.
        freed = bad_off | bad_on
        angle[freed] = np.arctan2(primer[freed, 1], primer[freed, 0])
        throttle[bad_off] = FREED_THROTTLE
        throttle[bad_on] = 1.0 - FREED_THROTTLE
        fixed_off &= ~bad_off
        fixed_on &= ~bad_on
    else:
        raise FuelOptimalError(
            f"fuel-optimal polish for {tx.scenario.name!r} did not settle on a switching structure "
            f"that meets the necessary conditions in {MAX_POLISH_ROUNDS} rounds (last round: "
            f"{int(bad_off.sum())} coasting steps with |p| > 1, {int(bad_on.sum())} burning steps with "
            f"p . d < 1, largest |p| on a coast {float(np.max(magnitude[fixed_off], initial=0.0)):.6g})"
        )
    # Free steps IPOPT left a hair inside a bound are put on it, so they do not count as switching
    # steps: its barrier keeps them ~mu / |1 - |p|| away, and it stops once the complementarity
    # is below its absolute tolerance, which leaves throttles of 1e-6 next to a switch. The
    # change is far below the tolerances; the flight and the primer check that follow judge it.
    throttle = z[n_states:n_states + n]
    z[n_states:n_states + n] = np.where(throttle < SETTLED, 0.0, np.where(throttle > 1.0 - SETTLED, 1.0, throttle))
    stages["polish"] = {"status": rounds[-1]["status"], "iterations": sum(r["iterations"] for r in rounds),
                        "seconds": round(sum(r["seconds"] for r in rounds), 3), "success": True,
                        "rounds": len(rounds)}
    return z, lam_g, result


def _check_necessary_conditions(tx: "_Transcription", z: np.ndarray, lam_g: np.ndarray) -> dict:
    """The discrete Pontryagin conditions of the returned history, checked and reported.

    Coasting steps need |p| <= 1, full-throttle steps p . d >= 1, switching steps |p| = 1 (each to
    NECESSARY_CONDITION_TOLERANCE), and every thrusting step must point along p (its angle to p
    times its throttle within DIRECTION_TOLERANCE_RAD). Returns the largest violations; raises FuelOptimalError beyond them.
    """
    scenario, n = tx.scenario, tx.n
    n_states = 4 * (n + 1)
    throttle = np.clip(z[n_states:n_states + n], 0.0, 1.0)
    angle = z[n_states + n:]
    primer = tx.primer(z[:n_states], _polar_thrust(throttle, angle), lam_g)
    magnitude = np.hypot(primer[:, 0], primer[:, 1])
    along = primer[:, 0] * np.cos(angle) + primer[:, 1] * np.sin(angle)
    off = throttle <= 0.0
    on = throttle >= 1.0
    interior = ~(off | on)
    coast = float(np.max(magnitude[off] - 1.0, initial=0.0))
    burn = float(np.max(1.0 - along[on], initial=0.0))
    switching = float(np.max(np.abs(magnitude[interior] - 1.0), initial=0.0))
    # Thrust-weighted: a step at throttle s pointing eps off the primer costs ~s eps^2 / 2, and
    # IPOPT determines the angle of a faint step only to ~tol / s.
    cross = primer[:, 0] * np.sin(angle) - primer[:, 1] * np.cos(angle)
    direction = float(np.max((throttle * np.abs(np.arctan2(cross, along)))[~off], initial=0.0))
    report = {
        "coast_max_primer_excess": coast, "burn_max_primer_deficit": burn,
        "switching_max_primer_mismatch": switching, "primer_violation": max(coast, burn, switching),
        "direction_error_rad": direction, "tolerance": NECESSARY_CONDITION_TOLERANCE,
        "direction_tolerance_rad": DIRECTION_TOLERANCE_RAD,
        "coasting_steps": int(off.sum()), "burning_steps": int(on.sum()), "switching_steps": int(interior.sum()),
    }
    if report["primer_violation"] > NECESSARY_CONDITION_TOLERANCE or direction > DIRECTION_TOLERANCE_RAD:
        raise FuelOptimalError(
            f"fuel-optimal history for {scenario.name!r} violates the necessary conditions: primer "
            f"excess on coasts {coast:.3g}, deficit on burns {burn:.3g}, switching mismatch "
            f"{switching:.3g} (tolerance {NECESSARY_CONDITION_TOLERANCE:g}), direction error "
            f"{direction:.3g} rad (tolerance {DIRECTION_TOLERANCE_RAD:g})"
        )
    return report


def _infeasible_error(tx: "_Transcription", options: dict, status: str) -> "FuelOptimalInfeasibleError":
    """The infeasibility error with its evidence: the least terminal miss the bound can reach.

    Solves min sum_i (e_i / tol_i)^2 over the enforced final components e (position components
    over the position tolerance, velocity components over the velocity tolerance) under the
    dynamics and |a| <= 1 with the final state free, and flies the result through the environment.
    """
    ca, n, scenario = tx.ca, tx.n, tx.scenario
    lb_x, ub_x = tx.state_bounds(final=False)
    units = tx.units
    final = tx.X[:, n]
    xf = tx.xf
    r_f = xf[0]
    # Each component's error in tolerance units (positions in km, velocities in km/s).
    pos_tol = scenario.position_tolerance / units.length
    vel_tol = scenario.velocity_tolerance / (units.length / units.time)
    terms = [(final[0] - xf[0]) / pos_tol, r_f * (final[1] - xf[1]) / pos_tol,
             (final[2] - xf[2]) / vel_tol, r_f * (final[3] - xf[3]) / vel_tol]
    miss = sum(term**2 for term, keep in zip(terms, scenario.enforced) if keep)
    nlp = {"x": ca.veccat(tx.X, tx.A), "f": miss * 1e-6, "g": ca.vertcat(tx.defects(tx.A), ca.sum1(tx.A**2).T)}
    solver = ca.nlpsol("fuel_optimal_least_miss", "ipopt", nlp, dict(options, **{"ipopt.tol": 1e-8}))
    result = solver(
        x0=np.concatenate([tx.initial_states(), np.zeros(2 * n)]),
        **tx.cartesian_bounds(lb_x, ub_x),
    )
    z = np.array(result["x"]).ravel()
    a = z[4 * (n + 1):].reshape(n, 2)
    norm = np.maximum(np.hypot(a[:, 0], a[:, 1]), 1.0)
    controls = scenario.thrust_limit * a / norm[:, None]
    flown = propagate_controls(scenario, tx.times, controls)[-1]
    least = scenario.terminal_error(flown)
    capacity = scenario.thrust_limit * scenario.t_f
    impulsive = scenario.reference_trajectory.impulsive_delta_v
    error = FuelOptimalInfeasibleError(
        f"infeasible: no thrust history with |u| <= {scenario.thrust_limit:.6g} km/s^2 reaches the "
        f"target of {scenario.name!r} in t_f = {scenario.t_f:.6g} s (IPOPT, minimum-energy stage: "
        f"{status}); the least miss the bound can reach is {least.position_km:.4g} km and "
        f"{least.velocity_km_s * 1e3:.4g} m/s (tolerances {scenario.position_tolerance:g} km, "
        f"{scenario.velocity_tolerance * 1e3:g} m/s). The bound allows at most u_max * t_f = "
        f"{capacity:.4g} km/s against the impulsive {impulsive:.4g} km/s: t_f is too short for the "
        f"thrust bound, or the bound too low."
    )
    error.least_miss = least
    return error


# -- the cache -----------------------------------------------------------------------------------
def scenario_key(scenario: Scenario) -> str:
    """SHA-256 of every field of ``scenario`` except its name and description (exact floats)."""
    parts = [f"v{CACHE_VERSION}"]
    for f in dataclasses.fields(scenario):
        if f.name in ("name", "description"):
            continue
        parts.append(f"{f.name}={_exact(getattr(scenario, f.name))}")
    return hashlib.sha256(";".join(parts).encode()).hexdigest()


def _exact(value) -> str:
    if isinstance(value, float):
        return value.hex()
    if isinstance(value, (tuple, list)):
        return "(" + ",".join(_exact(v) for v in value) + ")"
    return repr(value)


def cache_path(scenario: Scenario) -> Path:
    """The data file of ``scenario``'s cached solution (named after the scenario)."""
    return DATA_DIR / f"fuel_optimal_{scenario.name}.npz"


def save_solution(solution: FuelOptimalSolution, path: Path | None = None) -> Path:
    """Write ``solution`` as a compressed .npz: the scenario key, throttle, angle, primer, stats."""
    path = Path(path) if path is not None else cache_path(solution.scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    fields = {f.name: getattr(solution.scenario, f.name) for f in dataclasses.fields(solution.scenario)}
    with open(path, "wb") as fh:
        np.savez_compressed(
            fh,
            key=np.array(scenario_key(solution.scenario)),
            scenario=np.array(json.dumps(fields)),
            stats=np.array(json.dumps(solution.stats)),
            times=solution.times,
            throttle=solution.throttle,
            angle=solution.angle,
            primer=solution.primer,
        )
    return path


def load_solution(scenario: Scenario, path: Path | None = None) -> FuelOptimalSolution | None:
    """The cached solution of ``scenario``, or None when there is none for exactly this scenario."""
    path = Path(path) if path is not None else cache_path(scenario)
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        if str(data["key"]) != scenario_key(scenario):
            return None
        stats = json.loads(str(data["stats"]))
        return _assemble(scenario, data["times"], data["throttle"], data["angle"],
                         data["primer"], stats, from_cache=True)


def fuel_optimal_solution(scenario: Scenario, *, use_cache: bool = True, **options) -> FuelOptimalSolution:
    """The cached solution of ``scenario`` when one matches exactly, otherwise a fresh solve."""
    scenario = _one_scenario(scenario)
    if use_cache:
        cached = load_solution(scenario) or load_family_solution(scenario)
        if cached is not None:
            return cached
    return solve_fuel_optimal(scenario, **options)


def cached_scenarios() -> list[Scenario]:
    """The registered scenarios whose solutions are cached (the paper's two)."""
    return [s for s in SCENARIOS.values() if isinstance(s, Scenario)]


# -- the families' test splits -------------------------------------------------------------------
#: Members of each family's test split whose floors are cached (the benchmark's held-out set).
TEST_SPLIT_SIZE = 100


def family_cache_path(family: ScenarioFamily, split: str = "test") -> Path:
    """The data file of the cached floors of ``family``'s ``split``."""
    return DATA_DIR / f"fuel_optimal_{family.name}_{split}.npz"


def save_family_solutions(family: ScenarioFamily, split: str, solutions: list[FuelOptimalSolution]) -> Path:
    """Write the floors of ``family``'s first ``len(solutions)`` members of ``split``, atomically.

    One compressed .npz: each member's scenario key, delta-V, step count, and the concatenated
    throttle and angle histories (the primer is not kept: 100 members would triple the size).
    """
    path = family_cache_path(family, split)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            keys=np.array([scenario_key(s.scenario) for s in solutions]),
            delta_v=np.array([s.delta_v for s in solutions]),
            n_steps=np.array([s.throttle.size for s in solutions]),
            throttle=np.concatenate([s.throttle for s in solutions]),
            angle=np.concatenate([s.angle for s in solutions]),
            stats=np.array(json.dumps([_compact_stats(s.stats) for s in solutions])),
        )
    tmp.replace(path)
    return path


def _compact_stats(stats: dict) -> dict:
    keep = ("solve_seconds", "primer_violation", "primer_direction_error_rad", "n_steps")
    out = {k: stats[k] for k in keep if k in stats}
    out["first_start_failed"] = "first_start_failed" in stats.get("stages", {})
    return out


@functools.lru_cache(maxsize=8)
def _family_cache(path: Path, mtime: float) -> dict | None:
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        offsets = np.concatenate([[0], np.cumsum(data["n_steps"])])
        return {"keys": [str(k) for k in data["keys"]], "delta_v": data["delta_v"], "offsets": offsets,
                "throttle": data["throttle"], "angle": data["angle"], "stats": json.loads(str(data["stats"]))}


def _parse_member_name(name: str) -> tuple[str, str, int] | None:
    parts = name.split("/")
    if len(parts) != 3 or parts[1] not in SPLITS or not parts[2].isdigit():
        return None
    return parts[0], parts[1], int(parts[2])


def load_family_solution(scenario: Scenario) -> FuelOptimalSolution | None:
    """The cached floor of a family member named ``"<family>/<split>/<i>"``, when its key matches."""
    parsed = _parse_member_name(scenario.name)
    if parsed is None or not isinstance(SCENARIOS.get(parsed[0]), ScenarioFamily):
        return None
    family_id, split, index = parsed
    path = family_cache_path(SCENARIOS[family_id], split)
    cache = _family_cache(path, path.stat().st_mtime if path.is_file() else 0.0)
    if cache is None or index >= len(cache["keys"]) or cache["keys"][index] != scenario_key(scenario):
        return None
    lo, hi = cache["offsets"][index], cache["offsets"][index + 1]
    times, _ = _grid(scenario)
    primer = np.full((hi - lo, 2), np.nan)  # not cached (see save_family_solutions)
    return _assemble(scenario, times, cache["throttle"][lo:hi], cache["angle"][lo:hi], primer,
                     cache["stats"][index], from_cache=True)


def regenerate_family(family: ScenarioFamily, split: str = "test", count: int = TEST_SPLIT_SIZE,
                      progress: bool = True, resume: bool = True) -> tuple[Path, list[str]]:
    """Solve the floors of ``family``'s first ``count`` members of ``split`` and cache them.

    The file is rewritten atomically after every member, so an interrupted run loses at most one
    solve; with ``resume`` the members already cached (same keys, in order) are kept and the run
    goes on from the first missing one. Returns the file and the error lines of members that could
    not be solved (a feasible-by-construction family should have none); the run stops at the
    first such member, since the file holds members in order.
    """
    members = family.members(split, count)
    solutions: list[FuelOptimalSolution] = []
    if resume:
        for scenario in members:
            cached = load_family_solution(scenario)
            if cached is None:
                break
            solutions.append(cached)
    failures: list[str] = []
    started = time.perf_counter()
    path = family_cache_path(family, split)
    if progress and solutions:
        print(f"{family.name}: {len(solutions)} of {count} floors already cached", file=sys.stderr, flush=True)
    for index in range(len(solutions), count):
        scenario = members[index]
        try:
            solutions.append(solve_fuel_optimal(scenario))
        except FuelOptimalError as exc:
            failures.append(f"{scenario.name}: {type(exc).__name__}: {exc}")
            break
        path = save_family_solutions(family, split, solutions)
        if progress:
            s = solutions[-1]
            print(f"[{index + 1}/{count}] {scenario.name}: {s.delta_v:.6f} km/s in "
                  f"{s.stats['solve_seconds']:.1f} s (elapsed {time.perf_counter() - started:.0f} s)",
                  file=sys.stderr, flush=True)
    if solutions and not path.is_file():
        path = save_family_solutions(family, split, solutions)
    return path, failures


# -- the controller ------------------------------------------------------------------------------
class FuelOptimalController(ReferenceController):
    """The minimum-fuel thrust history flown open-loop, indexed by time, through the environment.

    Args:
        scenario: the scenario (or registered id).
        use_cache: load the cached solution when the scenario matches one exactly.
        **options: passed to :func:`solve_fuel_optimal` when solving.

    The plan (:attr:`solution`) is built at construction. Each control step applies its planned
    thrust; after t_f (any overrun) the thrust is zero. An episode that starts at t = 0 from
    another initial state gets its own plan (solved at its first observation, then kept); a batch
    slot first seen mid-episode follows the nominal plan.

    Raises:
        FuelOptimalInfeasibleError, FuelOptimalError: see :func:`solve_fuel_optimal`.
    """

    name = "fuel_optimal"

    def __init__(self, scenario: Scenario | str, *, use_cache: bool = True, **options) -> None:
        super().__init__(scenario)
        self.use_cache = use_cache
        self.options = options
        self._plans: dict[Scenario, FuelOptimalSolution] = {}
        self.solution = self._plan_for(self.scenario)

    @property
    def step_thrusts(self) -> np.ndarray:
        """Thrust held over each control step up to t_f, km/s^2; shape (n, 2)."""
        return self.solution.controls

    def _plan_for(self, scenario: Scenario) -> FuelOptimalSolution:
        if scenario not in self._plans:
            self._plans[scenario] = fuel_optimal_solution(scenario, use_cache=self.use_cache, **self.options)
        return self._plans[scenario]

    def _start_episode(self, state, target, t):
        if t > 0.5 * self.scenario.control_step:
            return self.solution
        return self._plan_for(super()._start_episode(state, target, t))

    def _thrust(self, state, t, memory: FuelOptimalSolution) -> np.ndarray:
        """The planned thrust of the step that starts at ``t`` (s), km/s^2; zero from t_f on."""
        if t >= memory.scenario.t_f:
            return np.zeros(2)
        step = nearest_step_index(memory.step_starts, t)
        return memory.controls[step]


# -- command line --------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.fuel_optimal",
        description="Minimum-fuel thrust-bounded transfers: show the cached floors of the paper's "
                    "scenarios and of the families' test splits, or solve them anew and rewrite the "
                    "cache (--regenerate).",
    )
    names = [s.name for s in cached_scenarios()]
    families = [name for name, s in SCENARIOS.items() if isinstance(s, ScenarioFamily)]
    parser.add_argument("--scenario", action="append", choices=names, metavar="ID",
                        help=f"scenario id, repeatable (default: all of {names} unless --family is given)")
    parser.add_argument("--family", action="append", choices=families, metavar="ID",
                        help=f"family id, repeatable: its test split's {TEST_SPLIT_SIZE} floors "
                             f"(one of {families})")
    parser.add_argument("--regenerate", action="store_true",
                        help="solve from scratch and rewrite baselines/data/fuel_optimal_<id>[_test].npz")
    parser.add_argument("--verbose", action="store_true", help="print IPOPT's logs")
    args = parser.parse_args(argv)
    status = 0
    for name in args.scenario or ([] if args.family else names):
        scenario = SCENARIOS[name]
        if args.regenerate:
            solution = solve_fuel_optimal(scenario, verbose=args.verbose, progress=True)
            path = save_solution(solution)
            print(solution.summary())
            print(f"  wrote {path} ({path.stat().st_size / 1024:.1f} KiB)")
        else:
            solution = load_solution(scenario)
            if solution is None:
                print(f"{name}: no cached solution matches; run with --regenerate", file=sys.stderr)
                return 1
            print(solution.summary())
    for name in args.family or []:
        family = SCENARIOS[name]
        if args.regenerate:
            path, failures = regenerate_family(family)
            print(f"{name}: wrote {path} ({path.stat().st_size / 1024:.1f} KiB)")
            for line in failures:
                print(f"  not solved: {line}", file=sys.stderr)
            status = status or (1 if failures else 0)
            continue
        floors = []
        for scenario in family.members("test", TEST_SPLIT_SIZE):
            solution = load_family_solution(scenario)
            if solution is None:
                print(f"{scenario.name}: no cached floor matches; run with --regenerate --family {name}",
                      file=sys.stderr)
                return 1
            floors.append(solution.delta_v)
        print(f"{name}: {len(floors)} test floors, delta-V {min(floors):.6f} .. {max(floors):.6f} km/s "
              f"(median {float(np.median(floors)):.6f})")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
