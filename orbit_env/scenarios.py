"""Scenarios: what varies between maneuvers is data, not code.

A :class:`Scenario` is a frozen, validated description of one planar transfer: initial and target
polar states, transfer time, thrust bound, which final components are enforced, the reference
trajectory the classical controllers track, the success tolerances and the time grid. A
:class:`ScenarioFamily` draws scenarios from ranges with a seeded generator, for learning.
``SCENARIOS`` is the registry that the Gymnasium ids and the tests both iterate.

Units: km, s, rad, km/s, rad/s, km/s^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Union

import numpy as np

from orbit_env.array_forms import rebind_globals
from orbit_env.constants import G0, MU_EARTH, R_EARTH
from orbit_env.errors import OrbitEnvInputError, describe, integer, real_number
from orbit_env.kepler import circular_state

if TYPE_CHECKING:
    from orbit_env.reference import ReferenceTrajectory

#: Names of the polar state components, in order.
STATE_NAMES = ("r", "theta", "r_dot", "theta_dot")
#: Reference trajectories a scenario can ask for: the Lambert coast arc between the end points
#: (the paper's Example 1), or the target orbit itself through the initial point (Example 2).
REFERENCE_KINDS = ("lambert", "final_orbit")
#: An episode ends with "escape" once r exceeds this multiple of the scenario's length scale.
ESCAPE_RADIUS_FACTOR = 5.0


def _finite(name: str, value: float) -> float:
    """``value`` as a finite float (a real number: not a string, bool, complex or None)."""
    from orbit_env.errors import real_number

    return real_number(value, name)


def _polar_state(name: str, values) -> tuple[float, float, float, float]:
    """A validated polar state [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s) as floats.

    Four finite real numbers with R_EARTH < r <= MAX_RADIUS, |theta| <= MAX_ABS_ANGLE and speed
    hypot(r_dot, r theta_dot) <= MAX_SPEED (see :mod:`orbit_env.errors`).
    """
    from orbit_env import errors

    shape_text = f"{name} must be 4 numbers [r, theta, r_dot, theta_dot] (real; km, rad, km/s, rad/s)"
    if isinstance(values, (str, bytes, dict)):
        raise errors.OrbitEnvInputError(f"{shape_text}; got {errors.describe(values)}")
    try:
        items = list(values)
    except TypeError:
        raise errors.OrbitEnvInputError(f"{shape_text}; got {errors.describe(values)}") from None
    if len(items) != 4:
        raise errors.OrbitEnvInputError(f"{shape_text}; got {len(items)} entries: {errors.describe(values)}")
    units = ("km", "rad", "km/s", "rad/s")
    state = tuple(errors.real_number(v, f"{name}.{c}", u) for v, c, u in zip(items, STATE_NAMES, units))
    r, theta, r_dot, theta_dot = state
    if r <= R_EARTH:
        raise errors.OrbitEnvInputError(
            f"{name}: radius {r} km is at or below the Earth's surface ({R_EARTH} km)"
        )
    if r > errors.MAX_RADIUS:
        raise errors.OrbitEnvInputError(f"{name}.r must be <= {errors.MAX_RADIUS} km; got {r!r}")
    if abs(theta) > errors.MAX_ABS_ANGLE:
        raise errors.OrbitEnvInputError(
            f"{name}.theta must be in [-{errors.MAX_ABS_ANGLE}, {errors.MAX_ABS_ANGLE}] rad; got {theta!r}"
        )
    speed = math.hypot(r_dot, r * theta_dot)
    if not speed <= errors.MAX_SPEED:
        raise errors.OrbitEnvInputError(
            f"{name}: speed hypot(r_dot, r * theta_dot) = {speed!r} km/s exceeds {errors.MAX_SPEED} km/s "
            f"(r_dot = {r_dot!r} km/s, theta_dot = {theta_dot!r} rad/s)"
        )
    return state


#: The settings a scenario copies from its family (``EpisodeSettings.shared_settings``).
SHARED_SETTINGS = ("control_step", "max_integration_step", "position_tolerance", "velocity_tolerance", "mu")


@dataclass(frozen=True, kw_only=True)
class EpisodeSettings:
    """What a :class:`Scenario` and a :class:`ScenarioFamily` both hold, declared once (keywords).

    Attributes:
        control_step: s between actions.
        max_integration_step: longest RK4 sub-step, s.
        position_tolerance, velocity_tolerance: the success criterion at t_f, km and km/s.
        mu: gravitational parameter, km^3/s^2.
        description: one line for listings.
    """

    control_step: float = 1.0
    max_integration_step: float = 10.0
    position_tolerance: float = 1.0
    velocity_tolerance: float = 1e-3
    mu: float = MU_EARTH
    description: str = ""

    def shared_settings(self) -> dict:
        """The settings of :data:`SHARED_SETTINGS`, as keywords for a Scenario."""
        return {name: getattr(self, name) for name in SHARED_SETTINGS}

    @property
    def escape_radius(self) -> float:
        """Radius beyond which an episode ends with "escape", km (a multiple of ``length_scale``)."""
        return ESCAPE_RADIUS_FACTOR * self.length_scale


@dataclass(frozen=True)
class Scenario(EpisodeSettings):
    """One planar thrust-bounded transfer (units km, s, rad, km/s, rad/s, km/s^2).

    Attributes:
        name: identifier used in the registry and in reports.
        initial_state: polar state [r, theta, r_dot, theta_dot] at t = 0.
        target_state: the polar state to reach at ``t_f``.
        t_f: transfer time, s.
        thrust_limit: bound on the thrust acceleration magnitude |u|, km/s^2.
        enforced: which of [r, theta, r_dot, theta_dot] the final conditions enforce
            (the paper's Example 2 leaves the polar angle free).
        reference: the desired trajectory of the tracking controllers, one of REFERENCE_KINDS.
        overrun: seconds the episode may continue past ``t_f`` (0 in the strict protocol; the
            paper's sliding-mode runs keep controlling onto the final orbit after ``t_f``).
        control_step: duration of one environment step (zero-order-hold thrust), s.
        max_integration_step: longest RK4 sub-step inside a control step, s.
        position_tolerance: success needs the final position error at most this, km.
        velocity_tolerance: success needs the final velocity error at most this, km/s.
        mu: gravitational parameter, km^3/s^2.
        description: one line for people.
    """

    name: str
    initial_state: tuple[float, float, float, float]
    target_state: tuple[float, float, float, float]
    t_f: float
    thrust_limit: float
    enforced: tuple[bool, bool, bool, bool] = (True, True, True, True)
    reference: str = "lambert"
    overrun: float = 0.0

    def __post_init__(self) -> None:
        # Every field is checked against the ranges of orbit_env.errors, so that an episode built
        # on a valid Scenario can only produce finite observations and rewards; a bad field
        # raises OrbitEnvInputError naming it, its value and what is allowed.
        from orbit_env import errors

        set_ = object.__setattr__
        if not isinstance(self.name, str):
            raise errors.OrbitEnvInputError(f"name must be a str; got {errors.describe(self.name)}")
        if not isinstance(self.description, str):
            raise errors.OrbitEnvInputError(f"description must be a str; got {errors.describe(self.description)}")
        # Normalize containers to tuples of floats so the frozen dataclass hashes and compares.
        set_(self, "initial_state", _polar_state("initial_state", self.initial_state))
        set_(self, "target_state", _polar_state("target_state", self.target_state))
        enforced_text = "enforced must be 4 booleans [r, theta, r_dot, theta_dot], at least one True"
        if isinstance(self.enforced, (str, bytes)):
            raise errors.OrbitEnvInputError(f"{enforced_text}; got {errors.describe(self.enforced)}")
        try:
            enforced = tuple(errors.boolean(v, "enforced") for v in self.enforced)
        except TypeError:
            raise errors.OrbitEnvInputError(f"{enforced_text}; got {errors.describe(self.enforced)}") from None
        except errors.OrbitEnvInputError as error:
            raise errors.OrbitEnvInputError(f"{enforced_text}; got {self.enforced!r} ({error})") from None
        if len(enforced) != 4 or not any(enforced):
            raise errors.OrbitEnvInputError(f"{enforced_text}; got {self.enforced!r}")
        set_(self, "enforced", enforced)
        for name in ("t_f", "thrust_limit", "control_step", "max_integration_step",
                     "position_tolerance", "velocity_tolerance", "mu"):
            set_(self, name, errors.real_number(getattr(self, name), name, low=0.0, low_inclusive=False))
        set_(self, "overrun", errors.real_number(self.overrun, "overrun", "s", low=0.0))
        errors.real_number(self.t_f, "t_f", "s", low=errors.MIN_TRANSFER_TIME)
        mu_low, mu_high = errors.MU_RANGE
        errors.real_number(self.mu, "mu", "km^3/s^2", low=mu_low, high=mu_high)
        errors.real_number(self.thrust_limit, "thrust_limit", "km/s^2", high=errors.MAX_THRUST_LIMIT)
        errors.real_number(self.position_tolerance, "position_tolerance", "km", low=errors.MIN_POSITION_TOLERANCE)
        errors.real_number(self.velocity_tolerance, "velocity_tolerance", "km/s", low=errors.MIN_VELOCITY_TOLERANCE)
        if self.control_step > self.t_f:
            raise errors.OrbitEnvInputError(f"control_step ({self.control_step} s) exceeds t_f ({self.t_f} s)")
        # RK4 sub-steps longer than a tenth of the fastest orbit's time unit at the crash radius,
        # sqrt(R_EARTH^3 / mu) (806 s for the Earth), are no integration of these dynamics.
        longest_substep = 0.1 * math.sqrt(R_EARTH**3 / self.mu)
        if self.max_integration_step > longest_substep:
            raise errors.OrbitEnvInputError(
                f"max_integration_step must be <= 0.1 sqrt(R_EARTH^3 / mu) = {longest_substep:.6g} s; "
                f"got {self.max_integration_step!r}"
            )
        # The time grid is built in memory and every step runs its sub-steps: bound both.
        step_ratio = self.t_f / self.control_step + self.overrun / self.control_step
        n_steps = (math.ceil(self.t_f / self.control_step - 1e-9) + math.ceil(self.overrun / self.control_step - 1e-9)
                   if step_ratio <= 2.0 * errors.MAX_STEPS_PER_EPISODE else math.inf)
        if n_steps > errors.MAX_STEPS_PER_EPISODE:
            raise errors.OrbitEnvInputError(
                f"t_f + overrun = {self.t_f + self.overrun!r} s at control_step = {self.control_step!r} s is "
                f"{step_ratio:.4g} control steps; at most MAX_STEPS_PER_EPISODE = {errors.MAX_STEPS_PER_EPISODE:,} "
                "per episode are allowed (lengthen control_step or shorten t_f)"
            )
        substep_ratio = self.control_step / self.max_integration_step
        if substep_ratio - 1e-9 > errors.MAX_SUBSTEPS_PER_STEP:
            raise errors.OrbitEnvInputError(
                f"control_step = {self.control_step!r} s at max_integration_step = {self.max_integration_step!r} s "
                f"is {substep_ratio:.4g} RK4 sub-steps per control step; at most MAX_SUBSTEPS_PER_STEP = "
                f"{errors.MAX_SUBSTEPS_PER_STEP:,} are allowed (lengthen max_integration_step)"
            )
        if not isinstance(self.reference, str) or self.reference not in REFERENCE_KINDS:
            raise errors.OrbitEnvInputError(f"reference must be one of {REFERENCE_KINDS}, got {self.reference!r}")
        if self.initial_state[3] == 0.0:
            raise errors.OrbitEnvInputError("initial_state: theta_dot = 0 is rectilinear motion, not an orbit")
        # Build the reference now, so an impossible geometry (say, a Lambert problem with no
        # solution) is reported when the scenario is defined rather than at the first reset.
        try:
            self.reference_trajectory  # noqa: B018
        except errors.OrbitEnvInputError:
            raise
        except (ValueError, ArithmeticError, RuntimeError) as error:
            raise errors.OrbitEnvInputError(f"scenario {self.name!r} has no reference trajectory: {error}") from error

    @property
    def t_end(self) -> float:
        """End time of an episode, t_f + overrun, s."""
        return self.t_f + self.overrun

    @property
    def length_scale(self) -> float:
        """The larger of the initial and target radii, km: the unit of the normalized observation."""
        return max(self.initial_state[0], self.target_state[0])

    @cached_property
    def reference_trajectory(self) -> "ReferenceTrajectory":
        """The desired trajectory x_d(t) of this scenario (built once)."""
        from orbit_env.reference import reference_for_scenario

        return reference_for_scenario(self)

    def terminal_error(self, state) -> "TerminalError":
        """How far polar ``state`` is from the target, over the enforced components only.

        Free components are replaced by the state's own values before comparing, so the position
        error is the Cartesian distance to the target point (to the target radius when the polar
        angle is free) and the velocity error the Cartesian velocity difference there.
        """
        x = tuple(float(v) for v in state)
        position, velocity, c_r, c_theta, c_r_dot, c_theta_dot, success = terminal_error_entries(
            x, self.target_state, self.enforced, self.position_tolerance, self.velocity_tolerance)
        return TerminalError(
            position_km=position,
            velocity_km_s=velocity,
            components=(c_r, c_theta, c_r_dot, c_theta_dot),
            success=bool(success),
        )

    def step_end_times(self) -> list[float]:
        """End times of the environment's control steps, s.

        Every ``control_step``, except that a step ends exactly at ``t_f`` (the one before it
        shortened) and the last exactly at ``t_f + overrun``. Time-indexed policies precompute
        their controls on this grid.
        """
        dt = self.control_step
        times: list[float] = []
        for start, stop in ((0.0, self.t_f), (self.t_f, self.t_end)):
            n_steps = math.ceil((stop - start) / dt - 1e-9)
            times.extend(start + k * dt for k in range(1, n_steps))
            if n_steps >= 1:
                times.append(stop)
        return times

    def grid_to_final_time(self) -> np.ndarray:
        """The control steps' boundaries from 0 to t_f, s, shape (n + 1,): [0, ..., t_f] (the
        environment's grid, a step ending exactly at t_f); time-indexed plans are made on it."""
        return np.array([0.0, *(t for t in self.step_end_times() if t <= self.t_f)])

    def unwrapped_target(self) -> np.ndarray:
        """The target state with theta moved by whole turns onto the revolution on which the
        reference arc ends at t_f (rad): the transfer a final-angle condition asks for."""
        target = np.array(self.target_state, dtype=float)
        theta_end = float(self.reference_trajectory.state(self.t_f)[1])
        target[1] += 2.0 * math.pi * round((theta_end - target[1]) / (2.0 * math.pi))
        return target

    def with_initial_state(self, initial_state) -> "Scenario":
        """A copy that starts from another polar state (validated, with its own reference)."""
        return _replace(self, initial_state=tuple(initial_state))

    def replace(self, **changes) -> "Scenario":
        """A validated copy with some fields changed (``dataclasses.replace``)."""
        return _replace(self, **changes)


def within_tolerances(scenario: Scenario, position_km, velocity_km_s):
    """Whether terminal errors (km, km/s; floats or arrays) meet ``scenario``'s success tolerances."""
    return _meets_tolerances(position_km, velocity_km_s, scenario.position_tolerance, scenario.velocity_tolerance)


def _meets_tolerances(position_km, velocity_km_s, position_tolerance, velocity_tolerance):
    """:func:`within_tolerances` on the tolerances themselves (floats or arrays; compiled into kernels)."""
    return (position_km <= position_tolerance) & (velocity_km_s <= velocity_tolerance)


def terminal_error_entries(state, target, enforced, position_tolerance, velocity_tolerance):
    """:meth:`Scenario.terminal_error`'s numbers for a polar ``state`` (a 4-tuple of floats):
    ``(position_km, velocity_km_s, *components, success)``, the components state minus target
    where ``enforced``, else 0. Plain floats and tuples, so Numba compiles it into the batched
    environment's step (the one home of both)."""
    goal = (target[0] if enforced[0] else state[0], target[1] if enforced[1] else state[1],
            target[2] if enforced[2] else state[2], target[3] if enforced[3] else state[3])
    position, velocity = _polar_distance(state[0], state[1], state[2], state[3], goal[0], goal[1], goal[2], goal[3])
    return (position, velocity, state[0] - target[0] if enforced[0] else 0.0,
            state[1] - target[1] if enforced[1] else 0.0, state[2] - target[2] if enforced[2] else 0.0,
            state[3] - target[3] if enforced[3] else 0.0, _meets_tolerances(position, velocity, position_tolerance, velocity_tolerance))


def terminal_penalty(position_km, velocity_km_s, position_tolerance, velocity_tolerance):
    """The terminal miss in tolerance units: position / position tolerance + velocity / velocity
    tolerance (dimensionless; 2 at the edge of success). Arithmetic only, so arrays of misses and of
    per-copy tolerances work; the one home of the environment's terminal term and of the shaping
    potential built on it."""
    return position_km / position_tolerance + velocity_km_s / velocity_tolerance


def state_distance(state, goal, enforced=(True, True, True, True)) -> tuple[float, float]:
    """Position (km) and velocity (km/s) distance from polar ``state`` to polar ``goal``.

    Components of ``goal`` that are not ``enforced`` are replaced by the state's own values first,
    so the position distance is Cartesian to the goal point (to its radius when the polar angle
    is free) and the velocity distance is the Cartesian velocity difference there.
    """
    x = [float(v) for v in state]
    goal = [float(t) if keep else s for t, s, keep in zip(goal, x, enforced)]
    return _polar_distance(*x, *goal)


def state_distance_batch(state: np.ndarray, goal: np.ndarray, enforced) -> tuple[np.ndarray, np.ndarray]:
    """Array form of :func:`state_distance`: rows (n, 4) of states and goals, the same formula.

    ``enforced`` (n, 4) or (4,) bool: goal components not enforced take the state's own value.
    Returns the position (km) and velocity (km/s) distances, each (n,).
    """
    goal = np.where(enforced, goal, state)
    return _polar_distance_on_arrays(*state.T, *goal.T)


def _polar_distance(r, theta, r_dot, theta_dot, rg, thetag, r_dotg, theta_dotg):
    """The two distances of :func:`state_distance`; ``math`` only, so it also runs on arrays."""
    # Law of cosines in the form without cancellation: exact to round-off even at 1e-9 km.
    position = math.sqrt((r - rg) ** 2 + 4.0 * r * rg * math.sin(0.5 * (theta - thetag)) ** 2)
    # Velocities in Cartesian axes: (r_dot, r theta_dot) rotated by each point's polar angle.
    c, s, cg, sg = math.cos(theta), math.sin(theta), math.cos(thetag), math.sin(thetag)
    vx = r_dot * c - r * theta_dot * s
    vy = r_dot * s + r * theta_dot * c
    vgx = r_dotg * cg - rg * theta_dotg * sg
    vgy = r_dotg * sg + rg * theta_dotg * cg
    return position, math.hypot(vx - vgx, vy - vgy)


_polar_distance_on_arrays = rebind_globals(_polar_distance, math=np)


@dataclass(frozen=True)
class TerminalError:
    """Final-state error against a scenario's target (enforced components only).

    Attributes:
        position_km: distance to the target point, km (radius difference when theta is free).
        velocity_km_s: magnitude of the velocity difference, km/s.
        components: state minus target for [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s),
            0 where a component is free.
        success: both errors within the scenario's tolerances.
    """

    position_km: float
    velocity_km_s: float
    components: tuple[float, float, float, float]
    success: bool

    def as_dict(self) -> dict:
        """Plain-float mapping for ``info`` and JSON."""
        out = {"position_km": self.position_km, "velocity_km_s": self.velocity_km_s}
        out.update({f"{name}": value for name, value in zip(("r_km", "theta_rad", "r_dot_km_s", "theta_dot_rad_s"), self.components)})
        return out


def _replace(scenario, **changes):
    import dataclasses

    return dataclasses.replace(scenario, **changes)


def circle_to_circle_time(r_initial: float, angle: float, mu: float = MU_EARTH, r_final: float | None = None) -> float:
    """The paper's transfer time: coasting ``angle`` rad on the intermediate circular orbit, s.

    Lee & Cochran: "The maneuver time is the same as the coasting time required to reach the final
    polar angle in an intermediate orbit", the average of the initial and final circular orbits.
    """
    radius = r_initial if r_final is None else 0.5 * (r_initial + r_final)
    return angle / math.sqrt(mu / radius**3)


def hohmann_delta_v(r_initial: float, r_final: float, mu: float = MU_EARTH) -> float:
    """Total delta-V of the Hohmann transfer between two coplanar circular orbits, km/s.

    The two tangential impulses at the apsides of the ellipse with semimajor axis
    (r_initial + r_final) / 2 (Vallado, Fundamentals of Astrodynamics, Algorithm 36). It is the
    least impulsive delta-V between the two circles over any time and phasing for radius ratios
    below 11.94, so no bounded-thrust transfer between them can spend less.
    """
    a = 0.5 * (r_initial + r_final)
    first = math.sqrt(mu / r_initial) * abs(math.sqrt(r_final / a) - 1.0)
    second = math.sqrt(mu / r_final) * abs(1.0 - math.sqrt(r_initial / a))
    return first + second


def paper_leo() -> Scenario:
    """Example 1 (Table 1): coplanar LEO circle-to-circle, 6778 -> 7378 km, |u| <= 0.1 g.

    The paper prints t_f = 2782.0 s; its own rule (coast 2.9496 rad on the 7078 km intermediate
    circle) gives 2782.019 s, which we use. The printed angular rates are the circular rates at
    the two radii rounded to 5 digits; we compute them from MU_EARTH.
    """
    r0, rf, theta_f = 6778.0, 7378.0, 2.9496
    return Scenario(
        name="paper-leo",
        initial_state=circular_state(r0, 0.0),
        target_state=circular_state(rf, theta_f),
        t_f=circle_to_circle_time(r0, theta_f, r_final=rf),
        thrust_limit=0.1 * G0,
        control_step=1.0,
        max_integration_step=1.0,
        description="Lee & Cochran Example 1: LEO 6778 -> 7378 km in 2782 s, |u| <= 0.1 g",
    )


def paper_geo() -> Scenario:
    """Example 2 (Table 4): GEO apogee kick at r = 42164 km, |u| <= 1 g, polar angle free.

    Initial angular rate 4.04763e-5 rad/s (the transfer orbit's apogee, as printed); the target is
    the circular orbit at 42164 km, whose rate from MU_EARTH is 7.29216e-5 rad/s (printed:
    7.29212e-5, the Earth's rotation rate). Table 4's final polar angle, 181.253 deg, is kept as
    the nominal target but is not enforced: it matches 300 s of coasting on GEO, not 200 s.
    The time grid is 0.1 s because the paper's sliding surface has lambda_1 = 2 /s.
    """
    radius = 42164.0
    return Scenario(
        name="paper-geo",
        initial_state=(radius, math.pi, 0.0, 4.04763e-5),
        target_state=circular_state(radius, math.radians(181.253)),
        t_f=200.0,
        thrust_limit=1.0 * G0,
        enforced=(True, False, True, True),
        reference="final_orbit",
        control_step=0.1,
        max_integration_step=0.1,
        description="Lee & Cochran Example 2: GEO apogee kick in 200 s, |u| <= 1 g, angle free",
    )


#: Entropy tag of the held-out test split: test member i is drawn with
#: ``np.random.default_rng([TEST_SPLIT_ENTROPY, i])``. No integer seed (what ``reset(seed=...)``
#: and the training draws use) gives that generator, so training never sees a test draw.
TEST_SPLIT_ENTROPY = 0x7E57_5911
#: Splits of a family: "train" member i is the draw of ``reset(seed=i)``; "test" is held out.
SPLITS = ("train", "test")
#: Draws that miss a family's feasibility margins are redrawn; this many misses in a row mean
#: the ranges and margins leave (almost) nothing feasible, a configuration error.
MAX_REDRAWS = 1000
#: Longest scenario name a file may give (names label tables and logs).
MAX_NAME_LENGTH = 100
#: Most members one ``members`` call builds (each a Lambert solve, ~0.1 ms; a split is 100).
MAX_MEMBERS = 100_000
#: Largest member index (a seed NumPy takes).
MAX_MEMBER_INDEX = 2**63 - 1


@dataclass(frozen=True)
class ScenarioFamily(EpisodeSettings):
    """A seeded random family of coplanar circle-to-circle transfers, feasible by construction.

    Each draw takes the initial radius uniformly from ``radius_range`` and the final radius from
    ``final_radius_range`` (km; the same range when None), a transfer angle uniformly from
    ``angle_range`` (rad; kept away from 0 and pi, where Lambert's problem is degenerate), and sets
    t_f by the paper's rule (coasting the angle on the intermediate circle), scaled by a factor
    drawn from ``time_factor_range``. A draw is kept only when it lies inside the family's
    feasibility margins (otherwise the generator draws again):

    * its impulsive (Lambert) delta-V is at most ``max_impulsive_ratio`` times the Hohmann
      delta-V between the two circles, so t_f and the angle suit each other (a 2 rad arc in the
      paper's time can ask five times the Hohmann figure);
    * that impulsive delta-V, at the thrust bound, takes at most ``max_burn_fraction`` of t_f,
      so the finite burns fit in the transfer with room to spare (Example 1: 0.12).

    The margins are checked with the impulsive figure; that the bounded-thrust problem is then
    feasible is verified by the minimum-fuel floor on every member of the test split (its floors
    are cached in ``baselines/data``).

    Attributes mirror :class:`Scenario` where they carry over to every draw.
    """

    name: str
    radius_range: tuple[float, float]
    angle_range: tuple[float, float]
    time_factor_range: tuple[float, float] = (1.0, 1.0)
    thrust_limit: float = 0.1 * G0
    final_radius_range: tuple[float, float] | None = None
    max_impulsive_ratio: float = math.inf
    max_burn_fraction: float = math.inf
    train_members: int | None = None
    _example: Scenario = field(init=False, repr=False, compare=False)
    _pool: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "radius_range", self._range("radius_range", self.radius_range, R_EARTH))
        final = self.radius_range if self.final_radius_range is None else self.final_radius_range
        set_(self, "final_radius_range", self._range("final_radius_range", final, R_EARTH))
        a_lo, a_hi = self._range("angle_range", self.angle_range, 0.0)
        if not (a_hi < 2.0 * math.pi) or (a_lo <= math.pi <= a_hi):
            raise OrbitEnvInputError(
                f"angle_range must lie inside (0, pi) or (pi, 2 pi), got {self.angle_range!r}"
            )
        set_(self, "angle_range", (a_lo, a_hi))
        set_(self, "time_factor_range", self._range("time_factor_range", self.time_factor_range, 0.0))
        for name in ("max_impulsive_ratio", "max_burn_fraction"):
            value = float(getattr(self, name))
            if not value > 0.0:
                raise OrbitEnvInputError(f"{name} must be > 0 (or inf for no margin), got {getattr(self, name)!r}")
            set_(self, name, value)
        if self.train_members is not None and (isinstance(self.train_members, bool)
                                               or not isinstance(self.train_members, (int, np.integer))
                                               or self.train_members < 1):
            raise OrbitEnvInputError(f"train_members must be an integer >= 1 or None (every draw), "
                                     f"got {self.train_members!r}")
        set_(self, "_pool", {})
        # A corner draw validates the rest of the parameters once, with Scenario's own checks.
        set_(self, "_example", self._build(self.radius_range[1], self.final_radius_range[0], a_hi,
                                           self.time_factor_range[0]))

    @staticmethod
    def _range(name: str, values, low_exclusive: float) -> tuple[float, float]:
        try:
            lo, hi = (real_number(v, f"{name} entry") for v in values)
        except (TypeError, ValueError):
            raise OrbitEnvInputError(f"{name} must be two real numbers (low, high), got {describe(values)}") from None
        if not (low_exclusive < lo <= hi and math.isfinite(hi)):
            raise OrbitEnvInputError(f"{name} must satisfy {low_exclusive} < low <= high < inf, got {values!r}")
        return lo, hi

    def _build(self, r0: float, rf: float, angle: float, factor: float, name: str | None = None) -> Scenario:
        return Scenario(
            name=name or self.name,
            initial_state=circular_state(r0, 0.0, self.mu),
            target_state=circular_state(rf, angle, self.mu),
            t_f=factor * circle_to_circle_time(r0, angle, self.mu, r_final=rf),
            thrust_limit=self.thrust_limit,
            **self.shared_settings(),
        )

    def margins(self, scenario: Scenario) -> dict[str, float]:
        """The feasibility figures of a draw: impulsive / Hohmann delta-V, burn time / t_f."""
        impulsive = scenario.reference_trajectory.impulsive_delta_v
        hohmann = hohmann_delta_v(scenario.initial_state[0], scenario.target_state[0], self.mu)
        return {"impulsive_ratio": impulsive / hohmann,
                "burn_fraction": impulsive / (self.thrust_limit * scenario.t_f)}

    def within_margins(self, scenario: Scenario) -> bool:
        """Whether a draw meets ``max_impulsive_ratio`` and ``max_burn_fraction``."""
        figures = self.margins(scenario)
        return (figures["impulsive_ratio"] <= self.max_impulsive_ratio
                and figures["burn_fraction"] <= self.max_burn_fraction)

    def with_train_members(self, count: int | None) -> "ScenarioFamily":
        """This family with its episodes drawn from training members 0 .. ``count`` - 1 only (a
        finite training set, as Procgen's ``num_levels``); None draws anew every time."""
        return _replace(self, train_members=count)

    def sample(self, rng: np.random.Generator, name: str | None = None) -> Scenario:
        """Draw one scenario with ``rng`` (a NumPy Generator), redrawing until it meets the margins.

        With ``train_members`` = N, the draw is training member i (:meth:`member`) for i uniform in
        0 .. N - 1, the same object each time i comes up (whatever is cached about it stays).
        """
        if self.train_members is None:
            return self._draw(rng, name)
        return self._train_member(int(rng.integers(self.train_members)))

    def train_set(self) -> list[Scenario]:
        """The members :meth:`sample` draws from with ``train_members`` (the same objects, in index
        order); raises OrbitEnvInputError when the family draws anew every time."""
        if self.train_members is None:
            raise OrbitEnvInputError(f"family {self.name!r} has no finite training set (train_members is None)")
        return [self._train_member(i) for i in range(self.train_members)]

    def _train_member(self, index: int) -> Scenario:
        if index not in self._pool:
            self._pool[index] = self.member("train", index)
        return self._pool[index]

    def _draw(self, rng: np.random.Generator, name: str | None = None) -> Scenario:
        for _ in range(MAX_REDRAWS):
            r0 = rng.uniform(*self.radius_range)
            rf = rng.uniform(*self.final_radius_range)
            angle = rng.uniform(*self.angle_range)
            factor = rng.uniform(*self.time_factor_range)
            try:
                scenario = self._build(float(r0), float(rf), float(angle), float(factor), name)
            except ValueError:
                continue  # a geometry Lambert cannot solve: not a member
            if self.within_margins(scenario):
                return scenario
        raise OrbitEnvInputError(
            f"family {self.name!r}: {MAX_REDRAWS} draws in a row missed the feasibility margins "
            f"(max_impulsive_ratio {self.max_impulsive_ratio}, max_burn_fraction {self.max_burn_fraction}); "
            "widen them or change the ranges"
        )

    def member(self, split: str, index: int) -> Scenario:
        """Member ``index`` of ``split``: "train" is the draw of ``reset(seed=index)``, "test" held out.

        Its name is ``"<family>/<split>/<index>"``.
        """
        if split not in SPLITS:
            raise OrbitEnvInputError(f"split must be one of {SPLITS}, got {split!r}")
        index = integer(index, "index", low=0, high=MAX_MEMBER_INDEX)
        entropy = int(index) if split == "train" else [TEST_SPLIT_ENTROPY, int(index)]
        return self._draw(np.random.default_rng(entropy), name=f"{self.name}/{split}/{int(index)}")

    def members(self, split: str, count: int, start: int = 0) -> list[Scenario]:
        """Members ``start`` .. ``start + count - 1`` of ``split`` (``count`` in [0, :data:`MAX_MEMBERS`])."""
        count = integer(count, "count", low=0, high=MAX_MEMBERS)
        start = integer(start, "start", low=0, high=MAX_MEMBER_INDEX)
        return [self.member(split, i) for i in range(start, start + count)]

    def contains(self, scenario: "Scenario") -> bool:
        """Whether ``scenario`` is a transfer this family draws (up to name, description and grid).

        Circular start at theta = 0 with its radius in ``radius_range``, circular target with its
        radius in ``final_radius_range`` and its angle in ``angle_range``, t_f within
        ``time_factor_range`` of the paper's rule, the family's thrust bound, tolerances and mu,
        every component enforced, no overrun, and inside the feasibility margins.
        """
        if not isinstance(scenario, Scenario):
            return False
        rel = 1e-9
        r0, rf = scenario.initial_state[0], scenario.target_state[0]
        angle = scenario.target_state[1]
        checks = (
            np.allclose(scenario.initial_state, circular_state(r0, 0.0, self.mu), rtol=rel, atol=1e-12),
            np.allclose(scenario.target_state, circular_state(rf, angle, self.mu), rtol=rel, atol=1e-12),
            _within(r0, self.radius_range, rel), _within(rf, self.final_radius_range, rel),
            _within(angle, self.angle_range, rel),
            _within(scenario.t_f / circle_to_circle_time(r0, angle, self.mu, r_final=rf), self.time_factor_range, rel),
            math.isclose(scenario.thrust_limit, self.thrust_limit, rel_tol=rel),
            math.isclose(scenario.position_tolerance, self.position_tolerance, rel_tol=rel),
            math.isclose(scenario.velocity_tolerance, self.velocity_tolerance, rel_tol=rel),
            math.isclose(scenario.mu, self.mu, rel_tol=rel),
            all(scenario.enforced), scenario.overrun == 0.0, scenario.reference == "lambert",
        )
        return all(checks) and self.within_margins(scenario)

    @property
    def length_scale(self) -> float:
        """Largest radius of the family, km."""
        return max(self.radius_range[1], self.final_radius_range[1])

    @property
    def max_t_end(self) -> float:
        """Longest episode of the family, s (the paper's rule at the largest radii and angle)."""
        r_hi = max(self.radius_range[1], self.final_radius_range[1])
        return self.time_factor_range[1] * circle_to_circle_time(r_hi, self.angle_range[1], self.mu)


def _within(value: float, bounds: tuple[float, float], rel: float) -> bool:
    lo, hi = bounds
    return lo * (1.0 - rel) - 1e-12 <= value <= hi * (1.0 + rel) + 1e-12


ScenarioLike = Union[Scenario, ScenarioFamily]

#: The feasibility margins of the registered families (see ScenarioFamily): impulsive delta-V at
#: most 1.5 x Hohmann, and at most a quarter of t_f at full thrust (Example 1: 1.014 and 0.12).
FAMILY_MAX_IMPULSIVE_RATIO = 1.5
FAMILY_MAX_BURN_FRACTION = 0.25
#: Transfer angles near pi (where the paper's rule is close to the Hohmann timing), away from
#: the Lambert singularity at pi itself. Example 1 flies 2.9496 rad.
FAMILY_ANGLE_RANGE = (2.8, 3.05)
FAMILY_TIME_FACTOR_RANGE = (0.97, 1.03)


def _circular_family(name: str, radius_range, final_radius_range, thrust_limit: float, description: str) -> ScenarioFamily:
    """A registered family: the shared angle, time and margin settings, 10 s control steps."""
    return ScenarioFamily(
        name=name,
        radius_range=radius_range,
        final_radius_range=final_radius_range,
        angle_range=FAMILY_ANGLE_RANGE,
        time_factor_range=FAMILY_TIME_FACTOR_RANGE,
        thrust_limit=thrust_limit,
        control_step=10.0,
        max_impulsive_ratio=FAMILY_MAX_IMPULSIVE_RATIO,
        max_burn_fraction=FAMILY_MAX_BURN_FRACTION,
        description=description,
    )


def random_leo() -> ScenarioFamily:
    """LEO raises like Example 1: 6700-7000 km up to 7100-7500 km, |u| <= 0.1 g, 10 s steps."""
    return _circular_family("random-leo", (6700.0, 7000.0), (7100.0, 7500.0), 0.1 * G0,
                            "Random coplanar LEO raises (6700-7000 -> 7100-7500 km), |u| <= 0.1 g")


def random_leo_lower() -> ScenarioFamily:
    """LEO lowerings, the inward mirror of :func:`random_leo`: 7100-7500 km down to 6700-7000 km."""
    return _circular_family("random-leo-lower", (7100.0, 7500.0), (6700.0, 7000.0), 0.1 * G0,
                            "Random coplanar LEO lowerings (7100-7500 -> 6700-7000 km), |u| <= 0.1 g")


def random_meo() -> ScenarioFamily:
    """Large transfers: LEO (6800-7200 km) to MEO (12000-20000 km) in about half a revolution, 0.3 g.

    Radius ratios 1.7-2.9 and 2.5-4.1 km/s of delta-V over 1.5-3 hours: a harder scale than
    the LEO families (the observation's unit is 20000 km) with burns of 10-20 minutes.
    """
    return _circular_family("random-meo", (6800.0, 7200.0), (12000.0, 20000.0), 0.3 * G0,
                            "Random coplanar LEO -> MEO transfers (6800-7200 -> 12000-20000 km), |u| <= 0.3 g")


#: The registry: scenario id -> Scenario or ScenarioFamily. Gymnasium ids and tests iterate it.
SCENARIOS: dict[str, ScenarioLike] = {
    s.name: s for s in (paper_leo(), paper_geo(), random_leo(), random_leo_lower(), random_meo())
}


def get_scenario(scenario: "ScenarioLike | str") -> ScenarioLike:
    """Look a scenario up by id, or pass a Scenario / ScenarioFamily through."""
    if isinstance(scenario, (Scenario, ScenarioFamily)):
        return scenario
    try:
        return SCENARIOS[scenario]
    except (KeyError, TypeError):
        raise OrbitEnvInputError(f"unknown scenario {scenario!r}; known: {sorted(SCENARIOS)}") from None


# -- scenario files --------------------------------------------------------------------------------
class ScenarioFileError(OrbitEnvInputError):
    """A scenario file that cannot be read, or an entry in it that is not a valid scenario."""


#: Keys of a scenario file's entry: required ones, and optional ones with their meaning.
SCENARIO_FILE_REQUIRED = ("name", "initial_state", "target_state", "t_f")
SCENARIO_FILE_OPTIONAL = {
    "thrust_limit_g": "thrust bound in g (9.80665 m/s^2); give this or thrust_limit",
    "thrust_limit": "thrust bound, km/s^2; give this or thrust_limit_g",
    "control_step": "s (default 1)",
    "max_integration_step": "longest RK4 sub-step, s (default the control step, at most 10)",
    "enforced": "final components to meet, a list of names from r, theta, r_dot, theta_dot (default all)",
    "reference": f"the tracking controllers' desired trajectory, one of {REFERENCE_KINDS} (default lambert)",
    "position_tolerance": "success radius, km (default 1)",
    "velocity_tolerance": "success speed error, km/s (default 0.001)",
    "description": "one line for people",
}


def scenarios_from_document(document, source: str = "<document>") -> list[Scenario]:
    """Scenarios from a parsed scenario file: ``{"scenarios": [entry, ...]}`` (see the README).

    Each entry is a mapping with SCENARIO_FILE_REQUIRED keys and any of SCENARIO_FILE_OPTIONAL;
    the state vectors are [r km, theta rad, r_dot km/s, theta_dot rad/s].

    Raises:
        ScenarioFileError: naming the source, the entry and the key, for anything invalid
            (an unknown or missing key, a bad value, a duplicate name, a scenario Scenario rejects).
    """
    if not isinstance(document, dict) or set(document) != {"scenarios"}:
        raise ScenarioFileError(f"{source}: expected a mapping with the one key 'scenarios' (a list of "
                                f"scenario entries), got {_short(document)}")
    entries = document["scenarios"]
    if not isinstance(entries, list) or not entries:
        raise ScenarioFileError(f"{source}: 'scenarios' must be a non-empty list, got {_short(entries)}")
    scenarios, names = [], set()
    for position, entry in enumerate(entries):
        where = f"{source}: scenario #{position + 1}"
        if not isinstance(entry, dict):
            raise ScenarioFileError(f"{where}: expected a mapping of keys to values, got {_short(entry)}")
        if isinstance(entry.get("name"), str):
            where = f"{source}: scenario {entry['name']!r}"
        scenario = _scenario_from_entry(entry, where)
        if scenario.name in names:
            raise ScenarioFileError(f"{where}: key 'name': {scenario.name!r} is used twice")
        names.add(scenario.name)
        scenarios.append(scenario)
    return scenarios


def _scenario_from_entry(entry: dict, where: str) -> Scenario:
    allowed = set(SCENARIO_FILE_REQUIRED) | set(SCENARIO_FILE_OPTIONAL)
    unknown = sorted(set(entry) - allowed, key=_repr_or_kind)
    if unknown:
        raise ScenarioFileError(f"{where}: unknown key {_short(unknown[0])}; allowed: {sorted(allowed)}")
    missing = [key for key in SCENARIO_FILE_REQUIRED if key not in entry]
    if missing:
        raise ScenarioFileError(f"{where}: missing key {missing[0]!r} (required: {list(SCENARIO_FILE_REQUIRED)})")
    if ("thrust_limit" in entry) == ("thrust_limit_g" in entry):
        raise ScenarioFileError(f"{where}: give exactly one of 'thrust_limit_g' (g) or 'thrust_limit' (km/s^2)")
    if (not isinstance(entry["name"], str) or not entry["name"] or "/" in entry["name"]
            or len(entry["name"]) > MAX_NAME_LENGTH or not entry["name"].isprintable()):
        raise ScenarioFileError(f"{where}: key 'name' must be a non-empty printable string of at most "
                                f"{MAX_NAME_LENGTH} characters without '/', got {_short(entry['name'])}")
    kwargs: dict = {"name": entry["name"]}
    for key in ("initial_state", "target_state"):
        value = entry[key]
        if not isinstance(value, list) or len(value) != 4 or not all(_is_number(v) for v in value):
            raise ScenarioFileError(f"{where}: key {key!r} must be a list of 4 numbers "
                                    f"[r km, theta rad, r_dot km/s, theta_dot rad/s], got {_short(value)}")
        kwargs[key] = tuple(float(v) for v in value)
    for key in ("t_f", "thrust_limit", "thrust_limit_g", "control_step", "max_integration_step",
                "position_tolerance", "velocity_tolerance"):
        if key in entry:
            value = entry[key]
            if not _is_number(value) or not math.isfinite(float(value)) or float(value) <= 0.0:
                raise ScenarioFileError(f"{where}: key {key!r} must be a finite number > 0, got {_short(value)}")
            kwargs[key] = float(value)
    if "thrust_limit_g" in kwargs:
        kwargs["thrust_limit"] = kwargs.pop("thrust_limit_g") * G0
    if "max_integration_step" not in kwargs:
        kwargs["max_integration_step"] = min(kwargs.get("control_step", 1.0), 10.0)
    if "enforced" in entry:
        value = entry["enforced"]
        if (not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value)
                or not set(value) <= set(STATE_NAMES) or len(set(value)) != len(value)):
            raise ScenarioFileError(f"{where}: key 'enforced' must be a non-empty list of distinct names "
                                    f"from {list(STATE_NAMES)}, got {_short(value)}")
        kwargs["enforced"] = tuple(name in value for name in STATE_NAMES)
    for key in ("reference", "description"):
        if key in entry:
            if not isinstance(entry[key], str):
                raise ScenarioFileError(f"{where}: key {key!r} must be a string, got {_short(entry[key])}")
            kwargs[key] = entry[key]
    try:
        return Scenario(**kwargs)
    except ValueError as exc:
        raise ScenarioFileError(f"{where}: {exc}") from None


def load_scenario_file(path) -> list[Scenario]:
    """The scenarios of a YAML (``.yml``/``.yaml``, needs PyYAML) or JSON file; see :func:`scenarios_from_document`."""
    import json
    from pathlib import Path

    from orbit_env.files import check_nesting, parse_yaml, read_text_file

    path = Path(path)
    if path.suffix.lower() not in (".yml", ".yaml", ".json"):
        raise ScenarioFileError(f"{path}: a scenario file must end in .yml, .yaml or .json")
    text = read_text_file(path, "the scenario file", ScenarioFileError)
    if path.suffix.lower() in (".yml", ".yaml"):
        try:
            import yaml  # noqa: F401
        except ImportError:
            raise ScenarioFileError(f"{path}: reading YAML needs PyYAML (pip install pyyaml), or write JSON") from None
        document = parse_yaml(text, str(path), ScenarioFileError)
    else:
        try:
            document = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ScenarioFileError(f"{path}: not valid JSON: {exc}") from None
        except ValueError as exc:  # an integer of more than 4300 digits
            raise ScenarioFileError(f"{path}: a value JSON cannot read: {exc}") from None
        except RecursionError:
            raise ScenarioFileError(f"{path}: nested too deeply to read") from None
        check_nesting(document, str(path), ScenarioFileError)
    return scenarios_from_document(document, str(path))


def _repr_or_kind(value) -> str:
    try:
        return repr(value)
    except ValueError:  # a container holding an integer too large to show
        return f"<{type(value).__name__}>"


def _is_number(value) -> bool:
    """A real number float64 holds (a 400-digit integer is not: float() would overflow)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _short(value) -> str:
    text = describe(value).rsplit(" (", 1)[0] if isinstance(value, int) else _repr_or_kind(value)
    return text if len(text) <= 80 else text[:77] + "..."

