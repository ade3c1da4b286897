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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from orbit_env import errors
from orbit_env.array_forms import njit_chain, rebind_globals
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
    if px == 0.0 and py == 0.0:
        raise errors.OrbitEnvInputError("cartesian_to_polar: position must be non-zero")
    if theta_near is None:
        theta_near = math.atan2(py, px)  # the principal branch
    else:
        theta_near = errors.real_number(theta_near, "theta_near", "rad")
    polar = np.array(_polar_of_cartesian(px, py, vx, vy, theta_near))
    if not np.isfinite(polar).all():
        raise errors.OrbitEnvInputError(
            f"cartesian_to_polar: position {position!r} km, velocity {velocity!r} km/s are out of range "
            f"(the polar state {polar.tolist()} overflows)"
        )
    return polar


def _polar_of_cartesian(px, py, vx, vy, theta_near):
    """[r, theta, r_dot, theta_dot] of position (px, py) km and velocity (vx, vy) km/s, theta on
    the branch nearest ``theta_near`` (rad); unchecked, plain floats (the array form:
    :data:`polar_of_cartesian_arrays`)."""
    r = math.hypot(px, py)
    theta = math.atan2(py, px)
    theta = theta + 2.0 * math.pi * round((theta_near - theta) / (2.0 * math.pi))
    r_dot = (px * vx + py * vy) / r
    theta_dot = (px * vy - py * vx) / (r * r)
    return r, theta, r_dot, theta_dot


#: :func:`_polar_of_cartesian` element-wise on arrays (NumPy's hypot and atan2), unchecked.
polar_of_cartesian_arrays = rebind_globals(_polar_of_cartesian, math=np, round=np.round)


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
    """Eccentric anomaly E with E - e sin E = M, for M in [-pi, pi] (rad).

    Newton's iteration, stopped when its step is below the tolerance; near a parabola (e above
    ~0.99) round-off can keep the step above it, and the iterate is then accepted when the error
    Newton's quadratic convergence leaves after its last step (:func:`_elliptic_newton_error`)
    is below the tolerance.
    """
    E = mean_anomaly + e * np.sin(mean_anomaly) if e < 0.8 else np.pi * np.sign(mean_anomaly)
    E = np.array(E, dtype=float)
    step = np.full(E.shape, np.inf)
    for _ in range(_KEPLER_MAX_ITER):
        step = (E - e * np.sin(E) - mean_anomaly) / (1.0 - e * np.cos(E))
        E = E - step
        if np.all(np.abs(step) < _KEPLER_TOL * np.maximum(1.0, np.abs(E))):
            return E
    if np.all(_elliptic_newton_error(step, e) < _KEPLER_TOL * np.maximum(1.0, np.abs(E))):
        return E
    raise errors.OrbitEnvInputError(f"Kepler's equation (elliptic, e = {e!r}) did not converge")


def _elliptic_newton_error(step, e):
    """Bound on the error a Newton step of ``step`` (rad) on E - e sin E = M leaves:
    ``|f''/2f'| step^2 <= e / (2 (1 - e)) step^2`` (array or float)."""
    return e / (2.0 * (1.0 - e)) * (step * step)


def _solve_hyperbolic(mean_anomaly: np.ndarray, e: float) -> np.ndarray:
    """Hyperbolic anomaly F with e sinh F - F = M (rad).

    Newton's iteration, stopped when its step is below the tolerance; just above a parabola
    (e - 1 ~ 1e-3, F near 0, where the derivative e cosh F - 1 is small) round-off can keep the step
    above it, and the iterate is then accepted when the error its last step leaves
    (:func:`_hyperbolic_newton_error`) is below the tolerance, as :func:`_solve_elliptic` does.
    """
    F = np.arcsinh(mean_anomaly / e)
    step = np.full(np.shape(F), np.inf)
    for _ in range(_KEPLER_MAX_ITER):
        step = (e * np.sinh(F) - F - mean_anomaly) / (e * np.cosh(F) - 1.0)
        F = F - step
        if np.all(np.abs(step) < _KEPLER_TOL * np.maximum(1.0, np.abs(F))):
            return F
    if np.all(_hyperbolic_newton_error(step, F, e) < _KEPLER_TOL * np.maximum(1.0, np.abs(F))):
        return F
    raise errors.OrbitEnvInputError(f"Kepler's equation (hyperbolic, e = {e!r}) did not converge")


def _hyperbolic_newton_error(step, F, e):
    """The error a Newton step of ``step`` (rad) on e sinh F - F = M leaves at the iterate ``F``:
    ``|f'' / 2 f'| step^2 = e |sinh F| / (2 (e cosh F - 1)) step^2`` (arrays or floats)."""
    return e * np.abs(np.sinh(F)) / (2.0 * (e * np.cosh(F) - 1.0)) * (step * step)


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


def coast(state, duration: float, scenario) -> tuple[float, float, float, float]:
    """The polar state after coasting ``duration`` s from ``state`` under ``scenario``'s gravity.

    Kepler's solution (:func:`kepler_propagate`); where it cannot be used (a near-parabolic orbit,
    rare and far from any target) the coast is integrated by the environment's RK4 at the
    scenario's ``max_integration_step``. A zero duration returns the state itself.
    """
    if duration == 0.0:
        return tuple(float(v) for v in state)
    try:
        return tuple(float(v) for v in kepler_propagate(state, duration, scenario.mu))
    except (ValueError, RuntimeError):
        from orbit_env.dynamics import rk4_zoh, substeps_for

        return rk4_zoh(*state, 0.0, 0.0, duration, substeps_for(abs(duration), scenario.max_integration_step), scenario.mu)


# -- many states at once ---------------------------------------------------------------------------
# Learning aids coast every copy of a batched environment to its own t_f: one call for N states,
# each with its own duration, by the same formulas in the same order as kepler_propagate
# (osculating elements, Kepler's equation by Newton per element, frozen once converged), so each
# row agrees with it to round-off (~1e-15 relative). Rows it would reject (near-parabolic, no
# convergence, a non-finite result) come back in a mask; coast_batch hands those to coast.
# kepler_propagate_rows runs the row kernel _coast_rows compiled by Numba (the fast extra), or
# the NumPy form kepler_propagate_batch without it.

def _newton(anomaly: np.ndarray, residual, derivative, mean_anomaly: np.ndarray, last_error=None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Newton on ``residual(x) = M`` per element, each element frozen once its step is below tolerance.

    Returns (solution, converged). The scalar solver stops when its (one) element converges; the
    freeze gives every element exactly the iterates the scalar solver would give it.
    ``last_error(step, index, x)``: where given, an element still moving after the last iteration
    converged if this bound on the error its last step left is below the tolerance (as
    :func:`_solve_elliptic` accepts).
    """
    x = anomaly.copy()
    active = np.ones(x.shape, dtype=bool)
    step = np.full(x.shape, np.inf)
    for _ in range(_KEPLER_MAX_ITER):
        index = np.flatnonzero(active)
        if not index.size:
            break
        xi = x[index]
        step_i = (residual(xi, index) - mean_anomaly[index]) / derivative(xi, index)
        step[index] = step_i
        xi = xi - step_i
        x[index] = xi
        done = np.abs(step_i) < _KEPLER_TOL * np.maximum(1.0, np.abs(xi))
        active[index[done]] = False
    index = np.flatnonzero(active)
    if index.size and last_error is not None:
        settled = last_error(step[index], index, x[index]) < _KEPLER_TOL * np.maximum(1.0, np.abs(x[index]))
        active[index[settled]] = False
    return x, ~active


def kepler_propagate_batch(states, durations, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Coast each polar state ``states[i]`` (shape (n, 4)) for ``durations[i]`` s (shape (n,)).

    Returns ``(coasted, ok)``: the states after the coast, shape (n, 4), ``theta`` unwrapped as in
    :func:`orbit_env.kepler.kepler_propagate`, and a bool mask (n,) of the rows that function
    would have accepted; rows where ``ok`` is False hold NaN.
    """
    x = np.asarray(states, dtype=np.float64)
    t = np.asarray(durations, dtype=np.float64)
    n = x.shape[0]
    out = np.full((n, 4), np.nan)
    with np.errstate(all="ignore"):
        r, theta, r_dot, theta_dot = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        h = r * r * theta_dot
        energy = 0.5 * (r_dot**2 + (r * theta_dot) ** 2) - mu / r
        p = h * h / mu
        e_cos = p / r - 1.0
        e_sin = r_dot * np.abs(h) / mu
        e = np.hypot(e_cos, e_sin)
        nu0 = np.arctan2(e_sin, e_cos)
        a = -mu / (2.0 * energy)
        direction = np.where(h > 0.0, 1.0, -1.0)
        valid = (np.isfinite(x).all(axis=1) & (r > 0.0) & (h != 0.0) & np.isfinite(energy) & np.isfinite(p)
                 & np.isfinite(e) & (energy != 0.0) & np.isfinite(t) & ~(np.abs(1.0 - e) < _PARABOLIC_TOL))
        nu = np.full(n, np.nan)
        ok = np.zeros(n, dtype=bool)

        ell = np.flatnonzero(valid & (e < 1.0))
        if ell.size:
            ee, nu_e = e[ell], nu0[ell]
            mean_motion = np.sqrt(mu / a[ell] ** 3)
            E0 = 2.0 * np.arctan2(np.sqrt(1.0 - ee) * np.sin(nu_e / 2), np.sqrt(1.0 + ee) * np.cos(nu_e / 2))
            M = (E0 - ee * np.sin(E0)) + mean_motion * t[ell]
            revolutions = np.round(M / (2.0 * math.pi))
            M = M - 2.0 * math.pi * revolutions
            start = np.where(ee < 0.8, M + ee * np.sin(M), np.pi * np.sign(M))
            E, converged = _newton(start, lambda v, i: v - ee[i] * np.sin(v), lambda v, i: 1.0 - ee[i] * np.cos(v), M,
                                   lambda step, i, _: _elliptic_newton_error(step, ee[i]))
            nu_ell = 2.0 * np.arctan2(np.sqrt(1.0 + ee) * np.sin(E / 2), np.sqrt(1.0 - ee) * np.cos(E / 2))
            nu[ell] = nu_ell + 2.0 * math.pi * revolutions
            ok[ell] = converged

        hyp = np.flatnonzero(valid & (e > 1.0))
        if hyp.size:
            ee, nu_h = e[hyp], nu0[hyp]
            mean_motion = np.sqrt(mu / (-a[hyp]) ** 3)
            argument = np.sqrt((ee - 1.0) / (ee + 1.0)) * np.tan(nu_h / 2)
            inside = np.abs(argument) < 1.0  # math.atanh's domain: outside it the scalar function fails
            F0 = 2.0 * np.arctanh(np.where(inside, argument, 0.0))
            M = (ee * np.sinh(F0) - F0) + mean_motion * t[hyp]
            F, converged = _newton(np.arcsinh(M / ee), lambda v, i: ee[i] * np.sinh(v) - v,
                                   lambda v, i: ee[i] * np.cosh(v) - 1.0, M,
                                   lambda step, i, v: _hyperbolic_newton_error(step, v, ee[i]))
            nu[hyp] = 2.0 * np.arctan(np.sqrt((ee + 1.0) / (ee - 1.0)) * np.tanh(F / 2))
            ok[hyp] = converged & inside

        radius = p / (1.0 + e * np.cos(nu))
        out[:, 0] = radius
        out[:, 1] = theta + direction * (nu - nu0)
        out[:, 2] = (mu / np.abs(h)) * e * np.sin(nu)
        out[:, 3] = h / (radius * radius)
    ok &= np.isfinite(out).all(axis=1)
    out[~ok] = np.nan
    return out, ok


def _coast_row(r, theta, r_dot, theta_dot, t, mu, tolerance, max_iter, parabolic_tolerance):
    """One polar state coasted for ``t`` s, unchecked: the row kernels' Kepler solution.

    Returns ``(ok, r, theta, r_dot, theta_dot)``: ``ok`` False (and NaN) where
    :func:`kepler_propagate` would refuse the state (non-finite, r <= 0, zero angular momentum,
    near-parabolic, a hyperbolic anomaly out of atanh's domain, no convergence, a non-finite
    result). Plain floats; compiled by Numba into the row kernels that call it.

    A second formulation of :func:`kepler_propagate`'s (tests/test_batched_training.py compares
    them row by row), with fewer transcendental calls, since it runs hundreds of times per
    training step: on an ellipse the eccentric anomaly comes from the true one and back through
    ``nu - E = 2 atan(beta sin E / (1 - beta cos E))``, ``beta = e / (1 + sqrt(1 - e^2))``
    (whose denominator never vanishes, so no quadrant to choose) and ``r = a (1 - e cos E)``
    (written without its cancellation at periapsis); Halley's iteration on Kepler's equation stops once
    the error its cubic convergence leaves is below ``tolerance`` (one step from the usual start
    for e below ~0.02), and the sine and cosine of its last iterate follow from the previous ones
    by the angle-difference formulas.
    """
    nan = math.nan
    if not (math.isfinite(r) and math.isfinite(theta) and math.isfinite(r_dot) and math.isfinite(theta_dot)
            and math.isfinite(t) and r > 0.0):
        return False, nan, nan, nan, nan
    h = r * r * theta_dot
    if h == 0.0:
        return False, nan, nan, nan, nan
    energy = 0.5 * (r_dot * r_dot + (r * theta_dot) * (r * theta_dot)) - mu / r
    p = h * h / mu
    e_cos = p / r - 1.0
    e_sin = r_dot * abs(h) / mu
    e = math.sqrt(e_cos * e_cos + e_sin * e_sin)  # terms of order 1: hypot's overflow guard is not needed
    if not (math.isfinite(energy) and math.isfinite(p) and math.isfinite(e)) or energy == 0.0:
        return False, nan, nan, nan, nan
    if abs(1.0 - e) < parabolic_tolerance:
        return False, nan, nan, nan, nan
    two_pi = 2.0 * math.pi
    a = -mu / (2.0 * energy)
    direction = 1.0 if h > 0.0 else -1.0
    converged = False
    if e < 1.0:
        root = math.sqrt(mu * a)
        q = 1.0 + math.sqrt((1.0 - e) * (1.0 + e))  # e / beta
        nu0_minus_E0 = 2.0 * math.atan(e_sin / (q + e_cos))
        E0 = math.atan2(e_sin, e_cos) - nu0_minus_E0
        # e sin E0 as the sine of E0 itself: near periapsis on an eccentric orbit M0 = E0 - e sin E0
        # cancels, and only the sine of the same E0 keeps it to round-off (r r_dot / sqrt(mu a)
        # carries the energy's cancellation: 1e-10 at e = 0.999 against 1e-12).
        M = (E0 - e * math.sin(E0)) + (root / a) * t / a  # mean motion sqrt(mu / a^3) = root / a^2
        revolutions = np.round(M / two_pi)
        M = M - two_pi * revolutions
        E = M + e * math.sin(M) if e < 0.8 else math.pi * np.sign(M)
        # Halley's iteration: the error after a step is at most ~cubic * step^3, where cubic
        # bounds |f3 / 6 f1| + (f2 / 2 f1)^2 (fk: the k-th derivative of E - e sin E - M).
        quadratic = e / (2.0 * (1.0 - e))
        cubic = e / (6.0 * (1.0 - e)) + quadratic * quadratic
        sine = cosine = nan
        for _ in range(max_iter):
            sine, cosine = math.sin(E), math.cos(E)
            f = E - e * sine - M
            slope = 1.0 - e * cosine
            step = 2.0 * f * slope / (2.0 * slope * slope - f * e * sine)
            E = E - step
            if cubic * abs(step * step * step) < tolerance * max(1.0, abs(E)):
                converged = True
                # sin and cos of E - step by the angle-difference formulas, cos(step) and
                # sin(step) from their series to round-off (step^6 / 720 < 1e-25 here).
                squared = step * step
                c_step = 1.0 - squared * (0.5 - squared / 24.0)
                s_step = step * (1.0 - squared * (1.0 / 6.0 - squared / 120.0))
                sine, cosine = sine * c_step - cosine * s_step, cosine * c_step + sine * s_step
                break
        if not converged:
            return False, nan, nan, nan, nan
        e_sin_E = e * sine
        # r = a (1 - e cos E) = a (1 - e) + a e (1 - cos E), written without cancellation near
        # periapsis on an eccentric orbit: a (1 - e) = p / (1 + e), 1 - cos E = sin^2 E / (1 + cos E).
        one_minus_cos = sine * sine / (1.0 + cosine) if cosine > 0.0 else 1.0 - cosine
        radius = p / (1.0 + e) + a * e * one_minus_cos
        swept = (E + two_pi * revolutions - E0) + 2.0 * math.atan(e_sin_E / (q - e * cosine)) - nu0_minus_E0
        row = (radius, theta + direction * swept, root * e_sin_E / radius, h / (radius * radius))
    else:
        nu0 = math.atan2(e_sin, e_cos)
        mean_motion = math.sqrt(mu / ((-a) * (-a) * (-a)))
        argument = math.sqrt((e - 1.0) / (e + 1.0)) * math.tan(nu0 / 2)
        if not abs(argument) < 1.0:
            return False, nan, nan, nan, nan
        F0 = 2.0 * math.atanh(argument)
        M = (e * math.sinh(F0) - F0) + mean_motion * t
        F = math.asinh(M / e)
        for _ in range(max_iter):
            step = (e * math.sinh(F) - F - M) / (e * math.cosh(F) - 1.0)
            F = F - step
            if abs(step) < tolerance * max(1.0, abs(F)):
                converged = True
                break
        if not converged:
            return False, nan, nan, nan, nan
        nu = 2.0 * math.atan(math.sqrt((e + 1.0) / (e - 1.0)) * math.tanh(F / 2))
        radius = p / (1.0 + e * math.cos(nu))
        row = (radius, theta + direction * (nu - nu0), (mu / abs(h)) * e * math.sin(nu), h / (radius * radius))
    if not (math.isfinite(row[0]) and math.isfinite(row[1]) and math.isfinite(row[2]) and math.isfinite(row[3])):
        return False, nan, nan, nan, nan
    return True, row[0], row[1], row[2], row[3]


def _coast_rows(states, durations, mu, out, ok, tolerance, max_iter, parabolic_tolerance):
    """:func:`_coast_row` for every row (the kernel Numba compiles, when it is installed).

    Fills ``out`` (n, 4) and ``ok`` (n,) as :func:`kepler_propagate_batch` returns them. The
    solver's constants come in as arguments, so a cached compilation never holds stale ones.
    """
    for i in range(states.shape[0]):
        ok[i], out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _coast_row(
            states[i, 0], states[i, 1], states[i, 2], states[i, 3], durations[i], mu, tolerance, max_iter,
            parabolic_tolerance)


#: The row kernels' functions in the order they are compiled (each calls only those before it);
#: other kernels that coast (agents' learning aids) compile ``_coast_row`` from here too.
KERNEL_FUNCTIONS = ("_coast_row", "_coast_rows")


def _compiled_coast_rows():
    """:func:`_coast_rows` compiled by Numba (compiles once per process, ~1 s), or None without Numba."""
    global _COMPILED
    if _COMPILED is None:
        try:
            import numba  # noqa: F401
        except ImportError:
            _COMPILED = False
        else:
            # "numpy" error model: a division by zero gives inf/nan (a rejected row), not an exception.
            # Cached on disk (the first compilation takes seconds): the kernel reads nothing from
            # other modules, so Numba's check of this file's timestamp is enough.
            _COMPILED = njit_chain(globals(), KERNEL_FUNCTIONS)["_coast_rows"]
    return _COMPILED or None


_COMPILED = None


def kepler_propagate_rows(states, durations, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`kepler_propagate_batch` by the compiled row kernel when Numba is installed (faster at every size)."""
    kernel = _compiled_coast_rows()
    if kernel is None:
        return kepler_propagate_batch(states, durations, mu)
    x = np.ascontiguousarray(states, dtype=np.float64)
    t = np.ascontiguousarray(durations, dtype=np.float64)
    out = np.empty((x.shape[0], 4))
    ok = np.empty(x.shape[0], dtype=np.bool_)
    kernel(x, t, float(mu), out, ok, _KEPLER_TOL, _KEPLER_MAX_ITER, _PARABOLIC_TOL)
    return out, ok


def coast_batch(states, durations, mu: float, scenarios: Sequence) -> np.ndarray:
    """Row ``i``: :func:`coast` of ``states[i]`` for ``durations[i]`` s.

    ``scenarios[i]`` (or one scenario for every row, when ``len(scenarios) == 1``) gives the
    integration step of the RK4 fallback for the rows Kepler cannot coast. A zero duration
    returns the state itself, as ``coast`` does. Shape (n, 4), float64.
    """
    x = np.asarray(states, dtype=np.float64)
    t = np.asarray(durations, dtype=np.float64)
    out, ok = kepler_propagate_rows(x, t, mu)
    still = t == 0.0
    out[still] = x[still]
    for i in np.flatnonzero(~ok & ~still).tolist():
        out[i] = coast(x[i], float(t[i]), scenarios[0] if len(scenarios) == 1 else scenarios[i])
    return out
