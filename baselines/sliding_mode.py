"""Sliding-mode control with a boundary layer (Lee & Cochran 1997, Section V, Eqs. 33-42, Table 2).

Per channel x = [r, theta] of Eq. (43): s = x~_dot + lambda x~ and x_ddot_cmd = x_ddot_d -
lambda x~_dot - eta sat(s / Phi), u = B(X)^-1 (x_ddot_cmd - f(X)), |u| <= thrust_limit; the
circumferential channel in arc length (s_2 = r (theta~_dot + lambda_2 theta~), km/s), and with the
polar angle free s_2 = r theta~_dot. :class:`SlidingModeController` flies the paper's reference,
:class:`StrictSlidingModeController` a planned bounded-thrust one (:func:`plan_finite_burns`);
:func:`derived_parameters` gives any scenario its gains (Table 2 transported by similarity, capped
for the control step). The readings of the paper, the rules and their justification:
docs/paper-notes.md, section "Sliding mode".

Units: km, s, rad, km/s, rad/s, km/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from baselines.base import ReferenceController, saturate
from orbit_env import Scenario, decode_observation, get_scenario, kepler_propagate
from orbit_env.dynamics import equations_of_motion, feedback_linearizing_thrust, rk4_zoh, substeps_for
from orbit_env.vector import thrust_magnitude
from orbit_env.scenarios import paper_geo, paper_leo

# -- the parameters: Table 2, transported to any scenario, checked against the control step -----


class SlidingModeStepError(ValueError):
    """Sliding-mode rates too fast for the control step's zero-order hold (see ZOH_RATE_STEP_LIMIT)."""


@dataclass(frozen=True)
class SlidingModeParameters:
    """Sliding-surface and switching parameters of the two channels (Table 2).

    Attributes:
        lambda_r: slope of the radial surface s_1 = r~_dot + lambda_r r~ (Eq. 33), 1/s.
        lambda_theta: slope of the circumferential surface, 1/s.
        eta_r: radial switching gain k_1 = eta_1 (Eqs. 34, 40), km/s^2.
        eta_theta: circumferential switching gain k_2 = eta_2 (arc-length channel), km/s^2.
        phi_r: radial boundary-layer thickness (Eq. 41), km/s.
        phi_theta: circumferential boundary-layer thickness (arc-length channel), km/s.
    """

    lambda_r: float
    lambda_theta: float
    eta_r: float
    eta_theta: float
    phi_r: float
    phi_theta: float

    def __post_init__(self) -> None:
        for name in ("lambda_r", "lambda_theta", "eta_r", "eta_theta", "phi_r", "phi_theta"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)

    def slowest_time_constant(self, theta_free: bool) -> float:
        """Longest time constant of the closed loop inside the boundary layer, s.

        In the layer each channel is linear: the radial error has poles -lambda_r and
        -eta_r/phi_r; the circumferential one -lambda_theta and -eta_theta/phi_theta, or, with the
        angle free, the rate error alone at -(lambda_theta + eta_theta/phi_theta).
        """
        rates = [self.lambda_r, self.eta_r / self.phi_r]
        if theta_free:
            rates.append(self.lambda_theta + self.eta_theta / self.phi_theta)
        else:
            rates.extend([self.lambda_theta, self.eta_theta / self.phi_theta])
        return 1.0 / min(rates)

    def rate_step_products(self, control_step: float) -> dict[str, float]:
        """(lambda + eta/Phi) * control_step of each channel ("r", "theta"), dimensionless."""
        return {
            "r": (self.lambda_r + self.eta_r / self.phi_r) * control_step,
            "theta": (self.lambda_theta + self.eta_theta / self.phi_theta) * control_step,
        }


#: Table 2 of Lee & Cochran (1997), by the example it belongs to.
TABLE2: dict[str, SlidingModeParameters] = {
    # Example 1, LEO 6778 -> 7378 km, |u| <= 0.1 g.
    "paper-leo": SlidingModeParameters(
        lambda_r=0.10, lambda_theta=0.053, eta_r=7.0e-4, eta_theta=4.5e-5, phi_r=0.40, phi_theta=0.014
    ),
    # Example 2, GEO apogee kick, |u| <= 1 g.
    "paper-geo": SlidingModeParameters(
        lambda_r=2.0, lambda_theta=0.20, eta_r=0.0043, eta_theta=0.030, phi_r=0.030, phi_theta=0.050
    ),
}


@dataclass(frozen=True)
class PaperExample:
    """One of the paper's examples: its scenario (the physics) and its Table 2 column."""

    name: str
    scenario: Scenario
    parameters: SlidingModeParameters


#: The example each reference kind transports Table 2 from: a "lambert" scenario is shaped like
#: Example 1 (two burns joining a coast arc), a "final_orbit" one like Example 2 (one kick).
PAPER_EXAMPLES: dict[str, PaperExample] = {
    "lambert": PaperExample("paper-leo", paper_leo(), TABLE2["paper-leo"]),
    "final_orbit": PaperExample("paper-geo", paper_geo(), TABLE2["paper-geo"]),
}

#: Largest (lambda + eta/Phi) * control_step allowed in either channel.
#:
#: Why: inside the boundary layer the feedback-linearized channel is the double integrator
#: e'' = -a e' - b e with a = lambda + eta/Phi and b = lambda eta/Phi (Eqs. 37-42 with F = 0).
#: The environment holds the thrust over each control step h (zero-order hold), which makes it
#: the map with characteristic polynomial z^2 - (2 - a h - b h^2/2) z + (1 - a h + b h^2/2).
#: By Jury's test it is stable iff a h < 2, and for a h <= 1 both poles are real and in [0, 1)
#: (its discriminant is (a h + b h^2/2)^2 - 4 b h^2 >= 0 because b <= a^2/4): the error then
#: decays step by step without changing sign, as the continuous loop does, instead of ringing at
#: the step rate (the chattering the boundary layer is there to remove). With the angle free the
#: circumferential channel is first order, e' = -a e, pole 1 - a h: the same two limits. 1 keeps a
#: factor of 2 from instability. Table 2 on its own grids uses 0.10 (Example 1, 1 s) and 0.21
#: (Example 2, 0.1 s); its Example 2 column on a 10 s grid would be 21.
ZOH_RATE_STEP_LIMIT = 1.0
#: Round-off allowed on ZOH_RATE_STEP_LIMIT (a capped channel lands on the limit itself).
_RATE_STEP_SLACK = 1e-9


@dataclass(frozen=True)
class SimilarityScales:
    """The scales Table 2 is transported by (:func:`transported_parameters`).

    Attributes:
        delta_v: the reference's impulsive delta-V, km/s (the velocity scale: the jump the
            surfaces see at each impulse of the reference).
        thrust: the thrust bound, km/s^2 (the acceleration scale).
    """

    delta_v: float
    thrust: float

    @property
    def burn_time(self) -> float:
        """delta_v / thrust, s: the time scale (the impulsive delta-V burnt at the bound)."""
        return self.delta_v / self.thrust


def similarity_scales(scenario: Scenario) -> SimilarityScales:
    """The velocity, acceleration and time scales of ``scenario`` (km/s, km/s^2, s).

    Raises:
        ValueError: when the reference's impulsive delta-V is 0 (the start is already on the
            target orbit): there is no velocity scale to transport Table 2 by.
    """
    delta_v = float(scenario.reference_trajectory.impulsive_delta_v)
    if not delta_v > 0.0:
        raise ValueError(
            f"scenario {scenario.name!r}: the reference's impulsive delta-V is {delta_v!r} km/s; "
            "transporting Table 2 needs a delta-V > 0: pass parameters=SlidingModeParameters(...)"
        )
    return SimilarityScales(delta_v=delta_v, thrust=float(scenario.thrust_limit))


def transported_parameters(scenario: Scenario) -> SlidingModeParameters:
    """Table 2 transported to ``scenario`` by similarity (before the control-step cap).

    The rule: the example of the same reference kind (:data:`PAPER_EXAMPLES`) keeps its
    dimensionless parameters lambda * T, eta / u_max and Phi / dV, with dV the reference's
    impulsive delta-V, u_max the thrust bound and T = dV / u_max. Inside the controller the
    tracking error obeys Eqs. (37)-(42) with f cancelled, double integrators driven by a thrust
    of at most u_max from velocity jumps of size dV; in the units (dV, u_max, T) those equations
    are the same for every scenario, so the example's closed loop is reproduced up to the terms
    feedback linearization leaves (the gravity gradient, of relative size n T, n the orbital rate).
    On the example itself every ratio is exactly 1, so Table 2 comes back bit for bit.

    Raises:
        ValueError: see :func:`similarity_scales`.
    """
    example = PAPER_EXAMPLES[scenario.reference]
    own, reference = similarity_scales(scenario), similarity_scales(example.scenario)
    rate = reference.burn_time / own.burn_time
    acceleration = own.thrust / reference.thrust
    speed = own.delta_v / reference.delta_v
    p = example.parameters
    return SlidingModeParameters(
        lambda_r=p.lambda_r * rate,
        lambda_theta=p.lambda_theta * rate,
        eta_r=p.eta_r * acceleration,
        eta_theta=p.eta_theta * acceleration,
        phi_r=p.phi_r * speed,
        phi_theta=p.phi_theta * speed,
    )


def limit_to_control_step(
    parameters: SlidingModeParameters, control_step: float, limit: float = ZOH_RATE_STEP_LIMIT
) -> SlidingModeParameters:
    """``parameters`` with each channel's rates capped so (lambda + eta/Phi) * control_step <= limit.

    A channel over the limit has lambda and eta/Phi scaled by the same factor limit / product:
    lambda shrinks and Phi widens, eta is kept, so the switching gain (and the bang-bang burn at
    the bound outside the layer) is unchanged and only the in-layer rates slow down.

    Args:
        parameters: the parameters to cap.
        control_step: the environment's control step, s.
        limit: the largest product, dimensionless (default ZOH_RATE_STEP_LIMIT).
    """
    products = parameters.rate_step_products(control_step)
    values = dict(vars(parameters))
    for channel, product in products.items():
        if product > limit:
            factor = limit / product
            values[f"lambda_{channel}"] *= factor
            values[f"phi_{channel}"] /= factor
    return SlidingModeParameters(**values)


def check_control_step(
    parameters: SlidingModeParameters, control_step: float, limit: float = ZOH_RATE_STEP_LIMIT
) -> None:
    """Refuse ``parameters`` whose rates the zero-order hold of ``control_step`` (s) cannot follow.

    Raises:
        SlidingModeStepError: when (lambda + eta/Phi) * control_step exceeds ``limit`` in a
            channel; the message names the parameter that contributes more, its value, the
            control step and the largest value allowed with the others held.
    """
    for channel, product in parameters.rate_step_products(control_step).items():
        if product <= limit * (1.0 + _RATE_STEP_SLACK):
            continue
        lam = getattr(parameters, f"lambda_{channel}")
        eta = getattr(parameters, f"eta_{channel}")
        phi = getattr(parameters, f"phi_{channel}")
        budget = limit / control_step  # the largest lambda + eta/Phi, 1/s
        if lam >= eta / phi:
            name, value, largest, unit = f"lambda_{channel}", lam, budget - eta / phi, "1/s"
        else:
            name, value, largest, unit = f"eta_{channel}", eta, (budget - lam) * phi, "km/s^2"
        allowed = (
            f"{name} <= {largest:.6g} {unit} with the others as given"
            if largest > 0.0
            else f"both terms smaller, e.g. lambda_{channel} <= {0.5 * budget:.6g} 1/s and "
            f"eta_{channel} <= {0.5 * budget * phi:.6g} km/s^2"
        )
        raise SlidingModeStepError(
            f"{name} = {value:.6g} {unit} is too fast for the control step: "
            f"(lambda_{channel} + eta_{channel}/phi_{channel}) * control_step = "
            f"({lam:.6g} + {eta / phi:.6g}) 1/s * {control_step:g} s = {product:.6g}, above the "
            f"zero-order-hold limit {limit:g} (ZOH_RATE_STEP_LIMIT); allowed: {allowed}, or a "
            f"control step <= {limit / (lam + eta / phi):.6g} s, or parameters=None for the "
            "derived ones"
        )


def derived_parameters(scenario: Scenario) -> SlidingModeParameters:
    """The sliding-mode parameters of any scenario: Table 2 transported, capped for the step.

    :func:`transported_parameters` then :func:`limit_to_control_step` with the scenario's
    control step. On the paper's two scenarios (recognized by their physics, whatever their name)
    this is Table 2 exactly.

    Raises:
        ValueError: see :func:`similarity_scales`.
    """
    return limit_to_control_step(transported_parameters(scenario), scenario.control_step)


def paper_example_of(scenario: Scenario) -> PaperExample | None:
    """The paper example whose physics ``scenario`` has, or None.

    Physics: initial and target states, t_f, thrust bound, mu and reference kind. The name, the
    enforced components, the overrun, the tolerances and the time grid do not count.
    """
    example = PAPER_EXAMPLES.get(scenario.reference)
    if example is None:
        return None
    e = example.scenario
    same = (
        scenario.initial_state == e.initial_state
        and scenario.target_state == e.target_state
        and scenario.t_f == e.t_f
        and scenario.thrust_limit == e.thrust_limit
        and scenario.mu == e.mu
    )
    return example if same else None


def table2_parameters(scenario: Scenario | str) -> SlidingModeParameters:
    """Table 2's column for a scenario with the physics of one of the paper's examples.

    Raises:
        ValueError: for any other scenario; :func:`derived_parameters` gives its parameters.
    """
    scenario = get_scenario(scenario)
    example = paper_example_of(scenario) if isinstance(scenario, Scenario) else None
    if example is None:
        raise ValueError(
            f"scenario {getattr(scenario, 'name', scenario)!r} has the physics of neither of the "
            f"paper's examples {[e.name for e in PAPER_EXAMPLES.values()]}, so Table 2 has no column "
            "for it; derived_parameters(scenario) transports one"
        )
    return example.parameters


# -- the paper protocol ---------------------------------------------------------------------------

#: The paper-protocol episode runs on past t_f for the final burn plus this many of the slowest
#: in-layer time constants, so what is left of the error entering the slow mode is below e^-3.
OVERRUN_TIME_CONSTANTS = 3.0


def paper_protocol_scenario(
    scenario: Scenario | str,
    parameters: SlidingModeParameters | None = None,
    overrun: float | None = None,
) -> Scenario:
    """The scenario as the paper flew it: polar angle free, the episode running on past t_f.

    Args:
        scenario: a Scenario or registered id.
        parameters: the sliding-mode parameters the overrun is sized for (default
            :func:`derived_parameters`, Table 2's on the paper's scenarios).
        overrun: seconds past t_f; by default the duration of the reference's burn at t_f at full
            thrust plus OVERRUN_TIME_CONSTANTS times the slowest in-layer time constant, rounded
            up to whole control steps.

    Returns:
        ``scenario.replace(overrun=..., enforced=(True, False, True, True))``; success is then
        judged at the episode's end, t_f + overrun.
    """
    scenario = get_scenario(scenario)
    if not isinstance(scenario, Scenario):
        raise ValueError(f"paper_protocol_scenario needs one Scenario, not a family ({scenario.name!r})")
    if overrun is None:
        parameters = parameters or derived_parameters(scenario)
        reference = scenario.reference_trajectory
        final_burn = sum(
            float(np.linalg.norm(dv))
            for t, dv in zip(reference.burn_times, reference.burn_delta_v)
            if t >= scenario.t_f
        )
        settle = final_burn / scenario.thrust_limit
        settle += OVERRUN_TIME_CONSTANTS * parameters.slowest_time_constant(theta_free=True)
        overrun = math.ceil(settle / scenario.control_step) * scenario.control_step
    return scenario.replace(overrun=float(overrun), enforced=(True, False, True, True))


# -- the controllers ------------------------------------------------------------------------------


@dataclass
class _Episode:
    """Per-episode memory: the desired trajectory and the sliding-variable histories (km/s)."""

    scenario: Scenario
    desired: Callable[[float], tuple[np.ndarray, np.ndarray]]  # t -> (x_d, [r_ddot_d, theta_ddot_d])
    theta_free: bool
    s1: list = field(default_factory=list)
    s2: list = field(default_factory=list)


class SlidingModeController(ReferenceController):
    """The paper's sliding-mode controller with boundary layer, on the scenario's reference.

    Args:
        scenario: the scenario (or id) it flies; build it on the *same* Scenario the environment
            runs (e.g. ``paper_protocol_scenario("paper-leo")``), since the observation's time
            scale depends on the episode length.
        parameters: sliding-mode parameters; by default :func:`derived_parameters` (Table 2 on
            the paper's scenarios, transported by similarity to any other).

    Raises:
        SlidingModeStepError: when given ``parameters`` are too fast for the scenario's control
            step (:func:`check_control_step`).

    The polar angle enters the circumferential surface only where the scenario enforces it
    (``scenario.enforced[1]``). Thrust is returned in km/s^2, bounded in magnitude by
    ``scenario.thrust_limit`` with its direction kept.
    """

    name = "sliding_mode"

    def __init__(self, scenario: Scenario | str, parameters: SlidingModeParameters | None = None) -> None:
        super().__init__(scenario)
        if parameters is None:
            parameters = derived_parameters(self.scenario)
        else:
            check_control_step(parameters, self.scenario.control_step)
        self.parameters = parameters
        self._last_episode: _Episode | None = None

    @classmethod
    def scenario_for_protocol(cls, scenario: Scenario, protocol: str) -> Scenario:
        """The scenario flown under ``protocol``: :func:`paper_protocol_scenario` for "paper"."""
        scenario = super().scenario_for_protocol(scenario, protocol)
        return paper_protocol_scenario(scenario) if protocol == "paper" else scenario

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """As :meth:`ReferenceController.predict`; raises ValueError for an episode of another length.

        The observation carries times divided by the episode length t_f + overrun: decoded with
        another scenario's scale, every time (and so the reference) would be wrong.
        """
        decoded = decode_observation(np.asarray(observation, dtype=np.float64), self.observation_scale)
        t_f = np.atleast_1d(decoded.t_f)
        if np.any(np.abs(t_f - self.scenario.t_f) > 1e-4 * self.scenario.t_f):
            raise ValueError(
                f"{self.name}: the observation's t_f decodes to {float(t_f[0]):.3f} s, not "
                f"{self.scenario.t_f:.3f} s: build the controller on the scenario the environment "
                f"runs (same t_f and overrun), e.g. {type(self).__name__}(paper_protocol_scenario(...))"
            )
        return super().predict(observation, state, episode_start, deterministic)

    def episode_extras(self) -> dict[str, np.ndarray]:
        """Sliding variables of the last episode started, one per step: {"s1", "s2"}, km/s."""
        episode = self._last_episode
        if episode is None:
            return {"s1": np.empty(0), "s2": np.empty(0)}
        return {"s1": np.array(episode.s1), "s2": np.array(episode.s2)}

    # -- hooks -----------------------------------------------------------------------------------
    def _start_episode(self, state, target, t):
        """The episode's scenario (see the base class), its desired trajectory, empty histories."""
        scenario = super()._start_episode(state, target, t)
        episode = _Episode(
            scenario=scenario, desired=self._desired_trajectory(scenario), theta_free=not scenario.enforced[1]
        )
        self._last_episode = episode
        return episode

    def _desired_trajectory(self, scenario: Scenario):
        """x_d(t) and its acceleration: the scenario's piecewise-Kepler reference."""
        return scenario.reference_trajectory

    def _thrust(self, state, t, memory: _Episode) -> np.ndarray:
        p = self.parameters
        x_d, xdd_d = memory.desired(t)
        r, _, r_dot, theta_dot = (float(v) for v in state)
        e_r, e_theta, e_r_dot, e_theta_dot = (float(v) for v in np.asarray(state) - x_d)
        mu = memory.scenario.mu

        s1 = e_r_dot + p.lambda_r * e_r
        rdd_cmd = xdd_d[0] - p.lambda_r * e_r_dot - p.eta_r * _sat(s1 / p.phi_r)

        # Arc-length units: s_2 is the circumferential speed error at the current radius.
        s2 = r * e_theta_dot if memory.theta_free else r * (e_theta_dot + p.lambda_theta * e_theta)
        # eta_2 is a thrust acceleration; divided by r it is the angular acceleration it causes.
        thdd_cmd = xdd_d[1] - p.lambda_theta * e_theta_dot - (p.eta_theta / r) * _sat(s2 / p.phi_theta)

        memory.s1.append(s1)
        memory.s2.append(s2)
        u = feedback_linearizing_thrust(r, r_dot, theta_dot, rdd_cmd, thdd_cmd, mu)
        return saturate(np.array(u), memory.scenario.thrust_limit)


def _sat(x: float) -> float:
    """The boundary-layer switching function: x inside [-1, 1], its sign outside."""
    return max(-1.0, min(1.0, x))


# -- the strict protocol: a reference a bounded thrust can fly ------------------------------------

#: The planned burns use this fraction of the thrust bound; the rest is the feedback's authority
#: while a burn is on (enough for the run to succeed with 5 % less thrust than commanded).
PLANNED_THRUST_FRACTION = 0.95
#: The last planned burn ends this many of the surfaces' time constants 1/lambda before t_f, so
#: the surface has time to pull in what the burn left. Every second of it moves the burn's centre
#: away from t_f, which the Lambert geometry pays for (about 0.15 m/s per second in Example 1).
HOLD_TIME_CONSTANTS = 1.0
#: Newton on the burn parameters stops once the final errors are below these fractions of the
#: scenario's tolerances.
_PLAN_TOLERANCE_FRACTION = 1e-4
_PLAN_MAX_ITER = 20
#: A damped Newton step is halved at most this many times before the solve counts as stalled.
_PLAN_MAX_HALVINGS = 8
#: No Newton step takes a duration or the coast below this fraction of its present value.
_BOUNDARY_KEEP = 0.1
#: The thrust continuation starts where the impulses' burns fill 1/_CONTINUATION_FILL of the window...
_CONTINUATION_FILL = 20.0
#: ...steps the thrust down by this ratio at first (squared back after each success)...
_CONTINUATION_FIRST_RATIO = 2.0
#: ...and gives up when a failing step has been refined below this ratio.
_CONTINUATION_MIN_RATIO = 1.05
#: Newton iterations per continuation stage (each starts next to its solution).
_CONTINUATION_MAX_ITER = 10
#: A failed plan whose coast is below this fraction of the window is reported as "do not fit".
_FULL_WINDOW_FRACTION = 0.02


class FiniteBurnReference:
    """A desired trajectory flown with planned bounded burns on the environment's time grid.

    Callable like a :class:`~orbit_env.ReferenceTrajectory`: ``reference(t) -> (x_d, [r_ddot_d,
    theta_ddot_d])`` (km, rad, km/s, rad/s; km/s^2, rad/s^2). On [0, t_f] it is the polar state
    integrated by the environment's own RK4 with the planned zero-order-hold thrust ``thrusts``
    (one per control step, km/s^2), so it is exactly what the environment would produce; past t_f
    it coasts (Kepler).

    Attributes:
        times: control-step end times, s, starting with 0; shape (n + 1,).
        states: planned polar states at ``times``; shape (n + 1, 4).
        thrusts: planned thrust [u_r, u_theta] over each step, km/s^2; shape (n, 2).
        burns: (start, end) of each planned burn, s.
        mu: gravitational parameter, km^3/s^2.
        max_step: longest RK4 sub-step, s.
    """

    def __init__(self, times, states, thrusts, burns, mu: float, max_step: float) -> None:
        self.times = np.asarray(times, dtype=float)
        self.states = np.asarray(states, dtype=float)
        self.thrusts = np.asarray(thrusts, dtype=float)
        self.burns = tuple(burns)
        self.mu = float(mu)
        self.max_step = float(max_step)
        # Observed times are decoded from float32 and can fall a hair before a grid point; they
        # are snapped onto it so that the step's own planned thrust is used.
        self._snap = min(1e-3, 0.05 * float(np.min(np.diff(self.times))))

    @property
    def delta_v(self) -> float:
        """Delta-V of the planned burns, km/s."""
        return float(np.sum(thrust_magnitude(self.thrusts[:, 0], self.thrusts[:, 1]) * np.diff(self.times)))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        t = float(t)
        n = len(self.thrusts)
        if t >= self.times[-1] - self._snap:
            x_d = kepler_propagate(self.states[-1], max(0.0, t - self.times[-1]), self.mu)
            u = (0.0, 0.0)
        else:
            k = int(np.searchsorted(self.times, t, side="right")) - 1
            k = min(max(k, 0), n - 1)
            if self.times[k + 1] - t < self._snap:
                k += 1
            dt = t - self.times[k]
            u = self.thrusts[k]
            x_d = self.states[k]
            if dt > self._snap:
                x_d = np.array(rk4_zoh(*x_d, *u, dt, substeps_for(dt, self.max_step), self.mu))
        xdd_d = np.array(equations_of_motion(*x_d, u[0], u[1], self.mu)[2:])
        return np.asarray(x_d, dtype=float), xdd_d


class BurnPlanError(ValueError):
    """:func:`plan_finite_burns` found no bounded-thrust plan (a subclass says why)."""


class BurnsDoNotFitError(BurnPlanError):
    """The burns the target needs do not fit, without overlapping, in [0, t_f - hold]."""


class BurnPlanDivergedError(BurnPlanError):
    """Newton's method on the burn parameters did not converge (and the thrust continuation failed)."""


@dataclass
class _NewtonRun:
    """How one Newton solve on the burn parameters ended."""

    z: np.ndarray
    converged: bool
    iterations: int
    residual: np.ndarray  # enforced final errors, km and km/s
    reason: str  # "converged", "stalled" (no step reduced the residual) or "iterations"
    coast: float  # coasting time left in the window, s


class _BurnPlanner:
    """The burns of :func:`plan_finite_burns` as a function of their parameters, and Newton on them.

    Parameters z, three per burn: alpha_0, alpha_1 (rad) and the duration d (s). The burn at
    t = 0 occupies [0, d], the burn at t_f occupies [W - d, W], W = t_f - hold (a burn anchored at
    the start and one at the end; the reference's impulses are at 0 and t_f).
    """

    def __init__(self, scenario: Scenario, thrust_fraction: float, hold: float) -> None:
        self.scenario = scenario
        self.thrust_fraction = thrust_fraction
        self.thrust = thrust_fraction * scenario.thrust_limit
        self.hold = hold
        self.window = scenario.t_f - hold
        # The environment's grid up to t_f (a step ends exactly there); the plan coasts after it.
        self.times = scenario.grid_to_final_time()
        self.steps = np.diff(self.times)
        self.substeps = [substeps_for(h, scenario.max_integration_step) for h in self.steps]
        self.enforced = np.asarray(scenario.enforced)
        tolerances = np.array([scenario.position_tolerance, scenario.position_tolerance,
                               scenario.velocity_tolerance, scenario.velocity_tolerance])
        self.scale = tolerances[self.enforced]
        reference = scenario.reference_trajectory
        self.anchored_at_start = []
        self.impulses = []  # per burn: (alpha along the impulse, rad; |dv|, km/s)
        for t_burn, dv in zip(reference.burn_times, reference.burn_delta_v):
            theta = float(reference.state(min(t_burn, scenario.t_f))[1])
            radial = dv[0] * math.cos(theta) + dv[1] * math.sin(theta)
            along = -dv[0] * math.sin(theta) + dv[1] * math.cos(theta)
            self.anchored_at_start.append(t_burn < 0.5 * scenario.t_f)
            self.impulses.append((math.atan2(radial, along), math.hypot(radial, along)))
        self.durations = np.arange(2, 3 * len(self.impulses), 3)
        # Finite-difference steps: rad for the angles, s for the durations.
        self.fd_step = np.array([1e-6, 1e-6, 1e-3] * len(self.impulses))

    def impulse_guess(self, thrust: float) -> np.ndarray:
        """alpha_0 along each impulse, alpha_1 = 0, duration |dv| / thrust."""
        return np.array([v for alpha, dv in self.impulses for v in (alpha, 0.0, dv / thrust)])

    def windows(self, z) -> list[tuple[float, float]]:
        """(start, end) of each burn, s."""
        return [(0.0, z[i]) if start else (self.window - z[i], self.window)
                for i, start in zip(self.durations, self.anchored_at_start)]

    def coast(self, z) -> float:
        """Time in [0, W] left between (or after) the burns, s; > 0 keeps them apart."""
        return self.window - float(np.sum(z[self.durations]))

    def fly(self, z, thrust: float):
        """The burns' windows, per-step thrusts (km/s^2) and states flown by the environment's RK4."""
        times, steps = self.times, self.steps
        burns = self.windows(z)
        thrusts = np.zeros((len(steps), 2))
        for i, (start, end) in enumerate(burns):
            alpha_0, alpha_1 = z[3 * i], z[3 * i + 1]
            first = max(int(np.searchsorted(times, start, side="right")) - 1, 0)
            last = min(int(np.searchsorted(times, end, side="left")), len(steps))
            for k in range(first, last):
                lo, hi = max(times[k], start), min(times[k + 1], end)
                if hi <= lo:
                    continue
                # One constant thrust per step (the environment's zero-order hold): the burn's
                # direction at the middle of its part of the step, scaled by that part's length.
                tau = 2.0 * (0.5 * (lo + hi) - start) / (end - start) - 1.0
                alpha = alpha_0 + alpha_1 * tau
                share = (hi - lo) / steps[k]
                thrusts[k] += share * thrust * np.array([math.sin(alpha), math.cos(alpha)])
        mu = self.scenario.mu
        states = np.empty((len(times), 4))
        states[0] = x = tuple(self.scenario.initial_state)
        for k, (h, m) in enumerate(zip(steps, self.substeps)):
            x = rk4_zoh(*x, thrusts[k, 0], thrusts[k, 1], h, m, mu)
            states[k + 1] = x
        return burns, thrusts, states

    def residual(self, states) -> np.ndarray:
        """Enforced final errors [r, r_f theta, r_dot, r_f theta_dot] (km, km, km/s, km/s)."""
        target = self.scenario.target_state
        r, theta, r_dot, theta_dot = states[-1]
        r_f = target[0]
        d_theta = (theta - target[1] + math.pi) % (2.0 * math.pi) - math.pi
        # Positions in km, velocities in km/s: the Newton step solves them exactly, so their
        # relative scaling matters only to the stopping test and the line search's merit.
        full = np.array([r - r_f, r_f * d_theta, r_dot - target[2], r_f * (theta_dot - target[3])])
        return full[self.enforced]

    def converged(self, f) -> bool:
        return bool(np.all(np.abs(f) <= _PLAN_TOLERANCE_FRACTION * self.scale))

    def merit(self, f) -> float:
        """Size of the final errors in units of the tolerances (the line search's measure)."""
        return float(np.linalg.norm(f / self.scale))

    def boundary_step(self, z, dz) -> float:
        """Largest step length <= 1 that keeps every duration and the coast above
        _BOUNDARY_KEEP of their present values: the parameters never leave the domain where
        the burns are disjoint and inside [0, W], so no start time can go negative."""
        length = 1.0
        margins = [(float(z[i]), float(dz[i])) for i in self.durations]
        margins.append((self.coast(z), -float(np.sum(dz[self.durations]))))
        for value, change in margins:
            if change < 0.0 and value + change < _BOUNDARY_KEEP * value:
                length = min(length, (1.0 - _BOUNDARY_KEEP) * value / -change)
        return length

    def newton(self, z, thrust: float, max_iter: int = _PLAN_MAX_ITER) -> _NewtonRun:
        """Damped Newton from ``z`` with the minimum-norm step (more parameters than conditions).

        Each step is the full Newton step when it reduces the merit, else halved until it does
        (at most _PLAN_MAX_HALVINGS times), and never longer than :meth:`boundary_step`.
        """
        z = np.array(z, dtype=float)
        f = self.residual(self.fly(z, thrust)[2])
        merit = self.merit(f)
        for iteration in range(max_iter + 1):
            if self.converged(f):
                return _NewtonRun(z, True, iteration, f, "converged", self.coast(z))
            if iteration == max_iter:
                break
            jacobian = np.empty((len(f), len(z)))
            for j in range(len(z)):
                dz = np.zeros_like(z)
                dz[j] = self.fd_step[j]
                jacobian[:, j] = (self.residual(self.fly(z + dz, thrust)[2]) - f) / self.fd_step[j]
            # Columns scaled to comparable units (durations over their present value) before the
            # minimum-norm step, so that it trades angle and duration changes evenly.
            col = np.ones(len(z))
            col[self.durations] = np.maximum(np.abs(z[self.durations]), 1.0)
            dz = -col * (np.linalg.pinv(jacobian * col) @ f)
            length = self.boundary_step(z, dz)
            for _ in range(_PLAN_MAX_HALVINGS + 1):
                trial = z + length * dz
                f_trial = self.residual(self.fly(trial, thrust)[2])
                if self.merit(f_trial) < merit:
                    break
                length *= 0.5
            else:
                return _NewtonRun(z, False, iteration + 1, f, "stalled", self.coast(z))
            z, f, merit = trial, f_trial, self.merit(f_trial)
        return _NewtonRun(z, False, max_iter, f, "iterations", self.coast(z))

    def describe(self, run: _NewtonRun, thrust: float) -> str:
        burns = ", ".join(f"[{a:.1f}, {b:.1f}]" for a, b in self.windows(run.z))
        how = {"stalled": f"stalled at iteration {run.iterations} (no step along the Newton direction, "
                          f"halved {_PLAN_MAX_HALVINGS} times, reduced the final errors)",
               "iterations": f"did not converge in {run.iterations} iterations"}[run.reason]
        return (f"Newton {how}: final errors {np.array2string(run.residual, precision=4)} (km, km/s; "
                f"needed {_PLAN_TOLERANCE_FRACTION:g} x the tolerances), burns {burns} s at "
                f"{thrust:.4g} km/s^2 ({thrust / self.scenario.thrust_limit:.3g} x the bound)")


def plan_finite_burns(
    scenario: Scenario,
    parameters: SlidingModeParameters | None = None,
    thrust_fraction: float = PLANNED_THRUST_FRACTION,
    hold: float | None = None,
) -> FiniteBurnReference:
    """A bounded-thrust trajectory from the initial state that meets the enforced target at t_f.

    One finite burn replaces each impulse of the scenario's reference: the burn at t = 0 starts
    at 0, the burn at t_f ends ``hold`` seconds before t_f. Each burn has thrust magnitude
    ``thrust_fraction * thrust_limit`` in a polar direction alpha(t) = alpha_0 + alpha_1 tau
    (tau from -1 to 1 across the burn, alpha from the local horizontal towards +r) and a duration.
    They are found by a damped Newton method with the minimum-norm step (:class:`_BurnPlanner`),
    until the enforced final components are within _PLAN_TOLERANCE_FRACTION of the scenario's
    tolerances. Steps are shortened so that the burns stay disjoint inside [0, t_f - hold] (no
    duration or start time can go negative) and halved until they reduce the final errors.

    Newton starts from the impulses (alpha_0 along each impulse, alpha_1 = 0, duration
    |dv| / thrust). Long burns move the burns' centres far from the impulse times and lose to
    gravity, and that guess can then be too poor: the plan is then found by continuation in the
    thrust, solved first at a thrust high enough for the burns to fill 1/_CONTINUATION_FILL of
    the window (nearly impulsive, where the guess is good), then at thrusts stepped down to the
    planned one, each from the previous solution, the step shrunk where a solve fails.

    Args:
        scenario: the scenario (its enforced components are the conditions).
        parameters: the tracking controller's parameters; they size the default ``hold``
            (default :func:`derived_parameters`).
        thrust_fraction: planned thrust over the bound, in (0, 1].
        hold: coasting time after the last burn, s, in [0, t_f); default
            HOLD_TIME_CONSTANTS / min(lambda).

    Raises:
        BurnsDoNotFitError: when the burns the target needs crowd out the coast in
            [0, t_f - hold] (at the planned thrust, or at a higher one on the way down).
        BurnPlanDivergedError: when Newton does not converge, directly and by continuation; the
            message gives the iteration, the final errors and the burns where it stopped.
        ValueError: for a ``thrust_fraction`` or ``hold`` out of range.
    """
    if not 0.0 < thrust_fraction <= 1.0:
        raise ValueError(f"thrust_fraction must be in (0, 1], got {thrust_fraction!r}")
    parameters = parameters or derived_parameters(scenario)
    if hold is None:
        hold = HOLD_TIME_CONSTANTS / min(parameters.lambda_r, parameters.lambda_theta)
        if not hold < scenario.t_f:
            raise BurnsDoNotFitError(
                f"{scenario.name!r}: t_f = {scenario.t_f:g} s leaves no time for the burns before the "
                f"{hold:g} s settling hold ({HOLD_TIME_CONSTANTS:g} time constants of the slowest sliding "
                "surface) that sliding_mode_strict needs; the request is too short for this method")
    if not 0.0 <= hold < scenario.t_f:
        raise ValueError(f"hold must be in [0, t_f) = [0, {scenario.t_f:g}) s, got {hold!r}")
    planner = _BurnPlanner(scenario, thrust_fraction, hold)
    thrust = planner.thrust

    def plan(z) -> FiniteBurnReference:
        burns, thrusts, states = planner.fly(z, thrust)
        return FiniteBurnReference(planner.times, states, thrusts, burns, scenario.mu,
                                   scenario.max_integration_step)

    guess = planner.impulse_guess(thrust)
    if planner.coast(guess) > 0.0:
        direct = planner.newton(guess, thrust)
        if direct.converged:
            return plan(direct.z)
        direct_note = f"from the impulses: {planner.describe(direct, thrust)}"
    else:
        direct_note = (f"the impulses' burn times at {thrust_fraction:g} x the bound already fill "
                       f"{float(np.sum(guess[planner.durations])):.1f} s of the {planner.window:.1f} s window")

    return plan(_continue_in_thrust(planner, scenario, guess, direct_note).z)


def _continue_in_thrust(planner: "_BurnPlanner", scenario: Scenario, guess: np.ndarray, direct_note: str):
    """The plan by continuation in the thrust (see :func:`plan_finite_burns`): solved first at a
    multiple m of the planned thrust where the burns are nearly impulsive, then at thrusts stepped
    down to the planned one (m = 1), each from the previous solution by a secant predictor in
    log m, the step shrunk where a solve fails. Returns the converged Newton run at m = 1."""
    thrust = planner.thrust
    # Continuation in the thrust: multiplier m on the planned thrust, from nearly impulsive down to 1.
    m = max(2.0, _CONTINUATION_FILL * float(np.sum(guess[planner.durations])) / planner.window)
    run = planner.newton(planner.impulse_guess(m * thrust), m * thrust)
    if not run.converged:
        raise BurnPlanDivergedError(
            f"plan_finite_burns for {scenario.name!r}: no plan even with nearly impulsive burns "
            f"(thrust {m:.3g} x the planned one): {planner.describe(run, m * thrust)}; "
            f"{direct_note}"
        )
    ratio = _CONTINUATION_FIRST_RATIO
    previous = None  # (log m, z) of the solution before ``run``, for the secant predictor
    while m > 1.0:
        m_next = max(1.0, m / ratio)
        if previous is None:
            # The same delta-V at the lower thrust: durations grow by m / m_next.
            z = run.z.copy()
            z[planner.durations] *= m / m_next
        else:
            # Secant predictor in log m through the last two solutions.
            log_m, z_before = previous
            slope = (run.z - z_before) / (math.log(m) - log_m)
            z = run.z + slope * (math.log(m_next) - math.log(m))
            z[planner.durations] = np.maximum(z[planner.durations], run.z[planner.durations])
        if planner.coast(z) <= 0.0:
            z[planner.durations] *= (1.0 - _BOUNDARY_KEEP) * planner.window / float(np.sum(z[planner.durations]))
        attempt = planner.newton(z, m_next * thrust, max_iter=_CONTINUATION_MAX_ITER)
        if attempt.converged:
            previous = (math.log(m), run.z)
            m, run = m_next, attempt
            ratio = min(ratio * ratio, _CONTINUATION_FIRST_RATIO)
            continue
        ratio = math.sqrt(ratio)
        # A window the last solution already fills does not empty at lower thrust: refining the
        # step further cannot help.
        full = run.coast < _FULL_WINDOW_FRACTION * planner.window
        if ratio >= _CONTINUATION_MIN_RATIO and not full:
            continue
        where = (f"the thrust continuation stopped at {m:.4g} x the planned thrust "
                 f"({m * planner.thrust_fraction:.4g} x the bound), solved there with the burns taking "
                 f"{planner.window - run.coast:.1f} s of the window; the next thrust down, "
                 f"{m_next:.4g} x: {planner.describe(attempt, m_next * thrust)}")
        if full or attempt.coast < _FULL_WINDOW_FRACTION * planner.window:
            raise BurnsDoNotFitError(
                f"plan_finite_burns for {scenario.name!r}: the burns do not fit in [0, t_f - hold] = "
                f"[0, {planner.window:.1f}] s without overlapping: {where}. A higher thrust_fraction "
                f"(now {planner.thrust_fraction:g}), a shorter hold (now {planner.hold:.3g} s) or a longer t_f may make "
                "room; the minimum-fuel solver (baselines.fuel_optimal) tells whether the transfer is "
                "feasible at all"
            )
        raise BurnPlanDivergedError(f"plan_finite_burns for {scenario.name!r}: {where}; {direct_note}")
    return run


class StrictSlidingModeController(SlidingModeController):
    """The sliding-mode law on a bounded-thrust reference: every enforced condition met at t_f.

    The paper's reference switches impulsively (Lambert orbit, then final orbit at t_f); a bounded
    thrust needs minutes to follow each switch, so at t_f the paper's run is still far from the
    target. This variant replaces the impulsive reference with one planned per episode by
    :func:`plan_finite_burns` (burns at PLANNED_THRUST_FRACTION of the bound, the last one ending
    a hold time before t_f) and tracks it with the same surfaces and gains; the polar
    angle is in the surface where the scenario enforces it. The reference's own thrust enters
    through x_ddot_d, so Eq. (38) carries it as feed-forward.

    Args:
        scenario: the scenario (or id) it flies, the same one the environment runs.
        parameters: sliding-mode parameters; by default :func:`derived_parameters`.
        thrust_fraction: planned thrust over the bound.
        hold: coasting time after the last planned burn, s (default: see plan_finite_burns).

    Raises:
        SlidingModeStepError: for given ``parameters`` too fast for the control step.
        BurnPlanError: at the first step of an episode whose plan cannot be made (a subclass
            says whether the burns do not fit or Newton diverged).
    """

    name = "sliding_mode_strict"

    def __init__(
        self,
        scenario: Scenario | str,
        parameters: SlidingModeParameters | None = None,
        *,
        thrust_fraction: float = PLANNED_THRUST_FRACTION,
        hold: float | None = None,
    ) -> None:
        super().__init__(scenario, parameters)
        self.thrust_fraction = float(thrust_fraction)
        self.hold = hold
        self._plans: dict[Scenario, FiniteBurnReference] = {}

    @classmethod
    def scenario_for_protocol(cls, scenario: Scenario, protocol: str) -> Scenario:
        """The scenario as it is, under either protocol: this variant is built to meet it at t_f."""
        return ReferenceController.scenario_for_protocol(scenario, protocol)

    def _desired_trajectory(self, scenario: Scenario) -> FiniteBurnReference:
        # Planning takes a fraction of a second: once per distinct start, shared by batch slots.
        if scenario not in self._plans:
            self._plans[scenario] = plan_finite_burns(
                scenario, self.parameters, thrust_fraction=self.thrust_fraction, hold=self.hold
            )
        return self._plans[scenario]
