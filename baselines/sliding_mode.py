"""Sliding-mode control with a boundary layer (Lee & Cochran 1997, Section V and Table 2).

Per channel i of Eq. (43), x_ddot = f(X) + B(X) u with x = [r, theta]:

    s_i = d/dt(x~_i) + lambda_i x~_i,        x~ = x - x_d,
    x_ddot_cmd,i = x_ddot_d,i - lambda_i d/dt(x~_i) - k_i sat(s_i / Phi_i),     (Eqs. 37-38, 42)
    u = B(X)^-1 (x_ddot_cmd - f(X)),   then |u| <= thrust_limit,

with f and B known exactly, so F = 0 and k_i = eta_i (Eq. 40), and the paper's sgn(s/Phi) taken as
s/Phi inside the boundary layer |s| < Phi.

Units of the channels. The paper does not state them; the radial channel can only be km, km/s,
km/s^2. For the circumferential channel both readings were flown (with a prototype of this law),
and the one kept is the one under which Table 2 is a consistent design:

* arc length (kept): s_2 = r (theta~_dot + lambda_2 theta~) in km/s, Phi_2 in km/s, eta_2 in km/s^2.
  Then eta and Phi of both channels are the same kinds of quantity and of sensible size: eta_2 is
  0.0046 g and 3.1 g against bounds of 0.1 g and 1 g (3.1 g > 1 g is what keeps Example 2's kick
  at the bound until |s_2| < Phi_2), Phi_2 is 14 m/s and 50 m/s against initial |s_2| of 161 m/s
  and 1368 m/s, so the switching term acts and the layer is crossed at the end of each burn. The
  in-layer bandwidths eta/Phi of the two channels are alike within each example (1.8e-3 and
  3.2e-3 /s; 0.14 and 0.6 /s). And since B = 1 for this channel, "k multiplies the channel
  acceleration" and "k multiplies the thrust" are the same thing: that ambiguity disappears.
* rad: Phi_2 = 0.014 and 0.05 rad/s would be 12 and 690 times the orbital rate itself, and
  |s_2| / Phi_2 stays below 2e-3 in both examples: the layer is never left. With k multiplying the
  thrust, eta_2 and Phi_2 then have no effect at all (doubling or halving them changes nothing),
  and without the -lambda_2 theta~_dot term below Example 2's kick never happens (0.03 km/s spent
  by t_f, the rate error untouched);
  with k multiplying the angular acceleration, eta_2 = 0.03 rad/s^2 is 1265 km/s^2 of thrust.

The printed totals do not separate the readings (each variant that flies at all lands within
0.2 % of every other), so the choice rests on the magnitudes above.

The polar angle free (``scenario.enforced[1]`` False, as in the paper protocol): the angular
position error is dropped from the surface, s_2 = r theta~_dot, while Eq. (38) keeps its
-lambda_2 theta~_dot term; that is Eqs. (37)-(38) with theta~ set to zero, the reference angle
re-anchored to the measured one at every step ("solved as an angular position-free problem by
manipulating the parameters"). Inside the layer the rate error then decays at
lambda_2 + eta_2/Phi_2. Dropping that term too (s_2 = r theta~_dot with only the switching term)
leaves Example 1's rate error relaxing at eta_2/Phi_2 alone, and the radial channel then fights
the mismatched centrifugal term for hours: about 1.6 km/s, nearly five times the printed total. Keeping
theta~ in the surface instead makes Example 2 chase the 95 km it falls behind during the kick:
about 1.73 km/s against the printed 1.383.

Two controllers:

* :class:`SlidingModeController`, the paper's: it tracks the scenario's reference (the Lambert
  orbit, then the final orbit after t_f; or the final orbit from t = 0 in Example 2). Run it on
  :func:`paper_protocol_scenario` to reproduce the paper's runs.
* :class:`StrictSlidingModeController`: the same law tracking a reference that a bounded thrust
  can fly, planned once per episode (:func:`plan_finite_burns`), so that every enforced final
  condition is met at t_f.

Units: km, s, rad, km/s, rad/s, km/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from baselines.base import ReferenceController, saturate
from orbit_env import Scenario, decode_observation, get_scenario, kepler_propagate
from orbit_env.dynamics import rk4_zoh, substeps_for

# -- Table 2 --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SlidingModeParameters:
    """Sliding-surface and switching parameters of the two channels (Table 2).

    Attributes:
        lambda_r: slope of the radial surface s_1 = r~_dot + lambda_r r~, 1/s.
        lambda_theta: slope of the circumferential surface, 1/s.
        eta_r: radial switching gain k_1 = eta_1, km/s^2.
        eta_theta: circumferential switching gain k_2 = eta_2 (arc-length channel), km/s^2.
        phi_r: radial boundary-layer thickness, km/s.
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


#: Table 2 of Lee & Cochran (1997), by the scenario that is each example.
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


def table2_parameters(scenario: Scenario | str) -> SlidingModeParameters:
    """Table 2's column for ``scenario`` (paper-leo: Example 1, paper-geo: Example 2).

    Raises:
        ValueError: for any other scenario; pass ``parameters=`` to the controller instead.
    """
    name = scenario if isinstance(scenario, str) else scenario.name
    try:
        return TABLE2[name]
    except KeyError:
        raise ValueError(
            f"Table 2 has sliding-mode parameters for {sorted(TABLE2)} only, not {name!r}; "
            "pass parameters=SlidingModeParameters(...) explicitly"
        ) from None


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
        parameters: the sliding-mode parameters the overrun is sized for (default Table 2's).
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
        parameters = parameters or table2_parameters(scenario)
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
        parameters: sliding-mode parameters; by default Table 2's column for the scenario.

    The polar angle enters the circumferential surface only where the scenario enforces it
    (``scenario.enforced[1]``). Thrust is returned in km/s^2, bounded in magnitude by
    ``scenario.thrust_limit`` with its direction kept.
    """

    name = "sliding_mode"

    def __init__(self, scenario: Scenario | str, parameters: SlidingModeParameters | None = None) -> None:
        super().__init__(scenario)
        self.parameters = parameters if parameters is not None else table2_parameters(self.scenario)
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
        # u = B(X)^-1 (x_ddot_cmd - f(X)), B = diag(1, 1/r), f of Eq. (43).
        u_r = rdd_cmd - (r * theta_dot * theta_dot - mu / (r * r))
        u_theta = r * (thdd_cmd + 2.0 * r_dot * theta_dot / r)
        return saturate(np.array([u_r, u_theta]), memory.scenario.thrust_limit)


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
        return float(np.sum(np.hypot(self.thrusts[:, 0], self.thrusts[:, 1]) * np.diff(self.times)))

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
        r, _, r_dot, theta_dot = x_d
        xdd_d = np.array([
            r * theta_dot * theta_dot - self.mu / (r * r) + u[0],
            (u[1] - 2.0 * r_dot * theta_dot) / r,
        ])
        return np.asarray(x_d, dtype=float), xdd_d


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
    (tau from -1 to 1 across the burn, alpha from the local horizontal towards +r) and a duration;
    these are found by Newton's method with the minimum-norm step, started from the impulses
    (alpha_0 along each impulse, alpha_1 = 0, duration |dv| / thrust), until the enforced final
    components are within a small fraction of the scenario's tolerances.

    Args:
        scenario: the scenario (its enforced components are the conditions).
        parameters: the tracking controller's parameters; they size the default ``hold``.
        thrust_fraction: planned thrust over the bound, in (0, 1].
        hold: coasting time after the last burn, s; default HOLD_TIME_CONSTANTS / min(lambda).

    Raises:
        ValueError: when the burns do not fit in [0, t_f - hold] or Newton does not converge.
    """
    if not 0.0 < thrust_fraction <= 1.0:
        raise ValueError(f"thrust_fraction must be in (0, 1], got {thrust_fraction!r}")
    parameters = parameters or table2_parameters(scenario)
    if hold is None:
        hold = HOLD_TIME_CONSTANTS / min(parameters.lambda_r, parameters.lambda_theta)
    mu, t_f = scenario.mu, scenario.t_f
    accel = thrust_fraction * scenario.thrust_limit
    # The environment's grid up to t_f (a step ends exactly there); the plan coasts after it.
    times = np.array([0.0] + [t for t in scenario.step_end_times() if t <= scenario.t_f])
    steps = np.diff(times)
    substeps = [substeps_for(h, scenario.max_integration_step) for h in steps]
    x0 = tuple(scenario.initial_state)
    target = np.asarray(scenario.target_state)
    enforced = np.asarray(scenario.enforced)

    reference = scenario.reference_trajectory
    guesses = []  # per burn: (anchored at the start?, alpha_0, duration)
    for t_burn, dv in zip(reference.burn_times, reference.burn_delta_v):
        theta = float(reference.state(min(t_burn, t_f))[1])
        radial = dv[0] * math.cos(theta) + dv[1] * math.sin(theta)
        along = -dv[0] * math.sin(theta) + dv[1] * math.cos(theta)
        guesses.append((t_burn < 0.5 * t_f, math.atan2(radial, along), math.hypot(radial, along) / accel))
    z = np.array([v for _, alpha, duration in guesses for v in (alpha, 0.0, duration)])
    anchored = [start for start, _, _ in guesses]

    def windows(z):
        out = []
        for i, start_anchored in enumerate(anchored):
            duration = z[3 * i + 2]
            out.append((0.0, duration) if start_anchored else (t_f - hold - duration, t_f - hold))
        return out

    def fly(z):
        burns = windows(z)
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
                thrusts[k] += share * accel * np.array([math.sin(alpha), math.cos(alpha)])
        states = np.empty((len(times), 4))
        states[0] = x0
        x = x0
        for k, (h, m) in enumerate(zip(steps, substeps)):
            x = rk4_zoh(*x, thrusts[k, 0], thrusts[k, 1], h, m, mu)
            states[k + 1] = x
        return burns, thrusts, states

    def residual(states):
        r, theta, r_dot, theta_dot = states[-1]
        r_f = target[0]
        d_theta = (theta - target[1] + math.pi) % (2.0 * math.pi) - math.pi
        # Positions in km, velocities in km/s; the Newton step solves these exactly, so their
        # relative scaling matters only to the stopping test below.
        full = np.array([r - r_f, r_f * d_theta, r_dot - target[2], r_f * (theta_dot - target[3])])
        return full[enforced]

    scale = np.array(
        [scenario.position_tolerance, scenario.position_tolerance,
         scenario.velocity_tolerance, scenario.velocity_tolerance]
    )[enforced]
    # Finite-difference steps: rad for the angles, s for the durations.
    h = np.array([1e-6, 1e-6, 1e-3] * len(anchored))
    for _ in range(_PLAN_MAX_ITER):
        burns, thrusts, states = fly(z)
        _check_windows(burns, t_f, hold)
        f = residual(states)
        if np.all(np.abs(f) <= _PLAN_TOLERANCE_FRACTION * scale):
            return FiniteBurnReference(times, states, thrusts, burns, mu, scenario.max_integration_step)
        jacobian = np.empty((len(f), len(z)))
        for j in range(len(z)):
            dz = np.zeros_like(z)
            dz[j] = h[j]
            jacobian[:, j] = (residual(fly(z + dz)[2]) - f) / h[j]
        # Columns scaled to comparable units (durations over their nominal value) before the
        # minimum-norm step, so that it trades angle and duration changes evenly.
        col = np.where(np.arange(len(z)) % 3 == 2, np.maximum(np.abs(z), 1.0), 1.0)
        z = z - col * (np.linalg.pinv(jacobian * col) @ f)
    raise ValueError(f"plan_finite_burns: Newton did not converge for {scenario.name!r} (final errors {f})")


def _check_windows(burns, t_f: float, hold: float) -> None:
    edges = sorted(burns)
    if edges[0][0] < 0.0 or edges[-1][1] > t_f - hold + 1e-9 or any(
        a[1] > b[0] for a, b in zip(edges, edges[1:])
    ) or any(end <= start for start, end in edges):
        raise ValueError(
            f"plan_finite_burns: burns {edges} do not fit in [0, t_f - hold] = [0, {t_f - hold:.1f}] s "
            "without overlapping; raise the thrust fraction or shorten the hold"
        )


class StrictSlidingModeController(SlidingModeController):
    """The sliding-mode law on a bounded-thrust reference: every enforced condition met at t_f.

    The paper's reference switches impulsively (Lambert orbit, then final orbit at t_f); a bounded
    thrust needs minutes to follow each switch, so at t_f the paper's run is still far from the
    target. This variant replaces the impulsive reference with one planned per episode by
    :func:`plan_finite_burns` (burns at PLANNED_THRUST_FRACTION of the bound, the last one ending
    a hold time before t_f) and tracks it with the same surfaces and Table 2 gains; the polar
    angle is in the surface where the scenario enforces it. The reference's own thrust enters
    through x_ddot_d, so Eq. (38) carries it as feed-forward.

    Args:
        scenario: the scenario (or id) it flies, the same one the environment runs.
        parameters: sliding-mode parameters; by default Table 2's column for the scenario.
        thrust_fraction: planned thrust over the bound.
        hold: coasting time after the last planned burn, s (default: see plan_finite_burns).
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
