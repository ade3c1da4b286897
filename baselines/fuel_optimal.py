"""The thrust-bounded minimum-fuel transfer: the true floor of delta-V on the environment's grid.

Problem (Lee & Cochran's dynamics, Eqs. 1-2, with the thrust bound of their examples):

    minimize  delta-V = int_0^t_f |u| dt
    subject to  X_dot = [r_dot, theta_dot, f(X) + B(X) u],   |u| <= u_max,
                X(0) = X_0,  t_f fixed,  the scenario's enforced components of X(t_f) fixed.

Direct multiple shooting on the environment's own time grid, one zero-order-hold thrust per
control step and the environment's exact RK4 step as the defect constraint, so the optimum is the
minimum-fuel control of the environment itself. CasADi (exact sparse derivatives) and IPOPT solve
it in named stages: minimum energy (the feasibility test: :class:`FuelOptimalInfeasibleError`
with the least reachable miss), minimum fuel from two starts, a polish to the exact bang-off-bang
history, and a check of the discrete necessary conditions (the primer p_k: full throttle along
p_k where |p_k| > 1, coast where |p_k| < 1) and of the flight through the environment. Grids over
DIRECT_STEPS steps are solved coarse to fine. The NLP is nondimensional (length r(0), time
sqrt(r(0)^3 / mu)); the interface is in km, s, rad, km/s, km/s^2. Global optimality is not proven
(the problem is nonconvex). The method, its checks, the second method and the solve times:
docs/floor.md.

The solutions of the paper's two scenarios are cached under ``baselines/data/`` and loaded when a
scenario's fields match the cached ones exactly. Regenerate them with

    python -m baselines.fuel_optimal --regenerate
"""

from __future__ import annotations

import argparse
import contextvars
import dataclasses
import functools
import hashlib
import json
import math
import numbers
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.base import ReferenceController, nearest_step_index
from orbit_env.units import CanonicalUnits
from orbit_env import SCENARIOS, Scenario, ScenarioFamily
from orbit_env.errors import describe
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
MAX_POLISH_ROUNDS = 12
#: From this polish round on, the steps within a window around each violator are freed with it;
#: the window's half width doubles each round, up to MAX_WIDENING steps.
WIDEN_AFTER_ROUNDS = 3
MAX_WIDENING = 64
#: Grids of up to this many steps are solved directly, from both starts; longer ones coarse to fine.
DIRECT_STEPS = 1000
#: Grids of up to this many steps are solved from both starts even when the first succeeds (the
#: second, a continuation over four smoothing levels, takes 3-10 x the first's time: cheap here,
#: 18 s against 1.6 s on a 637-step LEO -> MEO grid). Deterministic: a rule on the grid, not on time.
BOTH_STARTS_STEPS = 400
#: Two starts whose delta-V differ by more than this (relative) found different local optima: the
#: cheaper is kept and the disagreement printed and recorded (``stats["stages"]["starts"]``).
#: Two solves of one optimum agree to ~1e-8 (IPOPT's tolerance on the burn time).
STARTS_AGREE = 1e-6
#: A solve left to decide (progress=None) prints its stage lines once it has run this long, s.
PROGRESS_AFTER_S = 5.0
#: How many fine steps one step of the coarse grid spans (coarse to fine).
REFINEMENT_FACTOR = 10
#: The largest grid the NLP is built for: 18,000 steps (a 5 h transfer on a 1 s grid) take about a
#: minute and 0.3 GB here (coarse to fine); beyond this a coarser control step is the answer, not a longer wait.
MAX_STEPS = 20_000
#: The returned history's necessary conditions hold to these (checked before it is returned): the
#: primer's side of 1 on every step, and the burn directions along the primer.
NECESSARY_CONDITION_TOLERANCE = 1e-6
DIRECTION_TOLERANCE_RAD = 1e-6
#: IPOPT statuses that mean it stopped before any verdict (time or iterations spent).
_UNDECIDED_STATUSES = {"Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_Iterations_Exceeded"}
#: The default wall-time limit of one solve, s (``time_limit``): the longest solve measured here,
#: 2.5 revolutions on 1,506 steps, takes ~4 minutes on this project's 2-core machine (docs/floor.md).
DEFAULT_TIME_LIMIT_S = 1800.0
#: When the current solve must end (time.perf_counter() seconds), or None: set by solve_fuel_optimal.
_DEADLINE: contextvars.ContextVar = contextvars.ContextVar("fuel_optimal_deadline", default=None)
#: IPOPT statuses that mean the constraints could not be met.
_INFEASIBLE_STATUSES = {
    "Infeasible_Problem_Detected",
    "Restoration_Failed",
    "Error_In_Step_Computation",
}


class FuelOptimalError(ValueError):
    """The minimum-fuel problem could not be solved (solver failure or a result that misses)."""


class FuelOptimalUndecidedError(FuelOptimalError):
    """The solve ran out of its time limit (or IPOPT out of iterations deciding feasibility) with
    neither a floor nor a proof that none exists: no verdict on the request.

    Attributes:
        seconds: wall time spent, s.
    """

    seconds = None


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
            module docstring; shape (n, 2). None for a family member's floor read from the split's
            cache, which keeps the histories but not the multipliers (its conditions were checked
            when it was solved: ``stats``).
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
    primer: np.ndarray | None
    delta_v: float
    terminal_error: object
    burns: tuple[Burn, ...]
    switching_steps: np.ndarray
    stats: dict = field(default_factory=dict)
    from_cache: bool = False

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
    times = scenario.grid_to_final_time()
    substeps = np.array([substeps_for(d, scenario.max_integration_step) for d in np.diff(times)])
    return times, substeps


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
        primer=None if primer is None else np.asarray(primer, dtype=float),
        delta_v=float(np.sum(throttle * np.diff(times))) * u_max,
        terminal_error=scenario.terminal_error(states[-1]),
        burns=burns,
        switching_steps=switching,
        stats=stats,
        from_cache=from_cache,
    )


# -- the transcription ---------------------------------------------------------------------------
#: Decision variables per control step: the state at its start (4) and its two control variables.
STEP_VARIABLES = 6


def _energy_cost(c0, c1, _delta):
    """Minimum-energy cost of a step per unit weight: |a|^2 (Cartesian controls)."""
    return c0 * c0 + c1 * c1


def _fuel_cost(c0, _c1, _delta):
    """Minimum-fuel cost of a step per unit weight: the throttle s (throttle-angle controls)."""
    return c0


def _smoothed_fuel_cost(c0, c1, delta):
    """The smoothed fuel cost sqrt(|a|^2 + delta^2) - delta (Cartesian controls)."""
    return (c0 * c0 + c1 * c1 + delta * delta) ** 0.5 - delta


class _Transcription:
    """The multiple-shooting NLP of one scenario in CasADi (nondimensional).

    Decision vector, interleaved by step so that every constraint touches neighbouring entries:
    w = [x_0, c_0, x_1, c_1, ..., x_{n-1}, c_{n-1}, x_n], x_k the state at t_k (4) and c_k the two
    control variables of step k: the Cartesian thrust a_k = u_k / u_max (``polar=False``) or the
    throttle and angle (s_k, alpha_k), a_k = s_k (cos alpha_k, sin alpha_k) (``polar=True``).
    Constraints, per step: the defect x_{k+1} - RK4(x_k, a_k, dt_k) (4), then, where the thrust is
    Cartesian, |a_k|^2 <= 1 (``bounded=True``).

    Derivatives: each step's constraint Jacobian (4 or 5 x 6) and Hessian of the Lagrangian (6 x 6)
    are one small SX function, mapped over the steps and cast onto the NLP's block pattern, instead
    of CasADi's graph colouring over the whole expression graph. Same values (IPOPT takes the same
    iterates), and on Example 1 about 40 % less time per iteration.
    """

    def __init__(self, scenario: Scenario) -> None:
        import casadi as ca  # imported here: loading a cached solution needs no CasADi

        self.ca = ca
        self.scenario = scenario
        self.units = CanonicalUnits.for_scenario(scenario)
        self.times, self.substeps = _grid(scenario)
        self.n = n = self.times.size - 1
        self.dt = np.diff(self.times) / self.units.time
        # Cost weights: dt_k / dt_max, so a full step costs about 1 and the objective is the burn
        # time in steps. With weights summing to 1 instead, the switching margins of the apogee
        # kick (1e-5 relative) fall below IPOPT's dual tolerance and it stops short of the bounds.
        self.weights = self.dt / self.dt.max()
        self.u_max = scenario.thrust_limit / self.units.acceleration
        self.x0 = np.asarray(scenario.initial_state, dtype=float) / self.units.state
        self.xf = scenario.unwrapped_target() / self.units.state
        # Steps grouped by RK4 sub-step count (usually one group, or two when the shortened last
        # step needs fewer sub-steps); each group is evaluated by one mapped function.
        self.groups = [(int(m), np.flatnonzero(self.substeps == m)) for m in np.unique(self.substeps)]
        order = np.concatenate([idx for _, idx in self.groups])
        self._step_order = None if np.array_equal(order, np.arange(n)) else [int(i) for i in np.argsort(order)]

        self.W = ca.MX.sym("w", STEP_VARIABLES * n + 4)
        blocks = ca.reshape(self.W[:STEP_VARIABLES * n], STEP_VARIABLES, n)
        self.X = blocks[:4, :]  # x_0 .. x_{n-1}
        self.C = blocks[4:, :]
        self.x_final = self.W[STEP_VARIABLES * n:]
        self.X_next = ca.horzcat(blocks[:4, 1:], self.x_final)  # x_1 .. x_n
        x, a, h = ca.SX.sym("x", 4), ca.SX.sym("a", 2), ca.SX.sym("h")
        x_next = {m: self._rk4(x, a, h, m) for m, _ in self.groups}
        self._flow = {m: ca.Function(f"rk4_{m}", [x, a, h], [x_next[m]]) for m in x_next}
        self._state_jacobian = {m: ca.Function(f"rk4_{m}_dx", [x, a, h], [ca.jacobian(x_next[m], x)]) for m in x_next}
        self._thrust_jacobian = {m: ca.Function(f"rk4_{m}_da", [x, a, h], [ca.jacobian(x_next[m], a)]) for m in x_next}
        self._patterns: dict = {}

    def _rk4(self, x, a, h, m):
        """The environment's own step (``rk4_zoh``: m RK4 sub-steps of h/m, Eqs. 1-2) on CasADi
        symbols, nondimensional (mu = 1), under constant thrust u_max a."""
        return self.ca.vertcat(*rk4_zoh(x[0], x[1], x[2], x[3], self.u_max * a[0], self.u_max * a[1], h, m, 1.0))

    # -- the per-step functions and their assembly
    def _step_functions(self, m: int, polar: bool, cost, bounded: bool) -> dict:
        """The SX functions of one step with m RK4 sub-steps: its end state, the nonzeros of its
        constraint-Jacobian block (column by column) and of the upper triangle of its Hessian block."""
        ca = self.ca
        x, c, h, weight = ca.SX.sym("x", 4), ca.SX.sym("c", 2), ca.SX.sym("h"), ca.SX.sym("weight")
        lam, mu, sigma, delta = ca.SX.sym("lam", 4), ca.SX.sym("mu", int(bounded)), ca.SX.sym("sigma"), ca.SX.sym("delta")
        a = ca.vertcat(c[0] * ca.cos(c[1]), c[0] * ca.sin(c[1])) if polar else c
        x_next = self._rk4(x, a, h, m)
        xc = ca.vertcat(x, c)
        norm2 = ca.sumsqr(c)
        jacobian = -ca.jacobian(x_next, xc)
        columns = [jacobian[:, j] for j in range(STEP_VARIABLES)]
        if bounded:
            gradient = ca.gradient(norm2, c)
            columns[4] = ca.vertcat(columns[4], gradient[0])
            columns[5] = ca.vertcat(columns[5], gradient[1])
        # CasADi's Lagrangian: sigma f + lam_g^T g, with g = x_{k+1} - RK4(...) and |a|^2.
        lagrangian = sigma * weight * cost(c[0], c[1], delta) - ca.dot(lam, x_next)
        if bounded:
            lagrangian += mu[0] * norm2
        hessian = ca.hessian(lagrangian, xc)[0]
        upper = [hessian[i, j] for j in range(STEP_VARIABLES) for i in range(j + 1)]
        return {
            "step": ca.Function(f"step_{m}", [x, c, h], [x_next]),
            "jacobian": ca.Function(f"step_{m}_jac", [x, c, h], [ca.densify(ca.vertcat(*columns))]),
            "hessian": ca.Function(f"step_{m}_hess", [x, c, h, weight, lam, mu, sigma, delta],
                                   [ca.densify(ca.vertcat(*upper))]),
        }

    def _mapped(self, functions: dict, key: str, inputs: list) -> "object":
        """functions[m][key] evaluated on every step (inputs with n columns, or 1 to broadcast),
        one column per step in step order."""
        ca = self.ca
        parts = []
        for m, idx in self.groups:
            cols = [int(i) for i in idx]
            args = [value if value.shape[1] == 1 else value[:, cols] for value in inputs]
            parts.append(functions[m][key].map(len(cols))(*args))
        out = ca.horzcat(*parts)
        return out if self._step_order is None else out[:, self._step_order]

    def _jacobian_pattern(self, bounded: bool):
        """The Jacobian's variable part (the steps' -d RK4 / d(x, c) and d|a|^2 / dc blocks) and its
        constant part (+1 on x_{k+1} in each defect), as a Sparsity and a DM."""
        key = ("jacobian", bounded)
        if key not in self._patterns:
            ca, n = self.ca, self.n
            rows_per_step = 4 + int(bounded)
            steps = np.arange(n)
            block_rows, block_cols = [], []
            for j in range(STEP_VARIABLES):
                height = rows_per_step if j >= 4 else 4
                block_rows.append(np.arange(height))
                block_cols.append(np.full(height, j))
            block_rows, block_cols = np.concatenate(block_rows), np.concatenate(block_cols)
            rows = (steps[:, None] * rows_per_step + block_rows[None, :]).ravel()
            cols = (steps[:, None] * STEP_VARIABLES + block_cols[None, :]).ravel()
            shape = (rows_per_step * n, STEP_VARIABLES * n + 4)
            variable = ca.Sparsity.triplet(*shape, rows.tolist(), cols.tolist())
            id_rows = (steps[:, None] * rows_per_step + np.arange(4)[None, :]).ravel()
            id_cols = ((steps[:, None] + 1) * STEP_VARIABLES + np.arange(4)[None, :]).ravel()
            identity = ca.DM(ca.Sparsity.triplet(*shape, id_rows.tolist(), id_cols.tolist()), 1.0)
            self._patterns[key] = (variable, identity)
        return self._patterns[key]

    def _hessian_pattern(self):
        """The upper triangles of the n 6 x 6 diagonal blocks of the Hessian (x_n's block is zero)."""
        if "hessian" not in self._patterns:
            ca, n = self.ca, self.n
            upper_rows = np.array([i for j in range(STEP_VARIABLES) for i in range(j + 1)])
            upper_cols = np.array([j for j in range(STEP_VARIABLES) for _ in range(j + 1)])
            offsets = (np.arange(n) * STEP_VARIABLES)[:, None]
            size = STEP_VARIABLES * n + 4
            self._patterns["hessian"] = ca.Sparsity.triplet(
                size, size, (offsets + upper_rows).ravel().tolist(), (offsets + upper_cols).ravel().tolist())
        return self._patterns["hessian"]

    def nlp(self, *, polar: bool, cost, bounded: bool, objective=None) -> tuple[dict, dict]:
        """The NLP {x, p, f, g} of one stage and the nlpsol options that supply its derivatives.

        ``cost(c0, c1, delta)`` is the per-unit-weight cost of a step (delta the NLP's parameter
        ``p``, used by the smoothing stage); the objective is sum_k w_k cost. ``objective``, an MX
        expression of ``W``, replaces it; then CasADi differentiates it (no derivative options).
        """
        ca, n = self.ca, self.n
        delta = ca.MX.sym("delta")
        h_row, w_row = ca.DM(self.dt).T, ca.DM(self.weights).T
        functions = {m: self._step_functions(m, polar, cost, bounded) for m, _ in self.groups}
        rows = [self.X_next - self._mapped(functions, "step", [self.X, self.C, h_row])]
        if bounded:
            rows.append(ca.sum1(self.C**2))
        g = ca.vec(ca.vertcat(*rows))
        if objective is not None:
            return {"x": self.W, "p": delta, "f": objective, "g": g}, {}
        f = ca.sum2(w_row * cost(self.C[0, :], self.C[1, :], delta))
        variable, identity = self._jacobian_pattern(bounded)
        jac_nonzeros = self._mapped(functions, "jacobian", [self.X, self.C, h_row])
        jac_g = ca.Function("jac_g", [self.W, delta], [g, ca.sparsity_cast(ca.vec(jac_nonzeros), variable) + identity],
                            ["x", "p"], ["g", "jac_g_x"])
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        lam = ca.reshape(lam_g, 4 + int(bounded), n)
        mu = lam[4:, :] if bounded else ca.MX(0, 1)
        hess_nonzeros = self._mapped(functions, "hessian", [self.X, self.C, h_row, w_row, lam[:4, :], mu, lam_f, delta])
        hess_lag = ca.Function("hess_lag", [self.W, delta, lam_f, lam_g],
                               [ca.sparsity_cast(ca.vec(hess_nonzeros), self._hessian_pattern())],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        return {"x": self.W, "p": delta, "f": f, "g": g}, {"jac_g": jac_g, "hess_lag": hess_lag}

    # -- vectors in and out of the NLP's layout
    def pack(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """w from the states (n + 1, 4) and the control variables (n, 2)."""
        table = np.zeros((self.n + 1, STEP_VARIABLES))
        table[:, :4] = states
        table[:-1, 4:] = controls
        return table.ravel()[:STEP_VARIABLES * self.n + 4]

    def unpack(self, w) -> tuple[np.ndarray, np.ndarray]:
        """The states (n + 1, 4) and the control variables (n, 2) of w."""
        table = np.concatenate([np.asarray(w, dtype=float).ravel(), np.zeros(2)]).reshape(self.n + 1, STEP_VARIABLES)
        return table[:, :4].copy(), table[:-1, 4:].copy()

    def variable_bounds(self, control_lower, control_upper, final: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """lbx, ubx: x_0 fixed, the enforced final components fixed (if ``final``), the control
        variables within the given bounds (each broadcast to (n, 2))."""
        n = self.n
        lower = np.full((n + 1, STEP_VARIABLES), -np.inf)
        upper = np.full((n + 1, STEP_VARIABLES), np.inf)
        lower[:-1, 4:] = np.broadcast_to(control_lower, (n, 2))
        upper[:-1, 4:] = np.broadcast_to(control_upper, (n, 2))
        lower[0, :4] = upper[0, :4] = self.x0
        for i, keep in enumerate(self.scenario.enforced):
            if keep and final:
                lower[n, i] = upper[n, i] = self.xf[i]
        size = STEP_VARIABLES * n + 4
        return lower.ravel()[:size], upper.ravel()[:size]

    def constraint_bounds(self, bounded: bool) -> tuple[np.ndarray, np.ndarray]:
        """lbg, ubg: the defects zero; |a_k|^2 <= 1 where ``bounded``."""
        if not bounded:
            return np.zeros(4 * self.n), np.zeros(4 * self.n)
        return (np.tile([0.0, 0.0, 0.0, 0.0, -np.inf], self.n), np.tile([0.0, 0.0, 0.0, 0.0, 1.0], self.n))

    def defect_multipliers(self, lam_g, bounded: bool) -> np.ndarray:
        """The defect multipliers lambda_k, shape (n, 4), from an NLP's lam_g."""
        return np.asarray(lam_g, dtype=float).reshape(self.n, 4 + int(bounded))[:, :4].copy()

    def initial_states(self) -> np.ndarray:
        """The states of the initial guess, (n + 1, 4): the scenario's reference arc at the grid times."""
        guess = self.scenario.reference_trajectory.state(self.times) / self.units.state
        guess[0] = self.x0
        return guess

    def _per_step(self, functions: dict, steps: np.ndarray, states: np.ndarray, thrust: np.ndarray) -> list:
        """functions[m] evaluated numerically on the given steps (grouped by sub-step count):
        [(positions in ``steps``, the mapped output as an array)]."""
        out = []
        for m, _ in self.groups:
            where = np.flatnonzero(self.substeps[steps] == m)
            if where.size:
                idx = steps[where]
                value = functions[m].map(idx.size)(states[where].T, thrust[where].T, self.dt[idx][None, :])
                out.append((where, np.array(value)))
        return out

    def flow_from_nodes(self, node_states: np.ndarray, coarse_of: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """States (n + 1, 4) flown step by step under ``thrust`` (n, 2) from the states of a coarse
        grid's nodes (``node_states``, one per coarse node), fine step k lying in coarse step
        ``coarse_of[k]``: each coarse step's first fine state is its node's, the last state the
        coarse final state."""
        n = self.n
        first = np.r_[True, coarse_of[1:] != coarse_of[:-1]]
        first_steps = np.flatnonzero(first)
        offset = np.arange(n) - first_steps[coarse_of]
        states = np.empty((n + 1, 4))
        states[first_steps] = node_states[coarse_of[first_steps]]
        states[n] = node_states[-1]
        starts_node = np.r_[first, True]
        for q in range(int(offset.max()) + 1):
            steps = np.flatnonzero(offset == q)
            for where, value in self._per_step(self._flow, steps, states[steps], thrust[steps]):
                targets = steps[where] + 1
                keep = ~starts_node[targets]
                states[targets[keep]] = value.T[keep]
        return states

    def adjoint_recursion(self, states: np.ndarray, thrust: np.ndarray, lam_last: np.ndarray) -> np.ndarray:
        """Defect multipliers (n, 4) from lambda_{n-1} by the discrete adjoint recursion
        lambda_{k-1} = (d RK4_k / d x_k)^T lambda_k (stationarity in each free state x_k)."""
        n = self.n
        steps = np.arange(n)
        jac = np.empty((n, 4, 4))
        for where, value in self._per_step(self._state_jacobian, steps, states[:-1], thrust):
            jac[where] = value.reshape(4, where.size, 4).transpose(1, 0, 2)
        lam = np.empty((n, 4))
        lam[-1] = lam_last
        for k in range(n - 1, 0, -1):
            lam[k - 1] = jac[k].T @ lam[k]
        return lam

    def primer(self, states: np.ndarray, thrust: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """The discrete primer p_k = (dX_{k+1}/da_k)^T lambda_k / w_k, shape (n, 2).

        CasADi's Lagrangian is f + lam_g^T g with g_k = X_{k+1} - RK4(X_k, a_k), so stationarity
        in a_k reads w_k d|a_k|/da_k = (dRK4/da_k)^T lambda_k: the right side over w_k is what a
        burn aligns with and what must exceed 1 in magnitude for a full-throttle step.
        """
        out = np.empty((self.n, 2))
        for m, idx in self.groups:
            jac = self._thrust_jacobian[m].map(idx.size)(states[idx].T, thrust[idx].T, self.dt[idx][None, :])
            jac = np.array(jac).reshape(4, idx.size, 2)  # map() puts the 4 x 2 blocks side by side
            out[idx] = np.einsum("ikj,ki->kj", jac, lam[idx]) / self.weights[idx][:, None]
        return out


def _ipopt_options(tol: float, max_iter: int, verbose: bool) -> dict:
    return {
        "print_time": False,
        # IPOPT backtracks from a trial point where the dynamics evaluate to NaN (r <= 0 on a
        # coarse grid's first iterations); CasADi's warning about each such evaluation is noise.
        "show_eval_warnings": bool(verbose),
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
    """The error for an IPOPT stage that returned ``status`` without success (out of time or
    iterations: :class:`FuelOptimalUndecidedError`)."""
    if status in _UNDECIDED_STATUSES:
        return _undecided(tx.scenario, f"IPOPT, {stage}, returned {status}")
    return FuelOptimalError(f"fuel-optimal solver failed for {tx.scenario.name!r}: IPOPT, {stage}, returned {status}")


def _undecided(scenario: Scenario, why: str) -> FuelOptimalUndecidedError:
    deadline = _DEADLINE.get()
    spent = None if deadline is None else time.perf_counter() - deadline[0]
    limit = "" if deadline is None else f" (time_limit {deadline[1] - deadline[0]:g} s, {spent:.1f} s spent)"
    error = FuelOptimalUndecidedError(
        f"no verdict on {scenario.name!r}{limit}: {why}; neither a floor nor a proof of infeasibility was "
        "found (a longer time_limit, or a request further from the edge of feasibility)")
    error.seconds = spent
    return error


def _check_deadline(scenario: Scenario) -> None:
    """Raise FuelOptimalUndecidedError once the solve's time limit has passed."""
    deadline = _DEADLINE.get()
    if deadline is not None and time.perf_counter() > deadline[1]:
        raise _undecided(scenario, "the time limit passed")


def _wall_time_option() -> dict:
    """IPOPT's ``max_wall_time`` set to what is left of the solve's time limit (at least 1 s), or
    nothing outside a solve."""
    deadline = _DEADLINE.get()
    return {} if deadline is None else {"ipopt.max_wall_time": max(1.0, deadline[1] - time.perf_counter())}


def _stage_stats(solver, seconds: float) -> dict:
    stats = solver.stats()
    return {"status": stats["return_status"], "iterations": int(stats["iter_count"]),
            "seconds": round(seconds, 3), "success": bool(stats["success"])}


def _solve_options(*, tol: float = 1e-10, max_iter: int = 3000, verbose: bool = False,
                   progress: bool | None = None, time_limit: float = DEFAULT_TIME_LIMIT_S, **unknown) -> None:
    """Raise :class:`FuelOptimalError` unless these are options :func:`solve_fuel_optimal` takes."""
    if unknown:
        raise FuelOptimalError(f"unknown option(s) {sorted(unknown)}; allowed: tol, max_iter, verbose, progress, "
                               "time_limit")
    if (isinstance(time_limit, (bool, np.bool_)) or not isinstance(time_limit, numbers.Real) or not math.isfinite(time_limit)
            or not 0.0 < time_limit <= 1e6):
        raise FuelOptimalError(f"time_limit must be a number of seconds in (0, 1e6], got {describe(time_limit)}")
    # Python or NumPy numbers alike (np.float32 tolerances, np.int64 iteration counts).
    if isinstance(tol, (bool, np.bool_)) or not isinstance(tol, numbers.Real) or not (0.0 < tol < 1.0):
        raise FuelOptimalError(f"tol must be a number in (0, 1) (IPOPT's tolerance), got {describe(tol)}")
    if (isinstance(max_iter, (bool, np.bool_)) or not isinstance(max_iter, numbers.Integral)
            or not 1 <= max_iter <= 10**6):
        raise FuelOptimalError(f"max_iter must be a whole number in [1, 1000000], got {describe(max_iter)}")
    if not isinstance(verbose, bool):
        raise FuelOptimalError(f"verbose must be True or False, got {verbose!r}")
    if progress is not None and not isinstance(progress, bool):
        raise FuelOptimalError(f"progress must be True, False or None, got {progress!r}")


def solve_fuel_optimal(
    scenario: Scenario, *, tol: float = 1e-10, max_iter: int = 3000, verbose: bool = False,
    progress: bool | None = None, time_limit: float = DEFAULT_TIME_LIMIT_S,
) -> FuelOptimalSolution:
    """Solve the thrust-bounded minimum-fuel problem of ``scenario`` from scratch.

    Grids of up to DIRECT_STEPS steps are solved directly (:func:`_solve_direct`): the
    minimum-energy stage (the feasibility test), then the throttle-angle start and (on grids of
    up to BOTH_STARTS_STEPS steps, or when the first fails) the smoothing continuation, each
    polished to an exact bang-off-bang history and checked; the cheaper is returned and the two
    are compared in ``stats["stages"]["starts"]``. Longer grids are solved
    coarse to fine (:func:`_solve_refined`): the grid REFINEMENT_FACTOR times coarser first
    (recursively), its solution carried onto the fine grid and polished there; if that fails the
    direct solve runs on the fine grid. Every result passes :func:`_check_necessary_conditions`
    and a flight through the environment's integrator.

    Args:
        scenario: the transfer: its grid (``step_end_times`` up to t_f, RK4 sub-steps no longer
            than ``max_integration_step``), thrust bound, t_f and enforced final conditions.
        tol: IPOPT's tolerance on the nondimensional NLP (each stage).
        max_iter: IPOPT's iteration limit (each stage).
        verbose: print IPOPT's iteration logs.
        progress: print one line per stage to standard error: always (True), never (False), or
            (None, the default) once the solve has taken longer than PROGRESS_AFTER_S.
        time_limit: wall time the whole solve may take, s (default DEFAULT_TIME_LIMIT_S); each
            IPOPT call gets what is left of it.

    Returns:
        The solution, with its states flown through the environment's integrator and the figures
        of the necessary-condition check in ``stats["necessary_conditions"]``.

    Raises:
        FuelOptimalInfeasibleError: when no control within the bound meets the final conditions
            (the minimum-energy stage is infeasible); the message and ``least_miss`` carry the
            smallest terminal miss the bound can reach.
        FuelOptimalUndecidedError: when the time limit passes (or IPOPT runs out of iterations)
            before either verdict.
        FuelOptimalError: when IPOPT fails otherwise, the result violates the necessary
            conditions beyond their tolerances, or the flown result misses the success criterion.
    """
    scenario = _one_scenario(scenario)
    _solve_options(tol=tol, max_iter=max_iter, verbose=verbose, progress=progress, time_limit=time_limit)
    n_steps = scenario.grid_to_final_time().size - 1
    if n_steps > MAX_STEPS:
        raise FuelOptimalError(
            f"the floor of {scenario.name!r} would have {n_steps} control steps up to t_f; this solver "
            f"handles at most {MAX_STEPS} (t_f / control_step = {scenario.t_f:g} s / {scenario.control_step:g} s): "
            "use a longer control step"
        )
    started = time.perf_counter()
    log = _progress_printer(scenario, started, progress)
    token = _DEADLINE.set((started, started + float(time_limit)))
    try:
        solved = _solve(scenario, _ipopt_options(float(tol), int(max_iter), verbose), log)
    finally:
        _DEADLINE.reset(token)
    tx = solved.tx
    throttle = np.clip(solved.throttle, 0.0, 1.0)
    primer = tx.primer(solved.states, _polar_thrust(throttle, solved.angle), solved.lam)
    conditions = solved.conditions
    stats = {
        "method": "direct multiple shooting on the environment grid (ZOH, the env's RK4), CasADi + IPOPT",
        "solver": "ipopt",
        "casadi_version": tx.ca.__version__,
        "n_steps": tx.n,
        "stages": solved.stages,
        "solve_seconds": round(time.perf_counter() - started, 3),
        "necessary_conditions": conditions,
        "primer_violation": conditions["primer_violation"],
        "primer_direction_error_rad": conditions["direction_error_rad"],
        "max_defect": solved.max_defect,
    }
    solution = _assemble(scenario, tx.times, throttle, solved.angle, primer, stats, from_cache=False)
    if not solution.terminal_error.success:
        err = solution.terminal_error
        raise FuelOptimalError(
            f"fuel-optimal history for {scenario.name!r} misses the target when flown through the "
            f"environment's integrator ({err.position_km:.3g} km, {err.velocity_km_s * 1e3:.3g} m/s)"
        )
    log(f"done: delta-V {solution.delta_v:.6f} km/s, {len(solution.burns)} burns")
    return solution


@dataclass
class _Solved:
    """A polished, checked optimum on one grid (nondimensional states, defect multipliers)."""

    tx: "_Transcription"
    states: np.ndarray
    throttle: np.ndarray
    angle: np.ndarray
    lam: np.ndarray
    conditions: dict
    max_defect: float
    stages: dict

    @property
    def burn_time(self) -> float:
        """sum throttle x dt (s): the delta-V over u_max, what the starts are compared by."""
        return float(np.sum(np.clip(self.throttle, 0.0, 1.0) * np.diff(self.tx.times)))


def _solve(scenario: Scenario, options: dict, log) -> _Solved:
    """The floor of one scenario on its own grid: coarse to fine above DIRECT_STEPS, else direct."""
    tx = _Transcription(scenario)
    if tx.n <= DIRECT_STEPS:
        return _solve_direct(tx, options, log)
    try:
        return _solve_refined(tx, options, log)
    except FuelOptimalUndecidedError:
        raise
    except FuelOptimalError as exc:
        # An infeasible coarse grid does not make the fine one infeasible (it has more freedom),
        # and a failed refinement is no verdict either: the direct solve decides.
        log(f"coarse-to-fine failed ({exc}); solving the {tx.n}-step grid directly")
        solved = _solve_direct(tx, options, log)
        solved.stages["refinement_failed"] = str(exc)
        return solved


def _solve_direct(tx: "_Transcription", options: dict, log) -> _Solved:
    """Minimum energy, then the starts, each polished and checked; the cheaper is kept.

    The second start (smoothing continuation) runs when the first fails, and on grids of up to
    BOTH_STARTS_STEPS steps also when it succeeds, so that two independent local searches are
    compared: their relative difference in delta-V is ``stages["starts"]["relative_difference"]``.
    """
    stages: dict = {}
    energy = _energy_stage(tx, options, stages)
    log(f"{tx.n} steps: minimum energy: {stages['energy']['status']} ({stages['energy']['iterations']} it)")
    found: dict[str, _Solved] = {}
    failures: dict[str, str] = {}
    for start in ("throttle_angle", "smoothing"):
        if start == "smoothing" and found and tx.n > BOTH_STARTS_STEPS:
            break
        start_stages = dict(energy=stages["energy"])
        try:
            if start == "throttle_angle":
                states, a, lam = _throttle_angle_stage(tx, options, start_stages, *energy)
            else:
                states, a, lam = _smoothing_stage(tx, options, start_stages, *energy)
            states, throttle, angle, lam, max_defect = _polish_stage(tx, options, start_stages, states, a, lam)
            conditions = _check_necessary_conditions(tx, states, throttle, angle, lam)
        except FuelOptimalUndecidedError:
            raise
        except FuelOptimalError as exc:
            failures[start] = str(exc)
            log(f"{tx.n} steps: {start} start failed ({exc})")
            continue
        found[start] = _Solved(tx, states, throttle, angle, lam, conditions, max_defect, start_stages)
        log(f"{tx.n} steps: {start} start: delta-V / u_max {found[start].burn_time:.6f} s "
            f"({sum(v['iterations'] for v in start_stages.values())} it)")
    if not found:
        raise FuelOptimalError(f"both starts failed for {tx.scenario.name!r}: " +
                               "; ".join(f"{k}: {v}" for k, v in failures.items()))
    best_name = min(found, key=lambda k: found[k].burn_time)
    best = found[best_name]
    starts = {"kept": best_name, "failed": failures,
              "burn_time_s": {k: v.burn_time for k, v in found.items()}}
    if len(found) == 2:
        times = list(starts["burn_time_s"].values())
        starts["relative_difference"] = abs(times[0] - times[1]) / min(times)
        starts["disagree"] = starts["relative_difference"] > STARTS_AGREE
        if starts["disagree"]:
            # Two local optima of the nonconvex problem: the cheaper is kept, and it is said.
            print(f"[fuel_optimal {tx.scenario.name}] the two starts found different optima: delta-V / u_max "
                  + ", ".join(f"{k} {v:.6f} s" for k, v in starts["burn_time_s"].items())
                  + f" (relative difference {starts['relative_difference']:.2e}); keeping {best_name}",
                  file=sys.stderr, flush=True)
    best.stages = dict(best.stages, starts=starts)
    if "throttle_angle" in failures:
        best.stages["first_start_failed"] = failures["throttle_angle"]
    return best


def _coarse_scenario(scenario: Scenario) -> Scenario:
    """The scenario on a grid REFINEMENT_FACTOR times coarser, whose nodes are nodes of the fine one.

    Its RK4 sub-steps are no longer than the fine ones or 1/1000 of the initial circular period,
    whichever is longer (and no longer than its control step): an accurate start is all the
    coarse grid must give, the fine grid's own polish decides the result.
    """
    coarse_step = scenario.control_step * REFINEMENT_FACTOR
    r0 = float(scenario.initial_state[0])
    period = 2.0 * math.pi * math.sqrt(min(r0, float(scenario.target_state[0])) ** 3 / scenario.mu)
    sub_step = min(coarse_step, max(scenario.max_integration_step, period / 1000.0))
    return scenario.replace(name=f"{scenario.name} (coarse x{REFINEMENT_FACTOR})", control_step=coarse_step,
                            max_integration_step=sub_step)


def _solve_refined(tx: "_Transcription", options: dict, log) -> _Solved:
    """Coarse to fine: the coarse grid's optimum carried onto this grid, then polished here.

    Each fine step takes its coarse step's throttle and angle; the states are flown from the
    coarse nodes; the defect multipliers come from the discrete adjoint recursion
    lambda_{k-1} = (d RK4_k / d x_k)^T lambda_k started from REFINEMENT_FACTOR x the coarse
    terminal multiplier (the fine cost counts each coarse step's burn in fine steps). Fine steps
    within one coarse step of a switch start free, so each switch can move there.
    """
    coarse = _solve(_coarse_scenario(tx.scenario), options, log)
    ctx = coarse.tx
    factor = REFINEMENT_FACTOR
    n = tx.n
    coarse_of = np.arange(n) // factor
    if coarse_of[-1] != ctx.n - 1 or not np.allclose(ctx.times[coarse_of], tx.times[coarse_of * factor]):
        raise FuelOptimalError(f"the coarse grid of {tx.scenario.name!r} does not nest in its grid")
    throttle = np.clip(coarse.throttle, 0.0, 1.0)[coarse_of]
    angle = coarse.angle[coarse_of]
    a = _polar_thrust(throttle, angle)
    states = tx.flow_from_nodes(coarse.states * ctx.units.state / tx.units.state, coarse_of, a)
    lam = tx.adjoint_recursion(states, a, factor * coarse.lam[-1])
    on = coarse.throttle > 0.0
    near_switch = (coarse.throttle > 0.0) & (coarse.throttle < 1.0)
    near_switch[1:] |= on[1:] != on[:-1]
    near_switch[:-1] |= on[1:] != on[:-1]
    window = near_switch.copy()
    window[1:] |= near_switch[:-1]
    window[:-1] |= near_switch[1:]
    stages = {"coarse": {"n_steps": ctx.n, "burn_time_s": coarse.burn_time, "stages": coarse.stages}}
    states, throttle, angle, lam, max_defect = _polish_stage(tx, options, stages, states, a, lam, free=window[coarse_of])
    conditions = _check_necessary_conditions(tx, states, throttle, angle, lam)
    solved = _Solved(tx, states, throttle, angle, lam, conditions, max_defect, stages)
    log(f"{tx.n} steps: refined from {ctx.n}: delta-V / u_max {solved.burn_time:.6f} s "
        f"({stages['polish']['iterations']} it)")
    return solved


def _one_scenario(scenario) -> Scenario:
    """A Scenario (or the registered one of an id); a family or anything else is a clear error."""
    from orbit_env import get_scenario

    resolved = get_scenario(scenario)
    if not isinstance(resolved, Scenario):
        raise FuelOptimalError(f"the floor is solved for one Scenario at a time, not the family {resolved.name!r}: "
                               "pass one of its members (family.member('test', i))")
    return resolved


def _progress_printer(scenario: Scenario, started: float, progress: bool | None):
    """A log function: prints with progress=True, never with False, with None once the solve has
    run for PROGRESS_AFTER_S (a short solve stays silent, a long one says where it is)."""
    def log(message: str) -> None:
        elapsed = time.perf_counter() - started
        if progress or (progress is None and elapsed >= PROGRESS_AFTER_S):
            print(f"[fuel_optimal {scenario.name}, {elapsed:6.1f} s] {message}", file=sys.stderr, flush=True)
    return log


def _polar_thrust(throttle: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Nondimensional thrust a = s (cos alpha, sin alpha), shape (n, 2)."""
    return np.stack([throttle * np.cos(angle), throttle * np.sin(angle)], axis=-1)


def _polar_controls(a: np.ndarray) -> np.ndarray:
    """Throttle and angle (n, 2) of the Cartesian thrust a (n, 2)."""
    return np.stack([np.hypot(a[:, 0], a[:, 1]), np.arctan2(a[:, 1], a[:, 0])], axis=-1)


def _solver(tx: "_Transcription", name: str, options: dict, *, polar: bool, cost, bounded: bool):
    """An IPOPT solver of one stage's NLP, with the transcription's own derivatives."""
    _check_deadline(tx.scenario)
    problem, derivatives = tx.nlp(polar=polar, cost=cost, bounded=bounded)
    return tx.ca.nlpsol(name, "ipopt", problem, dict(options, **derivatives, **_wall_time_option()))


def _energy_stage(tx: "_Transcription", options: dict, stages: dict) -> tuple[np.ndarray, np.ndarray]:
    """Stage 1: minimum energy sum w |a|^2 under |a| <= 1, from the reference arc: the feasibility test.

    Returns the states (n + 1, 4) and a (n, 2). Raises :class:`FuelOptimalInfeasibleError` with the
    least reachable miss when IPOPT finds the constraints cannot be met.
    """
    solver = _solver(tx, "fuel_optimal_energy", options, polar=False, cost=_energy_cost, bounded=True)
    lbx, ubx = tx.variable_bounds(-1.0, 1.0)
    lbg, ubg = tx.constraint_bounds(bounded=True)
    t0 = time.perf_counter()
    result = solver(x0=tx.pack(tx.initial_states(), np.zeros((tx.n, 2))), p=0.0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stages["energy"] = _stage_stats(solver, time.perf_counter() - t0)
    if not stages["energy"]["success"]:
        status = stages["energy"]["status"]
        if status in _INFEASIBLE_STATUSES:
            raise _infeasible_error(tx, options, status)
        raise _stage_failed(tx, "minimum-energy (feasibility) stage", status)
    return tx.unpack(result["x"])


def _throttle_angle_stage(tx: "_Transcription", options: dict, stages: dict, states: np.ndarray,
                          a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2 (first start): minimum fuel sum w s with a = s (cos alpha, sin alpha), from stage 1.

    Throttle and angle make |u| = u_max s smooth and leave only simple bounds, so the constraint
    qualification holds at coasting steps (the epigraph form |a| <= s loses it at a = 0). Its
    weakness: at s = 0 the angle drops out, so a step can stop there with its direction pointing
    away from a primer longer than 1 (a stationary point of this form that is none of the
    problem's); the polish turns such steps onto the primer. Returns the states, a and the
    defect multipliers (n, 4).
    """
    solver = _solver(tx, "fuel_optimal_fuel", options, polar=True, cost=_fuel_cost, bounded=False)
    lbx, ubx = tx.variable_bounds([0.0, -np.inf], [1.0, np.inf])
    t0 = time.perf_counter()
    result = solver(x0=tx.pack(states, _polar_controls(a)), p=0.0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    stages["fuel"] = _stage_stats(solver, time.perf_counter() - t0)
    if not stages["fuel"]["success"]:
        raise _stage_failed(tx, "minimum-fuel stage", stages["fuel"]["status"])
    states, controls = tx.unpack(result["x"])
    return states, _polar_thrust(controls[:, 0], controls[:, 1]), tx.defect_multipliers(result["lam_g"], False)


def _smoothing_stage(tx: "_Transcription", options: dict, stages: dict, states: np.ndarray,
                     a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2: continuation on sum w (sqrt(|a|^2 + delta^2) - delta), delta -> SMOOTHING[-1].

    The smoothed cost is convex and smooth in each a_k, so the thrust stays in Cartesian
    components and no step can stall at a = 0 with a direction pointing away from the primer
    (the spurious stationary point of the throttle-angle form that made the old polish cycle).
    Its stationarity reads a_k / sqrt(|a_k|^2 + delta^2) = p_k: on coasts the small a_k points
    along the primer, so the polish starts with the right directions. Returns the states, a and
    the defect multipliers (n, 4).
    """
    warm = dict(options, **{"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                            "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9})
    solver = _solver(tx, "fuel_optimal_smoothing", warm, polar=False, cost=_smoothed_fuel_cost, bounded=True)
    lbx, ubx = tx.variable_bounds(-1.0, 1.0)
    lbg, ubg = tx.constraint_bounds(bounded=True)
    w = tx.pack(states, a)
    lam_g = lam_x = None
    steps = []
    t0 = time.perf_counter()
    for value in SMOOTHING:
        extra = {} if lam_g is None else {"lam_g0": lam_g, "lam_x0": lam_x}
        result = solver(x0=w, p=value, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **extra)
        step = _stage_stats(solver, 0.0)
        steps.append({"delta": value, "status": step["status"], "iterations": step["iterations"]})
        if not step["success"]:
            raise _stage_failed(tx, f"smoothing continuation at delta = {value:g}", step["status"])
        w = np.array(result["x"]).ravel()
        lam_g = np.array(result["lam_g"]).ravel()
        lam_x = np.array(result["lam_x"]).ravel()
    stages["smoothing"] = {"status": steps[-1]["status"], "iterations": sum(s["iterations"] for s in steps),
                           "seconds": round(time.perf_counter() - t0, 3), "success": True, "steps": steps}
    states, a = tx.unpack(w)
    # The defect multipliers of the smoothed problem are those of the fuel problem's polish
    # start; the |a|^2 <= 1 ones have no counterpart there and are dropped.
    return states, a, tx.defect_multipliers(lam_g, True)


def _polish_stage(tx: "_Transcription", options: dict, stages: dict, states: np.ndarray,
                  a: np.ndarray, lam: np.ndarray, free: np.ndarray | None = None):
    """Stage 3: throttle-angle form, throttles near a bound fixed on it, violators freed.

    Throttles the previous stage left within SNAP of 0 or 1 are fixed on that bound (and the
    angles of coasting steps fixed), the rest re-solved. After each round the discrete primer
    checks every fixed step: a coasting step with |p| > 1 is freed with its angle turned onto p
    and a throttle to start from (so that the descent direction is open to IPOPT), a
    full-throttle step with p . d < 1 is freed likewise; free steps that ended on a bound are
    fixed there. ``free`` (a mask of steps) leaves steps free in the first round whatever their
    throttle, so that switches can move there (the coarse-to-fine start's windows); after it they
    are fixed by SNAP like the others. Returns the states, throttle, angle, defect multipliers
    (n, 4) and the largest defect of IPOPT's last iterate.
    """
    polish_options = dict(options, **{"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-9,
                                      "ipopt.warm_start_bound_push": 1e-12,
                                      "ipopt.warm_start_mult_bound_push": 1e-12})
    polish = _solver(tx, "fuel_optimal_polish", polish_options, polar=True, cost=_fuel_cost, bounded=False)
    throttle, angle = _polar_controls(a).T
    fixed_off = throttle < SNAP
    fixed_on = throttle > 1.0 - SNAP
    window = free
    if window is not None:
        fixed_off &= ~window
        fixed_on &= ~window
    rounds = []
    for _ in range(MAX_POLISH_ROUNDS):
        _check_deadline(tx.scenario)
        s0 = np.where(fixed_off, 0.0, np.where(fixed_on, 1.0, throttle))
        # A coasting step's angle does not enter the problem: fix it too (its Hessian is zero).
        lbx, ubx = tx.variable_bounds(np.stack([np.where(fixed_on, 1.0, 0.0), np.where(fixed_off, angle, -np.inf)], axis=-1),
                                      np.stack([np.where(fixed_off, 0.0, 1.0), np.where(fixed_off, angle, np.inf)], axis=-1))
        t0 = time.perf_counter()
        result = polish(x0=tx.pack(states, np.stack([s0, angle], axis=-1)), p=0.0, lbx=lbx, ubx=ubx,
                        lbg=0.0, ubg=0.0, lam_g0=lam.ravel())
        round_stats = _stage_stats(polish, time.perf_counter() - t0)
        rounds.append(round_stats)
        if not round_stats["success"]:
            raise _stage_failed(tx, f"polish round {len(rounds)}", round_stats["status"])
        states, controls = tx.unpack(result["x"])
        lam = tx.defect_multipliers(result["lam_g"], False)
        throttle = np.clip(controls[:, 0], 0.0, 1.0)
        angle = controls[:, 1].copy()
        if window is not None:
            # The window was free so that its switches could move; its steps now within SNAP of
            # a bound are fixed there, as after a start, and the next round checks them all.
            fixed_off |= window & (throttle < SNAP)
            fixed_on |= window & (throttle > 1.0 - SNAP)
            window = None
            continue
        primer, magnitude, along, bad_off, bad_on = _violators(tx, states, throttle, angle, lam, fixed_off, fixed_on)
        if not (bad_off.any() or bad_on.any()):
            break
        worst = max(float(np.max(magnitude[bad_off] - 1.0, initial=0.0)), float(np.max(1.0 - along[bad_on], initial=0.0)))
        if len(rounds) == MAX_POLISH_ROUNDS and worst <= NECESSARY_CONDITION_TOLERANCE:
            # Many revolutions make the optimum nearly degenerate (|p| within 1e-6 of 1 over whole
            # arcs, burns movable between revolutions): the last violators are inside the
            # acceptance tolerance of the necessary-condition check that follows, which judges them.
            break
        # Freed steps restart along their primer, away from the bound they were held on, and stay
        # free: fixing them again as soon as they touch a bound makes the switching structure
        # oscillate by a step or two per round instead of settling.
        freed = bad_off | bad_on
        angle[freed] = np.arctan2(primer[freed, 1], primer[freed, 0])
        throttle[bad_off] = FREED_THROTTLE
        throttle[bad_on] = 1.0 - FREED_THROTTLE
        if len(rounds) >= WIDEN_AFTER_ROUNDS:
            # Switches that keep moving a step or two per round (many revolutions: the primer
            # within 1e-5 of 1 over whole arcs) get room: the steps around each violator are
            # freed too, from where they are, the window doubling each round.
            width = min(2 ** (len(rounds) - WIDEN_AFTER_ROUNDS + 1), MAX_WIDENING)
            freed = np.convolve(freed.astype(float), np.ones(2 * width + 1), mode="same") > 0.5
        fixed_off &= ~freed
        fixed_on &= ~freed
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
    throttle = controls[:, 0]
    throttle = np.where(throttle < SETTLED, 0.0, np.where(throttle > 1.0 - SETTLED, 1.0, throttle))
    stages["polish"] = {"status": rounds[-1]["status"], "iterations": sum(r["iterations"] for r in rounds),
                        "seconds": round(sum(r["seconds"] for r in rounds), 3), "success": True,
                        "rounds": len(rounds)}
    max_defect = float(np.max(np.abs(np.array(result["g"]).ravel())))
    return states, throttle, controls[:, 1].copy(), lam, max_defect


def _violators(tx: "_Transcription", states, throttle, angle, lam, fixed_off, fixed_on):
    """The polish's check of one round: the primer, its magnitude, its component along each step's
    direction, and the steps that violate the discrete necessary conditions (fixed coasting steps
    with |p| > 1, fixed full-throttle steps with p . d < 1, free steps stalled near s = 0 with
    |p| > 1), as boolean masks."""
    primer = tx.primer(states, _polar_thrust(throttle, angle), lam)
    magnitude = np.hypot(primer[:, 0], primer[:, 1])
    along = primer[:, 0] * np.cos(angle) + primer[:, 1] * np.sin(angle)
    # Coasting needs |p| <= 1; a full-throttle step p . d >= 1 (its angle is optimized, so
    # p . d = |p| there); a free step |p| = 1 where its throttle is interior.
    bad_off = fixed_off & (magnitude > 1.0 + PRIMER_TOLERANCE)
    bad_on = fixed_on & (along < 1.0 - PRIMER_TOLERANCE)
    # A free step can stall near s = 0 the same way (its angle barely enters the problem
    # there): it is restarted along its primer like a freed one.
    bad_off |= ~(fixed_off | fixed_on) & (throttle < SNAP) & (magnitude > 1.0 + PRIMER_TOLERANCE)
    return primer, magnitude, along, bad_off, bad_on


def _check_necessary_conditions(tx: "_Transcription", states: np.ndarray, throttle: np.ndarray,
                                angle: np.ndarray, lam: np.ndarray) -> dict:
    """The discrete Pontryagin conditions of the returned history, checked and reported.

    Coasting steps need |p| <= 1, full-throttle steps p . d >= 1, switching steps |p| = 1 (each to
    NECESSARY_CONDITION_TOLERANCE), and every thrusting step must point along p (its angle to p
    times its throttle within DIRECTION_TOLERANCE_RAD). Returns the largest violations; raises FuelOptimalError beyond them.
    """
    scenario = tx.scenario
    throttle = np.clip(throttle, 0.0, 1.0)
    primer = tx.primer(states, _polar_thrust(throttle, angle), lam)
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
    ca, scenario = tx.ca, tx.scenario
    units = tx.units
    final = tx.x_final
    xf = tx.xf
    r_f = xf[0]
    # Each component's error in tolerance units (positions in km, velocities in km/s).
    pos_tol = scenario.position_tolerance / units.length
    vel_tol = scenario.velocity_tolerance / (units.length / units.time)
    terms = [(final[0] - xf[0]) / pos_tol, r_f * (final[1] - xf[1]) / pos_tol,
             (final[2] - xf[2]) / vel_tol, r_f * (final[3] - xf[3]) / vel_tol]
    miss = sum(term**2 for term, keep in zip(terms, scenario.enforced) if keep)
    problem, _ = tx.nlp(polar=False, cost=_energy_cost, bounded=True, objective=miss * 1e-6)
    solver = ca.nlpsol("fuel_optimal_least_miss", "ipopt", problem,
                       dict(options, **{"ipopt.tol": 1e-8}, **_wall_time_option()))
    lbx, ubx = tx.variable_bounds(-1.0, 1.0, final=False)
    lbg, ubg = tx.constraint_bounds(bounded=True)
    result = solver(x0=tx.pack(tx.initial_states(), np.zeros((tx.n, 2))), p=0.0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    _, a = tx.unpack(result["x"])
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
#: The fields ``scenario_key`` hashes, in this order (every field but the name and the
#: description; a test keeps the list complete): the order is the key's, not the dataclass's.
KEY_FIELDS = ("initial_state", "target_state", "t_f", "thrust_limit", "enforced", "reference", "overrun",
              "control_step", "max_integration_step", "position_tolerance", "velocity_tolerance", "mu")


def scenario_key(scenario: Scenario) -> str:
    """SHA-256 of every field of ``scenario`` except its name and description (exact floats)."""
    parts = [f"v{CACHE_VERSION}"]
    parts += [f"{name}={_exact(getattr(scenario, name))}" for name in KEY_FIELDS]
    return hashlib.sha256(";".join(parts).encode()).hexdigest()


def _exact(value) -> str:
    if isinstance(value, float):
        return value.hex()
    if isinstance(value, (tuple, list)):
        return "(" + ",".join(_exact(v) for v in value) + ")"
    return repr(value)


def _file_stem(name: str) -> str:
    """``name`` as part of a cache file's name: as it is when it is a short plain identifier (the
    registered ones), else a hash of it (a name may be any string: long, with separators, ...)."""
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", name):
        return name
    return "h" + hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:24]


def cache_path(scenario: Scenario) -> Path:
    """The data file of ``scenario``'s cached solution (named after the scenario: :func:`_file_stem`)."""
    return DATA_DIR / f"fuel_optimal_{_file_stem(scenario.name)}.npz"


def save_solution(solution: FuelOptimalSolution, path: Path | None = None) -> Path:
    """Write ``solution`` as a compressed .npz: the scenario key, throttle, angle, primer, stats."""
    if solution.primer is None:
        raise FuelOptimalError(f"the solution of {solution.scenario.name!r} has no primer (read from a family's "
                               "cache): solve it (solve_fuel_optimal) to save it as a scenario's own")
    from orbit_env.files import write_atomically

    path = Path(path) if path is not None else cache_path(solution.scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    fields = {f.name: getattr(solution.scenario, f.name) for f in dataclasses.fields(solution.scenario)}
    write_atomically(path, lambda fh: np.savez_compressed(
            fh,
            key=np.array(scenario_key(solution.scenario)),
            scenario=np.array(json.dumps(fields)),
            stats=np.array(json.dumps(solution.stats)),
            times=solution.times,
            throttle=solution.throttle,
            angle=solution.angle,
            primer=solution.primer,
        ), "the floor's cache file", FuelOptimalError)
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
    """The cached solution of ``scenario`` when one matches exactly, otherwise a fresh solve
    (``options``: :func:`solve_fuel_optimal`'s, checked whether or not the cache answers)."""
    scenario = _one_scenario(scenario)
    _solve_options(**options)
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
    return DATA_DIR / f"fuel_optimal_{_file_stem(family.name)}_{split}.npz"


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
    """What a family cache keeps of a solve's statistics (the two starts' agreement among them)."""
    if "stages" not in stats:
        # Already compact: a member loaded from the cache and saved again by a resumed run.
        return dict(stats)
    keep = ("solve_seconds", "primer_violation", "primer_direction_error_rad", "n_steps")
    out = {k: stats[k] for k in keep if k in stats}
    stages = stats.get("stages", {})
    out["first_start_failed"] = "first_start_failed" in stages
    starts = stages.get("starts")
    if starts is not None:
        out["start_kept"] = starts["kept"]
        out["starts_relative_difference"] = starts.get("relative_difference")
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
    return _assemble(scenario, times, cache["throttle"][lo:hi], cache["angle"][lo:hi], None,  # primer: not cached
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
            solutions.append(solve_fuel_optimal(scenario, progress=False))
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
    parser.add_argument("--fresh", action="store_true",
                        help="with --regenerate --family: solve every member again instead of keeping "
                             "the members already cached (an interrupted run resumes without it)")
    parser.add_argument("--verbose", action="store_true", help="print IPOPT's logs")
    args = parser.parse_args(argv)
    if args.fresh and not (args.regenerate and args.family):
        parser.error("--fresh needs --regenerate and --family")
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
            path, failures = regenerate_family(family, resume=not args.fresh)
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
