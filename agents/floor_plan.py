"""The minimum-fuel floor as a plan on a run's control grid: what the learning aids read of it.

Four learning aids fly along the floor of :mod:`baselines.fuel_optimal` solved on the scenario as
trained (its control step): the start curriculum (:class:`agents.curriculum.PartWayStarts`, a state
of the floor's trajectory), the residual action mode (``action_mode: floor_residual``,
:func:`agents.wrappers.floor_residual_to_thrust`: the policy's output corrects the floor's planned
throttle and steering of the current step), the plan-miss features and the plan shaping. The floor is solved once per scenario per process (~15 s for
paper-leo on the 10 s grid, ~5 s for a family member) and kept.

It also carries the floor's sensitivity: how a deviation from its trajectory now moves the state
at t_f if the rest of the plan is flown (the state-transition matrix of the plan's step map,
linearized about the floor). :meth:`FloorPlan.predicted_final_state` is that first-order
prediction, the "plan miss" of the residual's features and shaping: the neighbouring-extremal
view of guidance (Bryson & Ho, *Applied Optimal Control*, ch. 6), where the feedback to learn is
what undoes it.

Units: s, km, rad, km/s, rad/s; thrust in units of the scenario's ``thrust_limit``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orbit_env import Scenario


@dataclass(frozen=True)
class FloorPlan:
    """The floor's grid, trajectory and thrust of one scenario.

    Attributes:
        times: control-step boundaries 0..t_f, s; shape (n + 1,).
        states: the floor's polar states at ``times``; shape (n + 1, 4).
        thrust: the planned thrust of each step, [u_r, u_theta] / thrust_limit; shape (n, 2),
            magnitude <= 1.
        delta_v: the floor's sum |u_k| dt_k, km/s.
        sensitivity: d x(t_f) / d x(t_k) under the plan's thrust, linearized about the floor's
            trajectory, for each grid time (the last is the identity); shape (n + 1, 4, 4).
    """

    times: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    delta_v: float
    sensitivity: np.ndarray

    def _grid_index(self, t, resolution: float) -> np.ndarray:
        # A time on a boundary (after k whole steps) belongs to it, also when it comes rounded
        # down: by float64 sums (a millionth of the shortest step absorbs that) or by a coarser
        # resolution the caller names. The margin stays below half the shortest step, so no
        # step is skipped.
        shortest = float(np.min(np.diff(self.times)))
        margin = min(max(1e-6 * shortest, float(resolution)), 0.49 * shortest)
        return np.searchsorted(self.times, np.asarray(t, dtype=np.float64) + margin, side="right") - 1

    def step_of(self, t, resolution: float = 0.0) -> np.ndarray:
        """Index of the control step that time(s) ``t`` (s) lie in, clipped to [0, n - 1] (after
        t_f, an overrun: the last step).

        ``resolution`` (s): how coarsely ``t`` is known. A time read from a float32 observation
        must pass it (``agents.features.OBSERVED_TIME_RESOLUTION`` times the observation scale's
        horizon): with 0 a boundary time rounded down lands one step early.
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


_PLANS: dict[Scenario, FloorPlan] = {}

#: The plan a run trained on, saved in its folder (and so beside a shipped model): flying the
#: model later loads it instead of solving the floor again (~15 s for paper-leo).
PLAN_FILE = "floor_plan.npz"


def floor_aids(config: dict) -> list[str]:
    """The hyperparameters of ``config`` that read the floor's plan (its actions, features,
    shaping or starts), as they would be named in a message; empty if none does."""
    asked = (("action_mode 'floor_residual'", config.get("action_mode") == "floor_residual"),
             ("plan_miss_features", bool(config.get("plan_miss_features"))),
             ("shaping_towards 'plan'", bool(config.get("shaping_weight")) and config.get("shaping_towards") == "plan"),
             ("start_along 'floor'", bool(config.get("start_part_way")) and config.get("start_along", "floor") == "floor"))
    return [name for name, used in asked if used]


def uses_floor_plan(config: dict) -> bool:
    """Whether a run with hyperparameters ``config`` flies along the floor (:func:`floor_aids`)."""
    return bool(floor_aids(config))


def plan_key(scenario: Scenario) -> str:
    """What a saved plan must match: the scenario's fingerprint, control step and RK4 sub-step."""
    from agents.provenance import scenario_fingerprint

    return f"{scenario_fingerprint(scenario)}/{scenario.control_step!r}/{scenario.max_integration_step!r}"


def save_plan(folder: str | Path, scenario: Scenario) -> Path:
    """Write ``scenario``'s plan (:func:`floor_plan`) to ``folder/PLAN_FILE``, atomically."""
    plan = floor_plan(scenario)
    path = Path(folder) / PLAN_FILE
    tmp = path.with_suffix(".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, key=np.array(plan_key(scenario)), times=plan.times, states=plan.states,
                            thrust=plan.thrust, delta_v=np.array(plan.delta_v), sensitivity=plan.sensitivity)
    os.replace(tmp, path)
    return path


def preload_plan(folder: str | Path, scenario: Scenario) -> bool:
    """Take ``scenario``'s plan from ``folder/PLAN_FILE`` when the file is there and was made for
    exactly this scenario (:func:`plan_key`); returns whether it was. Anything else is left to
    :func:`floor_plan`, which solves."""
    path = Path(folder) / PLAN_FILE
    if scenario in _PLANS or not path.is_file():
        return scenario in _PLANS
    try:
        with np.load(path) as data:
            if str(data["key"]) != plan_key(scenario):
                return False  # another scenario's plan (e.g. a variant flown): solve this one
            plan = FloorPlan(times=data["times"], states=data["states"], thrust=data["thrust"],
                             delta_v=float(data["delta_v"]), sensitivity=data["sensitivity"])
    except (OSError, KeyError, ValueError):
        return False  # unreadable: solve instead
    _PLANS[scenario] = plan
    return True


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
        plan = FloorPlan(times=times, states=states, thrust=controls / scenario.thrust_limit,
                         delta_v=float(solution.delta_v), sensitivity=plan_sensitivity(scenario, times, states, controls))
        _PLANS[scenario] = plan
    return plan


#: Central-difference steps of the sensitivity, per state component (km, rad, km/s, rad/s): about
#: 1e-7 of each component's size in low orbit, where the RK4 step's round-off (~1e-16 relative)
#: leaves 1e-9 of relative error and the truncation error (h^2) is smaller still.
_DIFFERENCE_STEPS = np.array([1e-3, 1e-7, 1e-6, 1e-10])


def plan_sensitivity(scenario: Scenario, times: np.ndarray, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """d x(t_f) / d x(t_k) along a ZOH thrust plan, shape (n + 1, 4, 4).

    Each step's Jacobian by central differences of the environment's own step (``rk4_zoh`` with
    its sub-steps, about the plan's state at the step's start, the step's thrust held), then
    chained from t_f backwards: S_n = I, S_k = S_{k+1} A_k.
    """
    from orbit_env.dynamics import rk4_zoh, substeps_for

    n = len(times) - 1
    sensitivity = np.empty((n + 1, 4, 4))
    sensitivity[n] = np.eye(4)
    for k in range(n - 1, -1, -1):
        duration = float(times[k + 1] - times[k])
        substeps = substeps_for(duration, scenario.max_integration_step)
        u_r, u_theta = float(controls[k, 0]), float(controls[k, 1])
        jacobian = np.empty((4, 4))
        for j, h in enumerate(_DIFFERENCE_STEPS):
            plus, minus = states[k].copy(), states[k].copy()
            plus[j] += h
            minus[j] -= h
            forward = rk4_zoh(*plus, u_r, u_theta, duration, substeps, scenario.mu)
            backward = rk4_zoh(*minus, u_r, u_theta, duration, substeps, scenario.mu)
            jacobian[:, j] = (np.array(forward) - np.array(backward)) / (2.0 * h)
        sensitivity[k] = sensitivity[k + 1] @ jacobian
    return sensitivity
