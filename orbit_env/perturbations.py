"""Model error and disturbances for robustness tests: an environment option, off by default.

:class:`PerturbedOrbitTransferEnv` is :class:`~orbit_env.env.OrbitTransferEnv` with a
:class:`PerturbationConfig`. Each perturbation is a separate field, off by default, and they
compose freely; :data:`PRESETS` holds ``"none"``, ``"realistic"`` and ``"harsh"`` (the values and
their sources are in ``docs/perturbations.md``). With no perturbation on, ``reset`` and ``step``
are the parent's own, so observations, rewards and infos are bit-identical to the unperturbed
environment (the shipped PPO models depend on that).

Units: km, s, rad, km/s, rad/s, km/s^2 in the physics, as everywhere in ``orbit_env``; the
configuration takes the units engineers quote (%, degrees, m, mm/s, s of specific impulse) and
says so in each field's name or docstring.

The models, in the order a command passes through them on each control step k
(t_k to t_{k+1}, length dt):

1. **Control delay** (``control_delay_steps = d``): the command applied over step k is the one
   given at step k - d; the first d steps apply zero thrust (nothing has arrived yet).
2. **Missed thrust** (``missed_thrust_probability``, ``missed_thrust_duration``): with the given
   probability per episode, one window [t_s, t_s + D) with D uniform in
   ``missed_thrust_duration`` (fractions of t_f) and t_s uniform in [0, t_f - D]; a control step
   whose midpoint lies in the window applies zero thrust.
3. **Thrust limit**: the command a (|a| <= 1) asks for u_cmd = a * u_max(t_k). Without
   propellant modelling u_max is the scenario's constant ``thrust_limit``. With
   ``specific_impulse_s`` set, the engine gives a constant force F = m_0 * thrust_limit, so
   u_max(t_k) = thrust_limit * m_0 / m_k rises as propellant is spent (a is the throttle).
4. **Actuator errors**: u = (1 + b_m + n_m,k) * R(b_p + n_p,k) u_cmd, R the in-plane rotation,
   b_m ~ N(0, sigma_bm) and b_p ~ N(0, sigma_bp) drawn once per episode (this spacecraft's
   calibration and alignment error), n_m,k ~ N(0, sigma_nm) and n_p,k ~ N(0, sigma_np) each step.
   The factor is floored at 0 (a thruster does not push backwards). The applied thrust is *not*
   clipped back to u_max: a thruster's magnitude error acts on what it delivers, and clipping it
   would leave a saturated (bang-bang) command only the negative half of the error. So
   |u| <= (1 + b_m + n_m,k) u_max; the bound still holds for ``info["commanded_thrust"]``.
5. **Finite propellant**: mass ratio mu_k = m_k / m_0 follows the rocket equation for the
   acceleration held over the step, mu_{k+1} = mu_k exp(-|u| dt / (I_sp g_0)) (exact for a
   constant acceleration magnitude: dm/dt = -m |u| / (I_sp g_0)). The propellant load is
   ``propellant_budget`` times the scenario's impulsive delta-V, i.e. the dry mass ratio is
   mu_dry = exp(-budget * dv_ref / (I_sp g_0)); a step that would go below it is cut to the
   delta-V left, I_sp g_0 ln(mu_k / mu_dry), and thrust is zero after.
6. **J2** (``j2``): the equatorial-plane J2 acceleration -(3/2) J2 mu R_E^2 / r^4, radial, is
   added to the equations of motion inside the RK4 integration (:func:`j2_radial_acceleration`).
7. **Navigation error** (``position_noise_m``, ``velocity_noise_mm_s``): each observation is
   encoded from the true state plus independent Gaussian errors on each inertial Cartesian
   component of position and velocity, as a GNSS navigation solution has them; the true state
   is integrated and reported in ``info["state"]``, the one the policy saw in
   ``info["navigation_state"]``.

Delta-V (``info["delta_v"]``, the fuel reward) counts the *applied* thrust: that is what burns
propellant. Seeding: ``reset(seed=s)`` reseeds every draw (the episode constants and the per-step
noises) from ``s``, each perturbation from its own stream (``numpy.random.SeedSequence(s).spawn``),
so turning one perturbation on does not change the draws of another, and the environment's own
``np_random`` (a family's scenario draw) is the unperturbed one's. ``reset()`` without a seed
continues the streams.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from orbit_env import errors
from orbit_env.constants import G0, R_EARTH
from orbit_env.dynamics import equations_of_motion, rk4_zoh, state_derivative, substeps_for, thrust_magnitude
from orbit_env.env import (
    OrbitTransferEnv,
    clip_start_observations,
    encode_observation,
    fuel_reference,
)
from orbit_env.errors import OrbitEnvInputError
from orbit_env.kepler import polar_of_cartesian_arrays, polar_to_cartesian
from orbit_env.scenarios import ScenarioLike

__all__ = [
    "J2_EARTH", "PRESETS", "EpisodeDraws", "PerturbationConfig", "PerturbationModel", "PerturbedOrbitTransferEnv",
    "j2_radial_acceleration", "navigation_solutions", "perturbation_config", "perturbed_state_derivative", "rk4_zoh_j2",
]

#: Earth's second zonal harmonic J2 (dimensionless). Source: Curtis, *Orbital Mechanics for
#: Engineering Students*, Table 4.3 (1.08263e-3); the EGM96/WGS 84 normalized C20 gives
#: J2 = 1.0826267e-3, the same to the digits quoted.
J2_EARTH: float = 1.08263e-3

#: Largest accepted 1-sigma magnitude error, fraction of the command (beyond it the factor's floor
#: at zero would dominate the statistics).
_MAX_MAGNITUDE_SIGMA = 0.3
#: Largest accepted 1-sigma pointing error, degrees.
_MAX_POINTING_SIGMA_DEG = 45.0
#: Largest accepted navigation errors (1 sigma per axis): 1000 km and 1 km/s, far beyond any
#: navigation source, to keep the noisy state finite and on the right side of the focus.
_MAX_POSITION_NOISE_M = 1e6
_MAX_VELOCITY_NOISE_MM_S = 1e6
#: Largest accepted control delay, steps.
_MAX_DELAY_STEPS = 1000


def j2_radial_acceleration(r: float, mu: float, j2: float = J2_EARTH, radius: float = R_EARTH) -> float:
    """Radial J2 acceleration in the equatorial plane, km/s^2 (negative: towards the centre).

    From the zonal potential U = (mu / r) [1 - J2 (R/r)^2 P2(sin phi)] with P2(0) = -1/2 in the
    equatorial plane (phi = 0): U = mu / r + J2 mu R^2 / (2 r^3), so the extra radial
    acceleration is dU/dr + mu / r^2 = -(3/2) J2 mu R^2 / r^4, and there is no out-of-plane or
    circumferential part (Curtis, Ch. 12, J2 perturbing acceleration, with z = 0). Plain floats,
    unchecked (it is on the integrator's hot path).

    Args:
        r: radius, km.
        mu: gravitational parameter, km^3/s^2.
        j2: the zonal coefficient (dimensionless), default Earth's.
        radius: the body's equatorial radius R, km, default Earth's.
    """
    r2 = r * r
    return -1.5 * j2 * mu * radius * radius / (r2 * r2)


def perturbed_state_derivative(state, thrust, mu: float, j2: float = J2_EARTH) -> np.ndarray:
    """X_dot of Eqs. (1)-(2) plus the equatorial J2 radial acceleration (km, rad, km/s, rad/s, km/s^2).

    Checked like :func:`orbit_env.dynamics.state_derivative` (OrbitEnvInputError for bad input).
    """
    derivative = state_derivative(state, thrust, mu)
    derivative[2] += j2_radial_acceleration(float(state[0]), mu, errors.real_number(j2, "j2", low=0.0))
    return derivative


def _derivative_j2(r, theta, r_dot, theta_dot, u_r, u_theta, mu, j2):
    # The paper's f(X) + B u from its one home, plus the J2 term in r_ddot.
    a, b, c, d = equations_of_motion(r, theta, r_dot, theta_dot, u_r, u_theta, mu)
    return a, b, c + j2_radial_acceleration(r, mu, j2), d


def rk4_zoh_j2(r, theta, r_dot, theta_dot, u_r, u_theta, duration, n_substeps, mu, j2=J2_EARTH):
    """:func:`orbit_env.dynamics.rk4_zoh` with the equatorial J2 acceleration in the dynamics.

    The same classical RK4 over ``n_substeps`` equal sub-steps with the polar thrust (km/s^2)
    held; with ``j2 = 0`` the result equals ``rk4_zoh`` bit for bit (the J2 term is then -0.0).
    Plain floats, or arrays of copies (arithmetic only: the batched environment's form), unchecked
    (the environment's hot path).
    """
    h = duration / n_substeps
    half = 0.5 * h
    sixth = h / 6.0
    for _ in range(n_substeps):
        a1, b1, c1, d1 = _derivative_j2(r, theta, r_dot, theta_dot, u_r, u_theta, mu, j2)
        a2, b2, c2, d2 = _derivative_j2(
            r + half * a1, theta + half * b1, r_dot + half * c1, theta_dot + half * d1, u_r, u_theta, mu, j2
        )
        a3, b3, c3, d3 = _derivative_j2(
            r + half * a2, theta + half * b2, r_dot + half * c2, theta_dot + half * d2, u_r, u_theta, mu, j2
        )
        a4, b4, c4, d4 = _derivative_j2(
            r + h * a3, theta + h * b3, r_dot + h * c3, theta_dot + h * d3, u_r, u_theta, mu, j2
        )
        r += sixth * (a1 + 2.0 * (a2 + a3) + a4)
        theta += sixth * (b1 + 2.0 * (b2 + b3) + b4)
        r_dot += sixth * (c1 + 2.0 * (c2 + c3) + c4)
        theta_dot += sixth * (d1 + 2.0 * (d2 + d3) + d4)
    return r, theta, r_dot, theta_dot


@dataclass(frozen=True)
class PerturbationConfig:
    """Which perturbations are on, and how strong; every field's default is "off".

    Attributes:
        j2: add the equatorial J2 radial acceleration -(3/2) J2 mu R_E^2 / r^4 (Earth's J2 and
            radius; meaningful for Earth-centred scenarios).
        thrust_magnitude_bias_pct: 1-sigma of the per-episode thrust magnitude bias, % of command.
        thrust_magnitude_noise_pct: 1-sigma of the per-step thrust magnitude noise, % of command.
        pointing_bias_deg: 1-sigma of the per-episode in-plane thrust pointing bias, degrees.
        pointing_noise_deg: 1-sigma of the per-step in-plane pointing noise, degrees.
        missed_thrust_probability: chance of one missed-thrust window per episode, in [0, 1].
        missed_thrust_duration: (shortest, longest) window length as fractions of t_f; the length
            is drawn uniformly between them.
        position_noise_m: 1-sigma navigation error on each inertial position component, m.
        velocity_noise_mm_s: 1-sigma navigation error on each inertial velocity component, mm/s.
        specific_impulse_s: I_sp of the engine, s; None models no mass change (constant
            acceleration bound, the paper's model).
        propellant_budget: propellant loaded, as the delta-V it gives divided by the scenario's
            impulsive delta-V (dimensionless, > 0); used only with ``specific_impulse_s``.
        control_delay_steps: whole control steps between a command and its application.

    Invalid values raise :class:`~orbit_env.errors.OrbitEnvInputError` naming the field.
    """

    j2: bool = False
    thrust_magnitude_bias_pct: float = 0.0
    thrust_magnitude_noise_pct: float = 0.0
    pointing_bias_deg: float = 0.0
    pointing_noise_deg: float = 0.0
    missed_thrust_probability: float = 0.0
    missed_thrust_duration: tuple[float, float] = (0.0, 0.0)
    position_noise_m: float = 0.0
    velocity_noise_mm_s: float = 0.0
    specific_impulse_s: float | None = None
    propellant_budget: float = 2.0
    control_delay_steps: int = 0

    def __post_init__(self) -> None:
        check = object.__setattr__
        check(self, "j2", errors.boolean(self.j2, "j2"))
        pct_high = 100.0 * _MAX_MAGNITUDE_SIGMA
        for name, high in (
            ("thrust_magnitude_bias_pct", pct_high), ("thrust_magnitude_noise_pct", pct_high),
            ("pointing_bias_deg", _MAX_POINTING_SIGMA_DEG), ("pointing_noise_deg", _MAX_POINTING_SIGMA_DEG),
            ("position_noise_m", _MAX_POSITION_NOISE_M), ("velocity_noise_mm_s", _MAX_VELOCITY_NOISE_MM_S),
        ):
            check(self, name, errors.real_number(getattr(self, name), name, low=0.0, high=high))
        check(self, "missed_thrust_probability", errors.real_number(
            self.missed_thrust_probability, "missed_thrust_probability", low=0.0, high=1.0))
        duration = self.missed_thrust_duration
        if isinstance(duration, (str, bytes)) or not hasattr(duration, "__len__") or len(duration) != 2:
            raise OrbitEnvInputError(
                f"missed_thrust_duration must be a pair (shortest, longest) of fractions of t_f in [0, 1]; "
                f"got {errors.describe(duration)}")
        low = errors.real_number(duration[0], "missed_thrust_duration[0]", "of t_f", low=0.0, high=1.0)
        high = errors.real_number(duration[1], "missed_thrust_duration[1]", "of t_f", low=low, high=1.0)
        check(self, "missed_thrust_duration", (low, high))
        if self.specific_impulse_s is not None:
            check(self, "specific_impulse_s", errors.real_number(
                self.specific_impulse_s, "specific_impulse_s", "s", low=1.0, high=1e6))
        check(self, "propellant_budget", errors.real_number(
            self.propellant_budget, "propellant_budget", "x impulsive delta-V", low=0.0, high=1e3,
            low_inclusive=False))
        check(self, "control_delay_steps", errors.integer(
            self.control_delay_steps, "control_delay_steps", low=0, high=_MAX_DELAY_STEPS))

    @property
    def actuator_errors(self) -> bool:
        """Whether any thrust magnitude or pointing error is on."""
        return any((self.thrust_magnitude_bias_pct, self.thrust_magnitude_noise_pct,
                    self.pointing_bias_deg, self.pointing_noise_deg))

    @property
    def navigation_errors(self) -> bool:
        """Whether the observation carries navigation error."""
        return bool(self.position_noise_m or self.velocity_noise_mm_s)

    @property
    def active(self) -> bool:
        """Whether anything differs from the unperturbed environment's step."""
        return (self.j2 or self.actuator_errors or self.navigation_errors or self.missed_thrust_probability > 0.0
                or self.specific_impulse_s is not None or self.control_delay_steps > 0)

    def as_dict(self) -> dict[str, Any]:
        """Every field by name, JSON-ready (the duration pair as a list)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}

    def replace(self, **changes) -> "PerturbationConfig":
        """A validated copy with some fields changed."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise OrbitEnvInputError(f"unknown perturbation fields {unknown}; known: {sorted(known)}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return PerturbationConfig(**values)


#: The presets; each value is justified, with its source or marked a judgement, in
#: docs/perturbations.md.
PRESETS: dict[str, PerturbationConfig] = {
    "none": PerturbationConfig(),
    "realistic": PerturbationConfig(
        j2=True,
        thrust_magnitude_bias_pct=1.0, thrust_magnitude_noise_pct=0.5,
        pointing_bias_deg=0.5, pointing_noise_deg=0.1,
        missed_thrust_probability=0.1, missed_thrust_duration=(0.01, 0.05),
        position_noise_m=10.0, velocity_noise_mm_s=10.0,
        specific_impulse_s=300.0, propellant_budget=1.5,
        control_delay_steps=0,
    ),
    "harsh": PerturbationConfig(
        j2=True,
        thrust_magnitude_bias_pct=3.0, thrust_magnitude_noise_pct=2.0,
        pointing_bias_deg=2.0, pointing_noise_deg=0.5,
        missed_thrust_probability=0.5, missed_thrust_duration=(0.05, 0.15),
        position_noise_m=100.0, velocity_noise_mm_s=100.0,
        specific_impulse_s=220.0, propellant_budget=1.15,
        control_delay_steps=1,
    ),
}


def perturbation_config(perturbations: "PerturbationConfig | str | None") -> PerturbationConfig:
    """A preset name, a PerturbationConfig, or None (= ``"none"``) as a PerturbationConfig."""
    if perturbations is None:
        return PRESETS["none"]
    if isinstance(perturbations, PerturbationConfig):
        return perturbations
    if isinstance(perturbations, str) and perturbations in PRESETS:
        return PRESETS[perturbations]
    raise OrbitEnvInputError(
        f"perturbations must be a PerturbationConfig, None or one of {sorted(PRESETS)}; "
        f"got {errors.describe(perturbations)}")


@dataclass(frozen=True)
class EpisodeDraws:
    """The per-episode constants drawn at reset.

    Attributes:
        magnitude_bias: thrust magnitude bias b_m, fraction of command.
        pointing_bias_rad: in-plane pointing bias b_p, rad (positive: counter-clockwise, from
            radial towards circumferential).
        missed_thrust_window: (start, end) of the missed-thrust window, s, or None.
        dry_mass_ratio: m_dry / m_0 (1.0 without propellant modelling).
    """

    magnitude_bias: float
    pointing_bias_rad: float
    missed_thrust_window: tuple[float, float] | None
    dry_mass_ratio: float


# Stream indices of SeedSequence(seed).spawn(...): one per perturbation, so that turning one on
# leaves the others' draws unchanged.
_ACTUATOR, _MISSED, _NAVIGATION = 0, 1, 2
_N_STREAMS = 3


#: The largest propellant delta-V a config may load, in exhaust velocities (ln m_0 / m_dry): 20
#: is a dry mass of 2e-9 m_0, beyond any vehicle; more underflows the mass to zero.
MAX_LOG_MASS_RATIO = 20.0


def dry_mass_ratio(config: PerturbationConfig, scenario) -> float:
    """m_dry / m_0 = exp(-propellant_budget * dv_ref / (I_sp g_0)) for ``scenario`` (1.0 without
    propellant modelling); an :class:`~orbit_env.errors.OrbitEnvInputError` beyond
    :data:`MAX_LOG_MASS_RATIO`."""
    if config.specific_impulse_s is None:
        return 1.0
    log_ratio = config.propellant_budget * fuel_reference(scenario) / (config.specific_impulse_s * G0)
    if not log_ratio <= MAX_LOG_MASS_RATIO:
        raise errors.OrbitEnvInputError(
            f"specific_impulse_s {config.specific_impulse_s!r} s with propellant_budget {config.propellant_budget!r} "
            f"loads {log_ratio:.3g} exhaust velocities of delta-V on {getattr(scenario, 'name', scenario)!r} "
            f"(ln m_0/m_dry); at most {MAX_LOG_MASS_RATIO:g} allowed: raise the I_sp or lower the budget")
    return math.exp(-log_ratio)


class PerturbationModel:
    """One spacecraft's perturbations: its seeded draws and what a step carries to the next.

    The models of the module docstring, for one copy of the environment, on plain floats:
    :class:`PerturbedOrbitTransferEnv` holds one, :class:`orbit_env.vector.BatchedOrbitTransferEnv`
    one per copy, so both fly the same perturbations bit for bit.

    Args:
        config: the perturbations (an active :class:`PerturbationConfig`).

    Attributes (after :meth:`start_episode`): ``draws`` (:class:`EpisodeDraws`), ``mass_ratio``
    (m / m_0 now), and of the last step (or the reset): ``commanded`` (command times u_max(t_k),
    km/s^2), ``thrust_limit`` (u_max(t_k), km/s^2), ``missed`` (whether it fell in the window).
    """

    def __init__(self, config: PerturbationConfig) -> None:
        self.config = config
        self._streams: list[np.random.Generator] | None = None
        self.draws: EpisodeDraws | None = None
        # The step's constants, once (it runs per copy and step).
        self._actuator_errors = config.actuator_errors
        self._magnitude_noise = 0.01 * config.thrust_magnitude_noise_pct  # fraction of command
        self._pointing_noise = math.radians(config.pointing_noise_deg)  # rad
        self._exhaust_velocity = None if config.specific_impulse_s is None else config.specific_impulse_s * G0  # km/s

    def reseed(self, seed: int | None) -> None:
        """Restart every stream from ``seed`` (None: fresh entropy)."""
        self._streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(_N_STREAMS)]

    def start_episode(self, scenario, thrust_limit: float) -> EpisodeDraws:
        """Draw the episode's constants for ``scenario`` (thrust bound ``thrust_limit``, km/s^2)."""
        if self._streams is None:
            self.reseed(None)
        config = self.config
        actuator, missed = self._streams[_ACTUATOR], self._streams[_MISSED]
        # Both biases are drawn even when one sigma is zero, so the other's draw does not move.
        magnitude_bias = 0.01 * config.thrust_magnitude_bias_pct * float(actuator.standard_normal())
        pointing_bias = math.radians(config.pointing_bias_deg) * float(actuator.standard_normal())
        window = None
        hit, length_unit, start_unit = (float(v) for v in missed.random(3))
        if hit < config.missed_thrust_probability:
            low, high = config.missed_thrust_duration
            t_f = scenario.t_f
            length = (low + (high - low) * length_unit) * t_f
            start = start_unit * (t_f - length)
            window = (start, start + length)
        dry = dry_mass_ratio(config, scenario)
        self.draws = EpisodeDraws(magnitude_bias, pointing_bias, window, dry)
        self.mass_ratio = 1.0
        self._pending = deque([(0.0, 0.0)] * config.control_delay_steps)
        self.thrust_limit = thrust_limit
        self.commanded = (0.0, 0.0)
        self.missed = False
        return self.draws

    def thrust(self, a_r: float, a_theta: float, t: float, t_next: float, thrust_limit: float) -> tuple[float, float]:
        """The thrust (km/s^2) applied over [t, t_next] s for the normalized command (a_r, a_theta)
        (|a| <= 1) under the bound ``thrust_limit`` km/s^2: models 1-5 of the module docstring,
        the mass spent booked."""
        draws = self.draws
        duration = t_next - t
        # u_max(t_k) = F / m_k with F = m_0 * thrust_limit: the bound rises as mass is spent.
        u_max = thrust_limit / self.mass_ratio
        self.commanded = (a_r * u_max, a_theta * u_max)
        self.thrust_limit = u_max
        if self._pending:  # a control delay of len(self._pending) steps
            self._pending.append((a_r, a_theta))
            a_r, a_theta = self._pending.popleft()
        window = draws.missed_thrust_window
        midpoint = 0.5 * (t + t_next)
        self.missed = window is not None and window[0] <= midpoint < window[1]
        if self.missed:
            a_r = a_theta = 0.0
        u_r, u_theta = a_r * u_max, a_theta * u_max
        if self._actuator_errors:
            # Per-step noises drawn every step (also when the command is zero) so the stream's
            # position depends only on the step count.
            noise_m, noise_p = self._streams[_ACTUATOR].standard_normal(2).tolist()
            factor = max(0.0, 1.0 + draws.magnitude_bias + self._magnitude_noise * noise_m)
            angle = draws.pointing_bias_rad + self._pointing_noise * noise_p
            c, s = math.cos(angle), math.sin(angle)
            u_r, u_theta = factor * (c * u_r - s * u_theta), factor * (s * u_r + c * u_theta)
        ve = self._exhaust_velocity
        if ve is not None:
            magnitude = thrust_magnitude(u_r, u_theta)
            left = self.mass_ratio / draws.dry_mass_ratio
            available = ve * math.log(left) if left > 1.0 else 0.0  # delta-V left, km/s
            if magnitude * duration > available:
                # Out of propellant within this step: burn what is left, spread over the step.
                scale = available / (magnitude * duration) if magnitude > 0.0 else 0.0
                u_r, u_theta = u_r * scale, u_theta * scale
                self.mass_ratio = draws.dry_mass_ratio
            else:
                self.mass_ratio *= math.exp(-magnitude * duration / ve)
        return u_r, u_theta

    def navigation_noise(self) -> np.ndarray:
        """The next four standard normal draws of the navigation stream (x, y, v_x, v_y)."""
        return self._streams[_NAVIGATION].standard_normal(4)


def navigation_solutions(states: np.ndarray, noises: np.ndarray, config: PerturbationConfig) -> np.ndarray:
    """The true polar ``states`` (n, 4) as a navigation solution sees them, shape (n, 4).

    Each inertial Cartesian component gets its standard normal draw of ``noises`` (n, 4: x, y,
    v_x, v_y) times the config's 1-sigma (m, mm/s); the angle stays on its true state's branch.
    """
    position, velocity = polar_to_cartesian(states)
    position = position + noises[:, :2] * (config.position_noise_m * 1e-3)  # m -> km
    velocity = velocity + noises[:, 2:] * (config.velocity_noise_mm_s * 1e-6)  # mm/s -> km/s
    return np.stack(polar_of_cartesian_arrays(position[:, 0], position[:, 1], velocity[:, 0], velocity[:, 1],
                                              states[:, 1]), axis=-1)


class PerturbedOrbitTransferEnv(OrbitTransferEnv):
    """:class:`~orbit_env.env.OrbitTransferEnv` flown under model error and disturbances.

    Args:
        scenario: as for OrbitTransferEnv (a registered id, a Scenario or a ScenarioFamily).
        perturbations: a :class:`PerturbationConfig`, a preset name of :data:`PRESETS`, or None
            (no perturbation: the parent's behaviour bit for bit).
        control_step, terminal_weight, render_mode: as for OrbitTransferEnv.

    The models and their order are in the module docstring. Spaces, rewards and episode end are
    the parent's; ``info`` adds, when a perturbation is on: ``commanded_thrust`` (the command
    given this step times u_max(t_k), km/s^2, magnitude <= u_max), ``thrust`` (the applied
    thrust, km/s^2), ``thrust_limit`` (u_max(t_k), km/s^2), ``mass_ratio`` (m / m_0 after the
    step), ``navigation_state`` (the polar state the observation was encoded from) and
    ``missed_thrust`` (whether the step fell in the window). ``state`` is the true state.
    :attr:`episode_draws` holds the episode's constants.
    """

    def __init__(
        self,
        scenario: ScenarioLike | str = "paper-leo",
        *,
        perturbations: PerturbationConfig | str | None = "none",
        control_step: float | None = None,
        terminal_weight: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        self.perturbations = perturbation_config(perturbations)
        super().__init__(scenario, control_step=control_step, terminal_weight=terminal_weight,
                         render_mode=render_mode)
        self._model = PerturbationModel(self.perturbations)
        self._perturbed_episode = False

    @property
    def episode_draws(self) -> EpisodeDraws | None:
        """The episode's constants (None before the first perturbed reset)."""
        return self._model.draws

    # -- episode ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # The parent's reset builds its info through self._info: plain until this episode's
        # perturbation state exists.
        self._perturbed_episode = False
        observation, info = super().reset(seed=seed, options=options)
        config = self.perturbations
        if not config.active:
            return observation, info
        if seed is not None:  # seed is validated by the parent's reset
            self._model.reseed(seed)
        self._model.start_episode(self.scenario, self._thrust_limit)
        self._perturbed_episode = True
        self._navigation_state = self._navigated()
        if config.navigation_errors:
            observation = clip_start_observations(
                encode_observation(self._navigation_state, self._target, self._t, self.scenario.t_f,
                                   self.observation_scale), self.observation_space)
        return observation, self._info(0.0, 0.0)

    def step(self, action):
        config = self.perturbations
        if not config.active:
            return super().step(action)
        a_r, a_theta = self._command(action)
        t_next = self._times[self._step_index]
        duration = t_next - self._t
        u_r, u_theta = self._model.thrust(a_r, a_theta, self._t, t_next, self._thrust_limit)
        start = self._x
        substeps = substeps_for(duration, self._max_step)
        if config.j2:
            x = rk4_zoh_j2(*start, u_r, u_theta, duration, substeps, self._mu)
        else:
            x = rk4_zoh(*start, u_r, u_theta, duration, substeps, self._mu)
        return self._conclude_step(start, u_r, u_theta, duration, x)

    def _step_observation(self, ended_early: bool) -> np.ndarray:
        """The observation of the navigation solution (the true state when navigation is exact)."""
        config = self.perturbations
        if not config.active:
            return super()._step_observation(ended_early)
        self._navigation_state = self._navigated()
        observation = encode_observation(self._navigation_state, self._target, self._t, self.scenario.t_f,
                                         self.observation_scale)
        if config.navigation_errors or ended_early:
            observation = np.clip(observation, self.observation_space.low, self.observation_space.high)
        return observation

    def _info(self, reward_fuel: float, reward_terminal: float) -> dict[str, Any]:
        info = super()._info(reward_fuel, reward_terminal)
        if self._perturbed_episode:
            model = self._model
            info.update(
                commanded_thrust=np.array(model.commanded),
                thrust_limit=model.thrust_limit,
                mass_ratio=model.mass_ratio,
                navigation_state=np.array(self._navigation_state),
                missed_thrust=model.missed,
            )
        return info

    def _navigated(self) -> tuple[float, float, float, float]:
        """The navigation solution of the true state now (the state itself when navigation is exact)."""
        if not self.perturbations.navigation_errors:
            return self._x
        solution = navigation_solutions(np.array([self._x]), self._model.navigation_noise()[None], self.perturbations)
        return tuple(solution[0].tolist())


def orbit_transfer_env(scenario: ScenarioLike | str = "paper-leo", *, perturbations: PerturbationConfig | str | None = None,
                       **kwargs) -> OrbitTransferEnv:
    """The registered ids' entry point: an :class:`OrbitTransferEnv`, or with ``perturbations`` (a
    preset name or a :class:`PerturbationConfig`) a :class:`PerturbedOrbitTransferEnv`, so that
    ``gym.make("orbit_env/PaperGEO-v0", perturbations="realistic")`` flies the model error.
    ``kwargs`` are the environment's own (``control_step``, ``terminal_weight``, ``render_mode``)."""
    if perturbations is None:
        return OrbitTransferEnv(scenario, **kwargs)
    return PerturbedOrbitTransferEnv(scenario, perturbations=perturbations, **kwargs)
