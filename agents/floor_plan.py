"""The minimum-fuel floor as a plan on a run's control grid: what the learning aids read of it.

Two aids fly along the floor of :mod:`baselines.fuel_optimal` solved on the scenario as trained
(its control step): the start curriculum (:class:`agents.curriculum.PartWayStarts`, a state of the
floor's trajectory) and the residual action mode (``action_mode: floor_residual``,
:func:`agents.wrappers.floor_residual_to_thrust`: the policy's output is added to the floor's
planned thrust of the current step). The floor is solved once per scenario per process (~15 s for
paper-leo on the 10 s grid, ~5 s for a family member) and kept.

Units: s, km, rad, km/s, rad/s; thrust in units of the scenario's ``thrust_limit``.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    """

    times: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    delta_v: float

    def step_of(self, t, resolution: float = 0.0) -> np.ndarray:
        """Index of the control step that time(s) ``t`` (s) lie in, clipped to [0, n - 1].

        A time on a boundary (after k whole steps) belongs to step k, also when it comes rounded
        down: by float64 sums (a millionth of the shortest step absorbs that) or by a coarser
        ``resolution`` (s) the caller names, e.g. a time read from a float32 observation.
        """
        margin = max(1e-6 * float(np.min(np.diff(self.times))), float(resolution))
        index = np.searchsorted(self.times, np.asarray(t, dtype=np.float64) + margin, side="right") - 1
        return np.clip(index, 0, len(self.thrust) - 1)

    def thrust_at(self, t, resolution: float = 0.0) -> np.ndarray:
        """The planned thrust / thrust_limit at time(s) ``t`` (s): shape (2,) or (n, 2); see :meth:`step_of`."""
        return self.thrust[self.step_of(t, resolution)]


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
        plan = FloorPlan(times=np.asarray(solution.times, dtype=np.float64),
                         states=np.asarray(solution.states, dtype=np.float64),
                         thrust=np.asarray(solution.controls, dtype=np.float64) / scenario.thrust_limit,
                         delta_v=float(solution.delta_v))
        _PLANS[scenario] = plan
    return plan
