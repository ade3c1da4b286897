"""Reference (desired) trajectories: x_d(t), its rates and accelerations, exact from Kepler.

The paper's controllers track a two-body orbit: the Lambert orbit that joins the initial and target
positions in t_f (Example 1), or the target orbit itself (Example 2, the apogee kick). After t_f the
desired trajectory is the final orbit. Both are coasting arcs, so the reference is piecewise Kepler:
no numerical differentiation anywhere. The impulsive burns that put a spacecraft on each arc are
the comparison point "LO" of the paper's Table 3. A target angle more than a turn ahead of the
start asks for a Lambert arc of that many whole revolutions (:func:`lambert_revolutions`).

Units: km, s, rad, km/s, rad/s, km/s^2, rad/s^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from orbit_env.dynamics import equations_of_motion
from orbit_env.kepler import cartesian_to_polar, kepler_propagate, polar_to_cartesian
from orbit_env.lambert import REVOLUTION_BRANCHES, LambertError, LambertSolution, lambert


class TransferRequest(Protocol):
    """What a reference is built from (a :class:`~orbit_env.scenarios.Scenario` is one): the end
    states, the transfer time, mu and the kind of reference. Declared here so that the reference
    needs nothing of the scenario module, which builds its reference from this one."""

    initial_state: tuple[float, float, float, float]
    target_state: tuple[float, float, float, float]
    t_f: float
    mu: float
    reference: str


@dataclass(frozen=True, eq=False)
class ReferenceTrajectory:
    """A piecewise-Kepler desired trajectory.

    Attributes:
        arc_starts: start time of each coasting arc, s (increasing, the first is 0).
        arc_states: polar state [r, theta, r_dot, theta_dot] at the start of each arc.
        burn_times: times of the impulsive burns that join the arcs to the end states, s.
        burn_delta_v: the velocity change of each burn, Cartesian, km/s (shape (n, 2)).
        mu: gravitational parameter, km^3/s^2.
        lambert_solution: the Lambert solution the arc came from (a "lambert" reference), kept so
            that nothing solves it again; None for a "final_orbit" reference.
    """

    arc_starts: tuple[float, ...]
    arc_states: tuple[tuple[float, float, float, float], ...]
    burn_times: tuple[float, ...]
    burn_delta_v: np.ndarray
    mu: float
    lambert_solution: "LambertSolution | None" = None

    @property
    def impulsive_delta_v(self) -> float:
        """Total delta-V of the impulsive transfer along this reference, km/s."""
        return float(np.sum(np.linalg.norm(self.burn_delta_v, axis=-1)))

    def state(self, t) -> np.ndarray:
        """x_d(t) = [r, theta, r_dot, theta_dot] at time(s) ``t`` (s); shape ``np.shape(t) + (4,)``."""
        t = np.asarray(t, dtype=float)
        out = np.empty(t.shape + (4,))
        arc = np.searchsorted(np.asarray(self.arc_starts), t, side="right") - 1
        arc = np.clip(arc, 0, len(self.arc_starts) - 1)
        for index, (start, state) in enumerate(zip(self.arc_starts, self.arc_states)):
            mask = arc == index
            if np.any(mask):
                out[mask] = kepler_propagate(state, t[mask] - start, self.mu)
        return out

    def acceleration(self, t) -> np.ndarray:
        """[r_ddot, theta_ddot] of x_d at time(s) ``t`` (km/s^2, rad/s^2): coasting, f(X_d) exactly."""
        return coasting_acceleration(self.state(t), self.mu)

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(x_d(t), [r_ddot_d, theta_ddot_d](t)) in one Kepler solve."""
        x_d = self.state(t)
        return x_d, coasting_acceleration(x_d, self.mu)


def coasting_acceleration(states: np.ndarray, mu: float) -> np.ndarray:
    """[r_ddot, theta_ddot] with zero thrust (Eq. 43's f(X)) for polar states of shape (..., 4)."""
    _, _, r_ddot, theta_ddot = equations_of_motion(states[..., 0], 0.0, states[..., 2], states[..., 3], 0.0, 0.0, mu)
    return np.stack([r_ddot, theta_ddot], axis=-1)


def lambert_revolutions(initial_state, target_state) -> int:
    """Whole revolutions a transfer from polar ``initial_state`` to ``target_state`` sweeps besides
    its transfer angle: floor(swept / 2 pi), swept = (theta_f - theta_0) in the direction of motion,
    rad. The target's angle means what it says: theta_f = theta_0 + 2.5 turns is a transfer of two
    revolutions and a half. An angle behind the start (swept <= 0) is read modulo 2 pi, as a polar
    angle (0 revolutions)."""
    swept = (float(target_state[1]) - float(initial_state[1])) * math.copysign(1.0, float(initial_state[3]))
    return max(0, math.floor(swept / (2.0 * math.pi)))


def cheapest_lambert_arc(r1, r2, tof: float, mu: float, *, prograde: bool, revolutions: int, v_start, v_end
                         ) -> LambertSolution:
    """The Lambert arc of ``revolutions`` whole turns from r1 to r2 in ``tof`` s whose two impulses
    from ``v_start`` and onto ``v_end`` (Cartesian, km/s) cost least: the single arc for 0
    revolutions, else the cheaper of the "left" and "right" branches (``solution.branch`` records
    which).

    Raises:
        orbit_env.lambert.LambertError: no arc (tof at or below the shortest arc of that many
            revolutions: the message says that time).
    """
    if revolutions == 0:
        return lambert(r1, r2, tof, mu, prograde=prograde)
    arcs, errors = [], []
    for branch in REVOLUTION_BRANCHES:
        try:
            arcs.append(lambert(r1, r2, tof, mu, prograde=prograde, revolutions=revolutions, branch=branch))
        except LambertError as error:
            errors.append(error)
    if not arcs:
        raise errors[0]

    def cost(arc: LambertSolution) -> float:
        return float(np.linalg.norm(arc.v1 - v_start) + np.linalg.norm(v_end - arc.v2))

    return min(arcs, key=cost)


def reference_for_scenario(scenario: TransferRequest) -> ReferenceTrajectory:
    """The desired trajectory of ``scenario``: its reference arc on [0, t_f], the final orbit after.

    Raises:
        orbit_env.lambert.LambertError: when the Lambert geometry has no solution.
        ValueError: when a "final_orbit" reference is asked for radii that differ.
    """
    mu = scenario.mu
    x0 = np.asarray(scenario.initial_state)
    xf = np.asarray(scenario.target_state)
    _, v0 = polar_to_cartesian(x0)
    if scenario.reference == "lambert":
        r1, _ = polar_to_cartesian(x0)
        r2, vf = polar_to_cartesian(xf)
        revolutions = lambert_revolutions(x0, xf)
        solution = cheapest_lambert_arc(r1, r2, scenario.t_f, mu, prograde=x0[3] > 0.0, revolutions=revolutions,
                                        v_start=v0, v_end=vf)
        arc_start = cartesian_to_polar(r1, solution.v1, theta_near=x0[1])
        # The final orbit continues from where the arc ends: theta_d is continuous and ends on the
        # target's own angle (revolutions included).
        theta_end = x0[1] + math.copysign(solution.transfer_angle + 2.0 * math.pi * solution.revolutions, x0[3])
        final_start = np.array([xf[0], theta_end, xf[2], xf[3]])
        return ReferenceTrajectory(
            arc_starts=(0.0, scenario.t_f),
            arc_states=(tuple(arc_start), tuple(final_start)),
            burn_times=(0.0, scenario.t_f),
            burn_delta_v=np.array([solution.v1 - v0, vf - solution.v2]),
            mu=mu,
            lambert_solution=solution,
        )
    # "final_orbit": the target orbit through the initial point (the apogee kick): one burn at t=0.
    if not math.isclose(x0[0], xf[0], rel_tol=1e-9):
        raise ValueError(
            "a 'final_orbit' reference needs equal initial and target radii "
            f"(got {x0[0]} km and {xf[0]} km); use reference='lambert'"
        )
    arc_start = np.array([xf[0], x0[1], xf[2], xf[3]])
    _, v_target = polar_to_cartesian(arc_start)
    return ReferenceTrajectory(
        arc_starts=(0.0,),
        arc_states=(tuple(arc_start),),
        burn_times=(0.0,),
        burn_delta_v=np.array([v_target - v0]),
        mu=mu,
    )
