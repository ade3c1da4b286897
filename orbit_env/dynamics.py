"""The paper's planar equations of motion and the fixed-step integrator.

Lee & Cochran (1997), Eqs. (1)-(2), written as Eq. (43):

    x_ddot = f(X) + B(X) u,   x = [r, theta],  X = [r, theta, r_dot, theta_dot],
    f(X) = [r theta_dot^2 - mu / r^2,  -2 r_dot theta_dot / r],   B(X) = diag(1, 1/r),

with the thrust acceleration ``u = [u_r, u_theta]`` in the local polar frame (km/s^2). Units: km,
s, rad, km/s, rad/s, km/s^2 throughout.

The integrator is classical fourth-order Runge-Kutta with the thrust held constant in the polar
frame over each control step (zero-order hold), split into equal sub-steps no longer than a given
bound. The scalar path works on plain Python floats: for a 4-state system NumPy's per-call
overhead costs more than the arithmetic.

:func:`equations_of_motion` is the one home of Eqs. (1)-(2): arithmetic only, so it serves plain
floats, NumPy arrays and CasADi symbols alike (the environment, the controllers, the floor's NLP);
:func:`feedback_linearizing_thrust` is its inverse in the thrust. ``rk4_zoh``,
``equations_of_motion``, ``thrust_magnitude``, ``limit_thrust`` and ``substeps_for`` are the
environment's hot path (and compiled by Numba from this source): they take validated floats and
check nothing. The
other public functions raise :class:`~orbit_env.errors.OrbitEnvInputError` for inputs that are
not finite real numbers of the right shape, or a state at the focus (r = 0).
"""

from __future__ import annotations

import math

import numpy as np

from orbit_env import errors
from orbit_env.constants import MU_EARTH


def _vector(values, size: int, name: str, unit: str) -> tuple[float, ...]:
    """``values`` as ``size`` finite floats, or OrbitEnvInputError (the slow, checking path)."""
    array = errors.real_array(values, name, unit)
    if array.shape != (size,):
        raise errors.OrbitEnvInputError(f"{name} must have shape ({size},), {unit}; got shape {array.shape}")
    if not np.isfinite(array).all():
        raise errors.OrbitEnvInputError(f"{name} must be finite, {unit}; got {array.tolist()}")
    return tuple(float(v) for v in array)


def _bad_arguments(state, mu, thrust=None) -> errors.OrbitEnvInputError:
    """The error for arguments on which the unchecked fast path failed: the checks say which."""
    x = _vector(state, 4, "state", "km, rad, km/s, rad/s")
    if thrust is not None:
        _vector(thrust, 2, "thrust", "km/s^2")
    errors.real_number(mu, "mu", "km^3/s^2", low=0.0, low_inclusive=False)
    if x[0] == 0.0:
        return errors.OrbitEnvInputError(f"state {x} is at the focus (r = 0)")
    return errors.OrbitEnvInputError(f"state {x} (thrust {thrust!r}, mu = {mu!r}) is out of range: the result overflows")


def gravity_terms(state, mu: float = MU_EARTH) -> np.ndarray:
    """f(X) of Eq. (43): the uncontrolled [r_ddot, theta_ddot] (km/s^2, rad/s^2) at polar state X."""
    try:
        r, _, r_dot, theta_dot = (float(v) for v in state)
        _, _, r_ddot, theta_ddot = equations_of_motion(r, 0.0, r_dot, theta_dot, 0.0, 0.0, mu)
        if not math.isfinite(r_ddot + theta_ddot):
            raise OverflowError
        return np.array([r_ddot, theta_ddot])
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        raise _bad_arguments(state, mu) from None


def control_matrix(state) -> np.ndarray:
    """B(X) of Eq. (43): maps thrust [u_r, u_theta] (km/s^2) to [r_ddot, theta_ddot]; 1/r in 1/km."""
    try:
        inverse_r = 1.0 / float(state[0])
        if not math.isfinite(inverse_r):
            raise OverflowError
        return np.array([[1.0, 0.0], [0.0, inverse_r]])
    except (TypeError, ValueError, IndexError, ZeroDivisionError, OverflowError):
        raise _bad_arguments(state, MU_EARTH) from None


def state_derivative(state, thrust, mu: float = MU_EARTH) -> np.ndarray:
    """X_dot = [r_dot, theta_dot, r_ddot, theta_ddot] of Eqs. (1)-(2) for thrust [u_r, u_theta] (km/s^2)."""
    try:
        r, theta, r_dot, theta_dot = (float(v) for v in state)
        u_r, u_theta = (float(v) for v in thrust)
        derivative = equations_of_motion(r, theta, r_dot, theta_dot, u_r, u_theta, mu)
        # One check catches NaN and inf in any entry (non-finite input or overflow).
        if not math.isfinite(derivative[0] + derivative[1] + derivative[2] + derivative[3]):
            raise OverflowError
        return np.array(derivative)
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        raise _bad_arguments(state, mu, thrust) from None


def equations_of_motion(r, theta, r_dot, theta_dot, u_r, u_theta, mu):
    """X_dot = [r_dot, theta_dot, r_ddot, theta_ddot] of Eqs. (1)-(2): f(X) + B(X) u (Eq. 43).

    Arithmetic only, unchecked: floats, NumPy arrays (element-wise) and CasADi symbols all work,
    so every layer states the dynamics through this one function. With u = 0 it is f(X) exactly
    (adding 0.0 rounds nothing). Units: km, rad, km/s, rad/s; thrust and mu as in the module.
    """
    return (
        r_dot,
        theta_dot,
        r * theta_dot * theta_dot - mu / (r * r) + u_r,
        (u_theta - 2.0 * r_dot * theta_dot) / r,
    )


def feedback_linearizing_thrust(r, r_dot, theta_dot, r_ddot, theta_ddot, mu):
    """u = B(X)^-1 ([r_ddot, theta_ddot] - f(X)) (Eq. 28 with B = diag(1, 1/r)): the polar thrust
    (km/s^2) that gives the commanded accelerations (km/s^2, rad/s^2). Arithmetic only, unchecked."""
    _, _, f_r, f_theta = equations_of_motion(r, 0.0, r_dot, theta_dot, 0.0, 0.0, mu)
    return r_ddot - f_r, r * (theta_ddot - f_theta)


def rk4_coefficients(duration, n_substeps):
    """``(h, h / 2, h / 6)`` of ``n_substeps`` equal RK4 sub-steps over ``duration`` s."""
    h = duration / n_substeps
    return h, 0.5 * h, h / 6.0


def rk4_substep(r, theta, r_dot, theta_dot, u_r, u_theta, h, half, sixth, mu):
    """One classical RK4 step of ``h`` s (``half``, ``sixth``: h / 2, h / 6, from
    :func:`rk4_coefficients`) under constant polar thrust; returns the new ``(r, theta, r_dot,
    theta_dot)``. Arithmetic only: floats, arrays, and the batched kernel's lanes."""
    a1, b1, c1, d1 = equations_of_motion(r, theta, r_dot, theta_dot, u_r, u_theta, mu)
    a2, b2, c2, d2 = equations_of_motion(
        r + half * a1, theta + half * b1, r_dot + half * c1, theta_dot + half * d1, u_r, u_theta, mu
    )
    a3, b3, c3, d3 = equations_of_motion(
        r + half * a2, theta + half * b2, r_dot + half * c2, theta_dot + half * d2, u_r, u_theta, mu
    )
    a4, b4, c4, d4 = equations_of_motion(
        r + h * a3, theta + h * b3, r_dot + h * c3, theta_dot + h * d3, u_r, u_theta, mu
    )
    return (r + sixth * (a1 + 2.0 * (a2 + a3) + a4), theta + sixth * (b1 + 2.0 * (b2 + b3) + b4),
            r_dot + sixth * (c1 + 2.0 * (c2 + c3) + c4), theta_dot + sixth * (d1 + 2.0 * (d2 + d3) + d4))


def rk4_zoh(r, theta, r_dot, theta_dot, u_r, u_theta, duration, n_substeps, mu):
    """Advance a polar state by ``duration`` s under constant polar thrust, with RK4.

    Plain floats in and out (km, rad, km/s, rad/s; thrust km/s^2); ``n_substeps`` equal RK4 steps
    (:func:`rk4_substep`). Returns the new ``(r, theta, r_dot, theta_dot)``.
    """
    h, half, sixth = rk4_coefficients(duration, n_substeps)
    for _ in range(n_substeps):
        r, theta, r_dot, theta_dot = rk4_substep(r, theta, r_dot, theta_dot, u_r, u_theta, h, half, sixth, mu)
    return r, theta, r_dot, theta_dot


def substeps_for(duration: float, max_step: float) -> int:
    """Number of equal RK4 sub-steps so that none is longer than ``max_step`` s."""
    return max(1, math.ceil(duration / max_step - 1e-9))


def propagate(state, thrust, duration: float, max_step: float, mu: float = MU_EARTH) -> np.ndarray:
    """The polar state after ``duration`` s of constant polar thrust [u_r, u_theta] (km/s^2).

    RK4 with sub-steps of at most ``max_step`` s: the same integration the environment performs.
    Raises OrbitEnvInputError for a non-finite or misshapen state or thrust, a negative
    ``duration``, a ``max_step`` that is not positive, more than
    :data:`~orbit_env.errors.MAX_SUBSTEPS_PER_STEP` sub-steps, or an integration that diverges.
    """
    r, theta, r_dot, theta_dot = _vector(state, 4, "state", "km, rad, km/s, rad/s")
    u_r, u_theta = _vector(thrust, 2, "thrust", "km/s^2")
    duration = errors.real_number(duration, "duration", "s", low=0.0)
    max_step = errors.real_number(max_step, "max_step", "s", low=0.0, low_inclusive=False)
    mu = errors.real_number(mu, "mu", "km^3/s^2", low=0.0, low_inclusive=False)
    if duration / max_step - 1e-9 > errors.MAX_SUBSTEPS_PER_STEP:
        raise errors.OrbitEnvInputError(
            f"duration = {duration!r} s at max_step = {max_step!r} s is {duration / max_step:.4g} RK4 sub-steps; "
            f"at most MAX_SUBSTEPS_PER_STEP = {errors.MAX_SUBSTEPS_PER_STEP:,} are allowed"
        )
    try:
        out = rk4_zoh(r, theta, r_dot, theta_dot, u_r, u_theta, duration, substeps_for(duration, max_step), mu)
    except (ZeroDivisionError, OverflowError):
        out = (math.nan,)
    if not all(math.isfinite(v) for v in out):
        raise errors.OrbitEnvInputError(
            f"the RK4 integration diverged from state {(r, theta, r_dot, theta_dot)} over {duration!r} s with "
            f"max_step = {max_step!r} s (shorten max_step)"
        )
    return np.array(out)


def thrust_magnitude(u_r, u_theta):
    """|u| = sqrt(u_r^2 + u_theta^2) of a thrust (km/s^2, or any unit of u), for finite components.

    The one norm of a thrust: the environment's bound and delta-V, the batched environment's NumPy
    and Numba paths (:mod:`orbit_env.vector` runs this code on arrays with NumPy's sqrt) and the
    controllers all use it. A product, a sum and a square root, each correctly rounded by IEEE 754,
    so every path gives the same bits (the C library's ``hypot`` and CPython's differ in the last
    bit for ~0.5 % of inputs, and one bit of thrust can round a float32 observation differently
    hundreds of steps later). The square overflows to inf beyond ~1e154: :func:`limit_thrust`
    handles that.
    """
    return math.sqrt(u_r * u_r + u_theta * u_theta)


def limit_thrust(u_r: float, u_theta: float, thrust_limit: float) -> tuple[float, float]:
    """Scale a thrust vector (km/s^2) down to magnitude ``thrust_limit`` when it exceeds it.

    The paper bounds the thrust *magnitude*, not each component. Any finite request yields a
    bounded thrust in the requested direction, however large.
    """
    magnitude = thrust_magnitude(u_r, u_theta)
    if magnitude > thrust_limit:
        if magnitude == math.inf:
            # The square overflowed (a request beyond ~1e154): bring the request into range first.
            largest = max(abs(u_r), abs(u_theta))
            u_r, u_theta = u_r / largest, u_theta / largest
            magnitude = thrust_magnitude(u_r, u_theta)
        # Unit direction first: thrust_limit / magnitude can be subnormal for huge requests.
        return (u_r / magnitude) * thrust_limit, (u_theta / magnitude) * thrust_limit
    return u_r, u_theta


def specific_energy(state, mu: float = MU_EARTH) -> float:
    """Specific orbital energy v^2/2 - mu/r, km^2/s^2."""
    try:
        r, _, r_dot, theta_dot = (float(v) for v in state)
        energy = 0.5 * (r_dot * r_dot + (r * theta_dot) ** 2) - mu / r
        if not math.isfinite(energy):
            raise OverflowError
        return energy
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        raise _bad_arguments(state, mu) from None


def angular_momentum(state) -> float:
    """Specific angular momentum r^2 theta_dot, km^2/s."""
    try:
        r, _, _, theta_dot = (float(v) for v in state)
        momentum = r * r * theta_dot
        if not math.isfinite(momentum):
            raise OverflowError
        return momentum
    except (TypeError, ValueError, OverflowError):
        raise _bad_arguments(state, MU_EARTH) from None
