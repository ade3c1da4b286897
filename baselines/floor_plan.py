"""The minimum-fuel floor as a plan on a control grid, its sensitivities, and the method that tracks it.

:func:`floor_plan` holds the floor of :mod:`baselines.fuel_optimal` on a scenario's own control grid
(solved once per scenario per process: ~15 s for paper-leo on a 10 s grid, ~5 s for a family
member) with two linearizations about its trajectory, each by central differences of the
environment's own RK4 step:

* the **state sensitivity** d x(t_f) / d x(t_k): how a deviation now moves the arrival if the rest
  of the plan is flown. :meth:`FloorPlan.predicted_final_state` is that first-order prediction, the
  "plan miss" (the neighbouring-extremal view of guidance: Bryson & Ho, *Applied Optimal Control*,
  1975, ch. 6);
* the **control sensitivity** d x(t_f) / d u_k: how a change of step k's thrust moves the arrival.

From the two, :class:`FloorTrackingController` (the method ``floor_tracking``) flies the floor with
feedback: at each step the smallest thrust change, spread over the steps left, that cancels the
predicted miss (a time-varying linear state feedback about the floor,
:attr:`FloorPlan.tracking_gain`). The learning aids of :mod:`agents` read the same plan (the
start curriculum, the residual action mode, the plan-miss features and the plan shaping).

Units: s, km, rad, km/s, rad/s; thrust in units of the scenario's ``thrust_limit``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from baselines.base import ReferenceController, nearest_step_index
from orbit_env import Scenario
from orbit_env.dynamics import limit_thrust


@dataclass(frozen=True)
class FloorPlan:
    """The floor's grid, trajectory and thrust of one scenario.

    Attributes:
        times: control-step boundaries 0..t_f, s; shape (n + 1,).
        states: the floor's polar states at ``times``; shape (n + 1, 4).
        thrust: the planned thrust of each step, [u_r, u_theta] / thrust_limit; shape (n, 2),
            magnitude <= 1.
        delta_v: the floor's sum |u_k| dt_k, km/s.
        step_jacobian: A_k = d x_{k+1} / d x_k of each step under its planned thrust, about the
            floor's trajectory (the environment's RK4 step); shape (n, 4, 4).
        step_control_jacobian: E_k = d x_{k+1} / d u_k, per unit (of thrust_limit) of the step's
            thrust [u_r, u_theta]; shape (n, 4, 2).
        sensitivity: S_k = d x(t_f) / d x(t_k) under the plan's thrust (A chained from t_f back; the
            last is the identity); shape (n + 1, 4, 4).
        control_sensitivity: C_k = d x(t_f) / d u_k = S_{k+1} E_k, the arrival's change per unit of
            step k's thrust, the rest of the plan flown; shape (n, 4, 2).
        miss_scale: 1 / tolerance of each state component at the arrival (0 where not enforced):
            D of the predicted miss in tolerance units (:func:`terminal_scales`); shape (4,).
        miss_gain: G_k of the tracking feedback ``du_k = -G_k m`` for a predicted miss m in
            tolerance units (:func:`tracking_gains`); shape (n, 2, 4).
        tracking_gain: K_k = G_k D S_k, the same feedback on a state deviation, ``u_k = plan_k -
            K_k (x - x_k)``; shape (n, 2, 4).
    """

    times: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    delta_v: float
    step_jacobian: np.ndarray
    step_control_jacobian: np.ndarray
    sensitivity: np.ndarray
    control_sensitivity: np.ndarray
    miss_scale: np.ndarray
    miss_gain: np.ndarray
    tracking_gain: np.ndarray

    @classmethod
    def build(cls, scenario: Scenario, times, states, thrust, delta_v: float, step_jacobian,
              step_control_jacobian) -> "FloorPlan":
        """The plan with everything derived from its grid, trajectory, thrust and step Jacobians."""
        times, states, thrust = (np.asarray(a, dtype=np.float64) for a in (times, states, thrust))
        step_jacobian = np.asarray(step_jacobian, dtype=np.float64)
        step_control_jacobian = np.asarray(step_control_jacobian, dtype=np.float64)
        n = len(thrust)
        sensitivity = np.empty((n + 1, 4, 4))
        sensitivity[n] = np.eye(4)
        for k in range(n - 1, -1, -1):
            sensitivity[k] = sensitivity[k + 1] @ step_jacobian[k]
        control_sensitivity = np.einsum("kij,kjl->kil", sensitivity[1:], step_control_jacobian)
        scale = 1.0 / terminal_scales(scenario, states[-1])
        miss_gain = tracking_gains(scale, control_sensitivity, throttle(thrust))
        tracking_gain = np.einsum("kij,kjl->kil", miss_gain, scale[None, :, None] * sensitivity[:n])
        return cls(times=times, states=states, thrust=thrust, delta_v=float(delta_v), step_jacobian=step_jacobian,
                   step_control_jacobian=step_control_jacobian, sensitivity=sensitivity,
                   control_sensitivity=control_sensitivity, miss_scale=scale, miss_gain=miss_gain,
                   tracking_gain=tracking_gain)

    @cached_property
    def _shortest_step(self) -> float:
        """The grid's shortest control step, s (each time lookup reads it; kept, not recomputed)."""
        return float(np.min(np.diff(self.times)))

    def _grid_index(self, t, resolution: float) -> np.ndarray:
        # A time on a boundary (after k whole steps) belongs to it, also when it comes rounded
        # down: by float64 sums (a millionth of the shortest step absorbs that) or by a coarser
        # resolution the caller names. The margin stays below half the shortest step, so no
        # step is skipped.
        shortest = self._shortest_step
        margin = min(max(1e-6 * shortest, float(resolution)), 0.49 * shortest)
        return np.searchsorted(self.times, np.asarray(t, dtype=np.float64) + margin, side="right") - 1

    def step_of(self, t, resolution: float = 0.0) -> np.ndarray:
        """Index of the control step that time(s) ``t`` (s) lie in, clipped to [0, n - 1] (after
        t_f, an overrun: the last step).

        ``resolution`` (s): how coarsely ``t`` is known. A time read from a float32 observation
        must pass its scale's ``ObservationScale.time_resolution``: with 0 a boundary time rounded
        down lands one step early.
        """
        return np.clip(self._grid_index(t, resolution), 0, len(self.thrust) - 1)

    def boundary_of(self, t, resolution: float = 0.0) -> np.ndarray:
        """Index of the grid time that time(s) ``t`` (s) lie at or after (to within the
        ``resolution`` of :meth:`step_of`), in [0, n] (n at t_f)."""
        return np.clip(self._grid_index(t, resolution), 0, len(self.times) - 1)

    def predicted_final_state(self, state, t, resolution: float = 0.0) -> np.ndarray:
        """The state at t_f if the rest of the plan is flown from ``state`` at time ``t``, to first order.

        ``x_f + S_k (state - x_k)``, with k the grid time :meth:`boundary_of` gives and ``S_k``
        its :attr:`sensitivity`. ``state`` (..., 4), ``t`` broadcastable to (...,); (..., 4).
        Exact to first order at grid times, where every episode that starts on the grid is
        (``check_config`` refuses the plan aids with part-way starts off the grid).
        """
        k = self.boundary_of(t, resolution)
        deviation = np.asarray(state, dtype=np.float64) - self.states[k]
        return self.states[-1] + np.einsum("...ij,...j->...i", self.sensitivity[k], deviation)

    def thrust_at(self, t, resolution: float = 0.0) -> np.ndarray:
        """The planned thrust / thrust_limit at time(s) ``t`` (s): shape (2,) or (n, 2); see :meth:`step_of`."""
        return self.thrust[self.step_of(t, resolution)]

    def tracking_thrust(self, state, t, resolution: float = 0.0) -> np.ndarray:
        """The floor's thrust of the step at ``t`` corrected by the tracking feedback, magnitude <= 1.

        ``plan_k - K_k (state - x_k)`` (:attr:`tracking_gain`), scaled back onto the unit disc
        when longer (the bound: a saturated burn can turn but not grow). ``state`` (..., 4),
        ``t`` broadcastable to (...,); returns (..., 2) in units of thrust_limit.
        """
        k = self.step_of(t, resolution)
        deviation = np.asarray(state, dtype=np.float64) - self.states[k]
        thrust = self.thrust[k] - np.einsum("...ij,...j->...i", self.tracking_gain[k], deviation)
        return thrust / np.maximum(throttle(thrust), 1.0)[..., None]


def throttle(thrust) -> np.ndarray:
    """|u| of thrust(s) [u_r, u_theta] (..., 2) in units of thrust_limit: the throttle, (...,)."""
    thrust = np.asarray(thrust, dtype=np.float64)
    return np.sqrt(thrust[..., 0] * thrust[..., 0] + thrust[..., 1] * thrust[..., 1])


_PLANS: dict[Scenario, FloorPlan] = {}

def floor_plan(scenario: Scenario) -> FloorPlan:
    """The :class:`FloorPlan` of ``scenario`` (solved on its own control grid once per process;
    the cached solutions of :mod:`baselines.fuel_optimal` are used when they match exactly).

    Raises:
        baselines.fuel_optimal.FuelOptimalError: the floor cannot be solved (infeasible scenario).
    """
    plan = _PLANS.get(scenario)
    if plan is None:
        from baselines.fuel_optimal import fuel_optimal_solution  # solving needs CasADi: only when asked

        solution = fuel_optimal_solution(scenario)
        times = np.asarray(solution.times, dtype=np.float64)
        states = np.asarray(solution.states, dtype=np.float64)
        controls = np.asarray(solution.controls, dtype=np.float64)
        step_jacobian, step_control_jacobian = step_jacobians(scenario, times, states, controls)
        plan = FloorPlan.build(scenario, times, states, controls / scenario.thrust_limit, solution.delta_v,
                               step_jacobian, step_control_jacobian)
        _PLANS[scenario] = plan
    return plan


#: Central-difference steps of the sensitivity, per state component (km, rad, km/s, rad/s): about
#: 1e-7 of each component's size in low orbit, where the RK4 step's round-off (~1e-16 relative)
#: leaves 1e-9 of relative error and the truncation error (h^2) is smaller still.
_DIFFERENCE_STEPS = np.array([1e-3, 1e-7, 1e-6, 1e-10])


def step_jacobians(scenario: Scenario, times: np.ndarray, states: np.ndarray, controls: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """d x_{k+1} / d x_k, shape (n, 4, 4), and d x_{k+1} / d u_k, shape (n, 4, 2) (u in units of
    thrust_limit), of each step of a ZOH thrust plan (``controls`` in km/s^2).

    By central differences of the environment's own step (``rk4_zoh`` with its sub-steps, about the
    plan's state at the step's start, the step's thrust held); :meth:`FloorPlan.build` chains them
    into the sensitivities to t_f.
    """
    from orbit_env.dynamics import rk4_zoh, substeps_for

    n = len(times) - 1
    jacobians = np.empty((n, 4, 4))
    control_jacobians = np.empty((n, 4, 2))
    thrust_step = _THRUST_DIFFERENCE_STEP * scenario.thrust_limit
    for k in range(n):
        duration = float(times[k + 1] - times[k])
        substeps = substeps_for(duration, scenario.max_integration_step)
        x = [float(v) for v in states[k]]
        u = [float(controls[k, 0]), float(controls[k, 1])]

        def step(x_, u_):
            return np.array(rk4_zoh(*x_, *u_, duration, substeps, scenario.mu))

        for j, h in enumerate(_DIFFERENCE_STEPS):
            plus, minus = list(x), list(x)
            plus[j] += h
            minus[j] -= h
            jacobians[k, :, j] = (step(plus, u) - step(minus, u)) / (2.0 * h)
        for j in range(2):
            plus, minus = list(u), list(u)
            plus[j] += thrust_step
            minus[j] -= thrust_step
            # per unit of thrust_limit: the step's thrust changes by thrust_step km/s^2 each way
            control_jacobians[k, :, j] = (step(x, plus) - step(x, minus)) / (2.0 * _THRUST_DIFFERENCE_STEP)
    return jacobians, control_jacobians


#: Central-difference step of the control sensitivity, a fraction of thrust_limit: the step map is
#: nearly linear in the thrust (the thrust enters the accelerations linearly; its effect on the
#: gravity terms is second order over one step), so the step only needs to stay above round-off.
_THRUST_DIFFERENCE_STEP = 1e-3

#: Regularization of the tracking feedback's Gramian, in (tolerance units)^2: the miss left
#: uncorrected is weighed against the thrust change, 1 / this per squared tolerance. Near t_f
#: too few steps remain to move all four components (the Gramian loses rank); the term keeps
#: the gain bounded there, where a correction would need more than the bound.
TRACKING_REGULARIZATION = 1e-2


#: The tracking feedback's authority in a coast, relative to a full burn (see :func:`tracking_gains`).
COAST_AUTHORITY = 0.1


def terminal_scales(scenario: Scenario, final_state) -> np.ndarray:
    """Each state component's tolerance at the arrival (km, rad, km/s, rad/s): the position
    tolerance for r and r_f theta, the velocity tolerance for r_dot and r_f theta_dot; inf where
    the scenario does not enforce the component."""
    r_f = float(final_state[0])
    scales = np.array([scenario.position_tolerance, scenario.position_tolerance / r_f,
                       scenario.velocity_tolerance, scenario.velocity_tolerance / r_f])
    return np.where(np.asarray(scenario.enforced, dtype=bool), scales, np.inf)


def tracking_gains(scale: np.ndarray, control_sensitivity: np.ndarray, planned_throttle: np.ndarray, *,
                   regularization: float = TRACKING_REGULARIZATION, coast_authority: float = COAST_AUTHORITY
                   ) -> np.ndarray:
    """The gains G_k (n, 2, 4) of the floor-tracking feedback ``du_k = -G_k m`` on a predicted miss m.

    m is the predicted arrival's deviation in tolerance units, D (x(t_f) - x_f) with D =
    diag(``scale``) (1 / tolerance on the enforced components, 0 elsewhere). Over the steps j >= k
    left, the thrust changes du_j of least weighted sum of squares, sum_j |du_j|^2 / a_j, with
    sum_j D C_j du_j = -m (C_j = :attr:`FloorPlan.control_sensitivity`) are du_j = -a_j (D C_j)^T
    (W_k + rho I)^-1 m, with the weighted controllability Gramian W_k = sum_{j>=k} a_j (D C_j)(D C_j)^T
    (the minimum-energy terminal controller of linear systems); step k applies its own and the
    next step solves again (receding horizon). rho is ``regularization``.

    The authority a_j is the plan's throttle, at least ``coast_authority``: a correction is
    cheapest where the floor burns (shortening or turning a burn costs no fuel or only its square;
    thrust in a coast costs its full size), so the corrections go mostly to the burns. Equal
    authorities spread a finite-propellant over-burn evenly over the coasts after it, which then
    brake (1.32 x the floor on paper-geo under ``realistic``; docs/perturbations.md).
    """
    weighted = np.asarray(scale)[None, :, None] * control_sensitivity  # D C_j, (n, 4, 2)
    authority = np.maximum(np.asarray(planned_throttle, dtype=np.float64), coast_authority)
    n = weighted.shape[0]
    gains = np.empty((n, 2, 4))
    gramian = regularization * np.eye(4)
    for k in range(n - 1, -1, -1):
        gramian = gramian + authority[k] * (weighted[k] @ weighted[k].T)
        gains[k] = authority[k] * np.linalg.solve(gramian, weighted[k]).T  # a_k (D C_k)^T (W_k + rho I)^-1
    return gains


class FloorTrackingController(ReferenceController):
    """The minimum-fuel floor flown with feedback: the method ``floor_tracking``.

    Each step flies the floor's planned thrust corrected by :meth:`FloorPlan.tracking_thrust` from
    the observed state: the least thrust change, over the steps left, that cancels the predicted
    miss at t_f (first order about the floor's trajectory), within the bound. On the nominal
    trajectory the correction is zero and the flight is the floor's; off it (model error,
    navigation noise, a start elsewhere) the feedback steers back towards the arrival. After t_f
    (an overrun) the thrust is zero.

    Args:
        scenario: the scenario (or registered id); its floor is solved (or read from the cache).

    Raises:
        baselines.fuel_optimal.FuelOptimalError: the floor cannot be solved.
    """

    name = "floor_tracking"

    def __init__(self, scenario: Scenario | str) -> None:
        super().__init__(scenario)
        self.plan = floor_plan(self.scenario)
        self._step_starts = self.plan.times[:-1]

    def _start_episode(self, state, target, t) -> Any:
        return None  # the nominal plan serves every start: the feedback handles the deviation

    def _thrust(self, state, t, memory) -> np.ndarray:
        """The tracked thrust of the step that starts nearest ``t`` (s), km/s^2; zero from t_f on."""
        if t >= self.scenario.t_f:
            return np.zeros(2)
        step = nearest_step_index(self._step_starts, t)
        deviation = np.asarray(state, dtype=np.float64) - self.plan.states[step]
        thrust = self.plan.thrust[step] - self.plan.tracking_gain[step] @ deviation
        return np.array(limit_thrust(float(thrust[0]), float(thrust[1]), 1.0)) * self.scenario.thrust_limit
