"""Exact two-body (Kepler) motion for the planar polar state, and conversions.

The polar state is ``X = [r, theta, r_dot, theta_dot]`` (km, rad, km/s, rad/s), as in the paper
(Lee & Cochran 1997, Eq. 3). The polar angle ``theta`` is *unwrapped*: it keeps counting past 2 pi,
so that a reference trajectory and the environment's state are continuous in time.

Propagation works with the classical elements of the osculating conic: elliptic orbits through
Kepler's equation ``M = E - e sin E``, hyperbolic ones through ``M = e sinh F - F``. A retrograde
orbit (``theta_dot < 0``) is handled by measuring the true anomaly along the motion.

Every public function raises :class:`~orbit_env.errors.OrbitEnvInputError` (a ``ValueError``)
for inputs that are not finite real numbers of the right shape, a non-positive ``mu``, a state
at the focus or with zero angular momentum, a near-parabolic orbit, or a solve that fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orbit_env import errors
from orbit_env.constants import MU_EARTH

#: Newton iterations on Kepler's equation stop once the correction is below this (rad).
_KEPLER_TOL = 1e-15
_KEPLER_MAX_ITER = 50
#: Orbits with |1 - e| below this are near-parabolic; neither Kepler equation is well conditioned.
_PARABOLIC_TOL = 1e-10


def polar_to_cartesian(state) -> tuple[np.ndarray, np.ndarray]:
    """Position (km) and velocity (km/s), each shape (..., 2), of polar state(s) (..., 4)."""
    x = errors.real_array(state, "state", "km, rad, km/s, rad/s")
    if x.shape[-1:] != (4,):
        raise errors.OrbitEnvInputError(f"state must have shape (..., 4); got shape {x.shape}")
    if not np.isfinite(x).all():
        raise errors.OrbitEnvInputError(f"state must be finite; got {errors.describe(state)}")
    r, theta, r_dot, theta_dot = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    c, s = np.cos(theta), np.sin(theta)
    with np.errstate(over="ignore", invalid="ignore"):
        position = np.stack([r * c, r * s], axis=-1)
        v_theta = r * theta_dot
        velocity = np.stack([r_dot * c - v_theta * s, r_dot * s + v_theta * c], axis=-1)
    if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
        raise errors.OrbitEnvInputError(f"state {errors.describe(state)} is out of range: its Cartesian form overflows")
    return position, velocity


def cartesian_to_polar(position, velocity, theta_near: float | None = None) -> np.ndarray:
    """Polar state [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s) of one Cartesian state.

    ``theta`` is taken in (-pi, pi], or, with ``theta_near`` (rad), as the branch closest to it,
    which is how a caller keeps an unwrapped angle continuous.
    """
    px, py = _finite_vector(position, 2, "position", "km")
    vx, vy = _finite_vector(velocity, 2, "velocity", "km/s")
    if theta_near is not None:
        theta_near = errors.real_number(theta_near, "theta_near", "rad")
    r = math.hypot(px, py)
    if not r > 0.0:
        raise errors.OrbitEnvInputError("cartesian_to_polar: position must be non-zero")
    theta = math.atan2(py, px)
    if theta_near is not None:
        theta += 2.0 * math.pi * round((theta_near - theta) / (2.0 * math.pi))
    r_dot = (px * vx + py * vy) / r
    theta_dot = (px * vy - py * vx) / (r * r)
    polar = np.array([r, theta, r_dot, theta_dot])
    if not np.isfinite(polar).all():
        raise errors.OrbitEnvInputError(
            f"cartesian_to_polar: position {position!r} km, velocity {velocity!r} km/s are out of range "
            f"(the polar state {polar.tolist()} overflows)"
        )
    return polar


def _finite_vector(values, size: int, name: str, unit: str) -> tuple[float, ...]:
    array = errors.real_array(values, name, unit)
    if array.shape != (size,) or not np.isfinite(array).all():
        raise errors.OrbitEnvInputError(f"{name} must be {size} finite real numbers, {unit}; got {errors.describe(values)}")
    return tuple(float(v) for v in array)


def _mu(mu: object) -> float:
    return errors.real_number(mu, "mu", "km^3/s^2", low=0.0, low_inclusive=False)


@dataclass(frozen=True)
class OrbitalElements:
    """Planar osculating elements of a polar state.

    Attributes:
        a: semimajor axis, km (negative for a hyperbola).
        e: eccentricity.
        p: semi-latus rectum, km.
        h: specific angular momentum r^2 theta_dot, km^2/s (negative when retrograde).
        periapsis_angle: polar angle of periapsis, rad (any value when e = 0).
        true_anomaly: angle from periapsis along the motion, rad, in (-pi, pi].
        energy: specific orbital energy, km^2/s^2.
        mu: gravitational parameter the elements refer to, km^3/s^2.
    """

    a: float
    e: float
    p: float
    h: float
    periapsis_angle: float
    true_anomaly: float
    energy: float
    mu: float = MU_EARTH

    @property
    def period(self) -> float:
        """Orbital period, s (inf for an open orbit)."""
        if self.a <= 0.0:
            return math.inf
        return 2.0 * math.pi * math.sqrt(self.a**3 / self.mu)


def elements_from_polar(state, mu: float = MU_EARTH) -> OrbitalElements:
    """Osculating elements of a polar state [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s)."""
    r, theta, r_dot, theta_dot = _finite_vector(state, 4, "state", "km, rad, km/s, rad/s")
    mu = _mu(mu)
    if not r > 0.0:
        raise errors.OrbitEnvInputError(f"elements_from_polar: invalid state {state!r} (r must be > 0)")
    h = r * r * theta_dot
    if h == 0.0:
        raise errors.OrbitEnvInputError("elements_from_polar: rectilinear motion (zero angular momentum)")
    try:
        energy = 0.5 * (r_dot**2 + (r * theta_dot) ** 2) - mu / r
        p = h * h / mu
        # The eccentricity vector in the perifocal frame, with the anomaly measured along the motion.
        e_cos = p / r - 1.0
        e_sin = r_dot * abs(h) / mu
        e = math.hypot(e_cos, e_sin)
        nu = math.atan2(e_sin, e_cos)
    except OverflowError:
        energy = p = e = math.inf
    if not all(math.isfinite(v) for v in (energy, h, p, e)):
        raise errors.OrbitEnvInputError(f"elements_from_polar: state {state!r} is out of range (its elements overflow)")
    a = -mu / (2.0 * energy) if energy != 0.0 else math.inf
    direction = 1.0 if h > 0.0 else -1.0
    return OrbitalElements(
        a=a, e=e, p=p, h=h, periapsis_angle=theta - direction * nu, true_anomaly=nu,
        energy=energy, mu=mu,
    )


def polar_from_elements(elements: OrbitalElements) -> np.ndarray:
    """The polar state [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s) described by ``elements``.

    The inverse of :func:`elements_from_polar`, with theta in the branch periapsis_angle +/- pi.
    """
    if not isinstance(elements, OrbitalElements):
        raise errors.OrbitEnvInputError(f"elements must be OrbitalElements; got {errors.describe(elements)}")
    e, nu, h = elements.e, elements.true_anomaly, elements.h
    direction = 1.0 if h > 0.0 else -1.0
    try:
        r = elements.p / (1.0 + e * math.cos(nu))
        state = np.array([
            r,
            elements.periapsis_angle + direction * nu,
            (elements.mu / abs(h)) * e * math.sin(nu),
            h / (r * r),
        ])
    except (TypeError, ZeroDivisionError, OverflowError):
        state = np.full(4, np.nan)
    if not (np.isfinite(state).all() and state[0] > 0.0):
        raise errors.OrbitEnvInputError(f"elements {elements} describe no finite polar state")
    return state


def _solve_elliptic(mean_anomaly: np.ndarray, e: float) -> np.ndarray:
    """Eccentric anomaly E with E - e sin E = M, for M in [-pi, pi] (rad)."""
    E = mean_anomaly + e * np.sin(mean_anomaly) if e < 0.8 else np.pi * np.sign(mean_anomaly)
    E = np.array(E, dtype=float)
    for _ in range(_KEPLER_MAX_ITER):
        step = (E - e * np.sin(E) - mean_anomaly) / (1.0 - e * np.cos(E))
        E = E - step
        if np.all(np.abs(step) < _KEPLER_TOL * np.maximum(1.0, np.abs(E))):
            return E
    raise errors.OrbitEnvInputError(f"Kepler's equation (elliptic, e = {e!r}) did not converge")


def _solve_hyperbolic(mean_anomaly: np.ndarray, e: float) -> np.ndarray:
    """Hyperbolic anomaly F with e sinh F - F = M (rad)."""
    F = np.arcsinh(mean_anomaly / e)
    for _ in range(_KEPLER_MAX_ITER):
        step = (e * np.sinh(F) - F - mean_anomaly) / (e * np.cosh(F) - 1.0)
        F = F - step
        if np.all(np.abs(step) < _KEPLER_TOL * np.maximum(1.0, np.abs(F))):
            return F
    raise errors.OrbitEnvInputError(f"Kepler's equation (hyperbolic, e = {e!r}) did not converge")


def kepler_propagate(state, dt, mu: float = MU_EARTH) -> np.ndarray:
    """Exact coasting motion: the polar state(s) ``dt`` seconds after ``state``.

    Args:
        state: polar state [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s).
        dt: time(s) since ``state``, s; a scalar or an array of any shape (negative goes back).
        mu: gravitational parameter, km^3/s^2.

    Returns:
        Array of shape ``np.shape(dt) + (4,)``; ``theta`` continues unwrapped from ``state``.

    Raises:
        OrbitEnvInputError: for an invalid state, mu or dt, a near-parabolic orbit, or a
            Kepler solve that fails or overflows.
    """
    el = elements_from_polar(state, mu)
    mu = el.mu
    t = errors.real_array(dt, "dt", "s")
    if not np.isfinite(t).all():
        raise errors.OrbitEnvInputError(f"dt must be finite, s; got {errors.describe(dt)}")
    try:
        out = _kepler_propagate(state, el, t, mu)
    except errors.OrbitEnvInputError:
        raise
    except (ArithmeticError, ValueError) as error:  # math.atanh's domain, math.sinh's overflow
        out, reason = None, str(error)
    else:
        reason = "a non-finite state"
    if out is None or not np.isfinite(out).all():
        raise errors.OrbitEnvInputError(
            f"kepler_propagate: the Kepler solve failed ({reason}) for state {state!r}, dt = {errors.describe(dt)}, "
            f"e = {el.e!r}"
        )
    return out


def _kepler_propagate(state, el: OrbitalElements, t: np.ndarray, mu: float) -> np.ndarray:
    e = el.e
    direction = 1.0 if el.h > 0.0 else -1.0
    nu0 = el.true_anomaly
    if abs(1.0 - e) < _PARABOLIC_TOL:
        raise errors.OrbitEnvInputError(f"kepler_propagate: near-parabolic orbit (e = {e!r}) is not supported")
    if e < 1.0:
        n = math.sqrt(mu / el.a**3)
        E0 = 2.0 * math.atan2(math.sqrt(1.0 - e) * math.sin(nu0 / 2), math.sqrt(1.0 + e) * math.cos(nu0 / 2))
        M = (E0 - e * math.sin(E0)) + n * t
        # Solve on the principal branch and add the whole revolutions back, keeping nu unwrapped.
        revolutions = np.round(M / (2.0 * math.pi))
        E = _solve_elliptic(M - 2.0 * math.pi * revolutions, e)
        nu = 2.0 * np.arctan2(math.sqrt(1.0 + e) * np.sin(E / 2), math.sqrt(1.0 - e) * np.cos(E / 2))
        nu = nu + 2.0 * math.pi * revolutions
    else:
        n = math.sqrt(mu / (-el.a) ** 3)
        F0 = 2.0 * math.atanh(math.sqrt((e - 1.0) / (e + 1.0)) * math.tan(nu0 / 2))
        M = (e * math.sinh(F0) - F0) + n * t
        F = _solve_hyperbolic(M, e)
        nu = 2.0 * np.arctan(math.sqrt((e + 1.0) / (e - 1.0)) * np.tanh(F / 2))
    r = el.p / (1.0 + e * np.cos(nu))
    r_dot = (mu / abs(el.h)) * e * np.sin(nu)
    theta = float(state[1]) + direction * (nu - nu0)
    theta_dot = el.h / (r * r)
    return np.stack(np.broadcast_arrays(r, theta, r_dot, theta_dot), axis=-1)


def circular_state(radius: float, theta: float = 0.0, mu: float = MU_EARTH, *, prograde: bool = True) -> tuple[float, float, float, float]:
    """Polar state (km, rad, km/s, rad/s) on the circular orbit of ``radius`` km at angle ``theta``."""
    radius = errors.real_number(radius, "radius", "km", low=0.0, low_inclusive=False)
    theta = errors.real_number(theta, "theta", "rad")
    mu = _mu(mu)
    prograde = errors.boolean(prograde, "prograde")
    try:
        rate = math.sqrt(mu / radius**3)
    except (OverflowError, ZeroDivisionError):
        rate = math.inf
    if not (math.isfinite(rate) and rate > 0.0):
        raise errors.OrbitEnvInputError(
            f"circular_state: radius = {radius!r} km with mu = {mu!r} km^3/s^2 is out of range (rate {rate!r} rad/s)"
        )
    return (float(radius), float(theta), 0.0, rate if prograde else -rate)
