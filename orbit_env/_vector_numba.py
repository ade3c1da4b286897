"""Numba kernel of the batched environment's physics (optional: imported only when Numba is).

The kernel runs the single environment's own code: :func:`orbit_env.dynamics.rk4_zoh`,
``equations_of_motion``, ``limit_thrust`` and ``substeps_for`` are compiled from their Python source (their
globals pointed at compiled helpers), so the dynamics are not written again (the NumPy backend in
``orbit_env.vector`` runs the same ``rk4_zoh`` on arrays).
The one addition is :func:`hypot`, a scalar port of CPython's ``math.hypot``: Numba's own calls the
C library's, which differs from CPython's in the last bit for ~0.5 % of inputs. Numba does not
contract a*b + c into fused multiply-adds without ``fastmath``, so results equal CPython's and
NumPy's bit for bit.
"""

from __future__ import annotations

import math
import types

import numba

from orbit_env import dynamics

# Veltkamp's splitting constant 2^27 + 1 and the smallest normal double.
_VELTKAMP = 134217729.0
_DBL_MIN = 2.2250738585072014e-308

# "numpy" error model: a division by zero gives inf/nan (and then a "crash" end) as in NumPy,
# instead of raising inside the loop. No cache=True: Numba checks only the caller's own file for
# changes, so a cached kernel would keep running an old dynamics.py after it was edited.
_JIT = {"error_model": "numpy"}


@numba.njit(**_JIT)
def _square_error(x, square):
    """x*x - fl(x*x) exactly, by Dekker's splitting (the exact value CPython's fma gives)."""
    t = x * _VELTKAMP
    x_hi = t - (t - x)
    x_lo = x - x_hi
    return ((x_hi * x_hi - square) + 2.0 * x_hi * x_lo) + x_lo * x_lo


@numba.njit(**_JIT)
def hypot(x, y):
    """CPython's ``math.hypot(x, y)`` (``vector_norm`` in Modules/mathmodule.c), for floats.

    The operations of :func:`orbit_env.vector.hypot`, on scalars.
    """
    x = abs(x)
    y = abs(y)
    largest = max(x, y)
    if math.isinf(largest):
        return largest
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if largest == 0.0:
        return 0.0
    lift = 1.0
    _, exponent = math.frexp(largest)
    if exponent < -1023:  # the scale 2^-exponent would overflow: lift subnormals first
        x /= _DBL_MIN
        y /= _DBL_MIN
        lift = _DBL_MIN
        _, exponent = math.frexp(largest / _DBL_MIN)
    scale = math.ldexp(1.0, -exponent)
    x *= scale
    y *= scale
    x_squared = x * x
    y_squared = y * y
    csum1 = 1.0 + x_squared
    frac2 = (1.0 - csum1) + x_squared
    csum2 = csum1 + y_squared
    frac2 += (csum1 - csum2) + y_squared
    frac1 = _square_error(x, x_squared) + _square_error(y, y_squared)
    h = math.sqrt(csum2 - 1.0 + (frac1 + frac2))
    h_squared = h * h
    csum3 = csum2 - h_squared
    frac1 -= _square_error(h, h_squared)
    frac2 += (csum2 - csum3) - h_squared
    h += (csum3 - 1.0 + (frac1 + frac2)) / (2.0 * h)
    result = h / scale
    return result * lift if lift != 1.0 else result


def _compile(function, **globals_replaced):
    """njit ``function``'s own code, with some of the globals it calls replaced by compiled ones."""
    namespace = dict(function.__globals__)
    namespace.update(globals_replaced)
    clone = types.FunctionType(function.__code__, namespace, function.__name__, function.__defaults__)
    return numba.njit(**_JIT)(clone)


# ``limit_thrust`` calls math.hypot: give it a "math" whose hypot is the port above.
_math_with_cpython_hypot = types.ModuleType("math_with_cpython_hypot")
_math_with_cpython_hypot.hypot = hypot
equations_of_motion = _compile(dynamics.equations_of_motion)
rk4_zoh = _compile(dynamics.rk4_zoh, equations_of_motion=equations_of_motion)
limit_thrust = _compile(dynamics.limit_thrust, math=_math_with_cpython_hypot)
substeps_for = _compile(dynamics.substeps_for)


@numba.njit(**_JIT)
def physics_step(state, actions, duration, thrust_limit, max_step, mu, thrust, spent):
    """One control step of every copy: the single environment's step, copy by copy.

    Args:
        state: polar states, shape (4, n), km, rad, km/s, rad/s; updated in place.
        actions: normalized actions, shape (n, 2), finite.
        duration: length of each copy's step, s, shape (n,).
        thrust_limit: |u| bound, km/s^2.
        max_step: longest RK4 sub-step, s.
        mu: gravitational parameter, km^3/s^2.
        thrust: out, the applied [u_r, u_theta], shape (2, n), km/s^2.
        spent: out, delta-V of the step, shape (n,), km/s.
    """
    for i in range(actions.shape[0]):
        a_r, a_theta = limit_thrust(actions[i, 0], actions[i, 1], 1.0)
        u_r = a_r * thrust_limit
        u_theta = a_theta * thrust_limit
        dt = duration[i]
        r, theta, r_dot, theta_dot = rk4_zoh(
            state[0, i], state[1, i], state[2, i], state[3, i], u_r, u_theta, dt, substeps_for(dt, max_step), mu
        )
        state[0, i] = r
        state[1, i] = theta
        state[2, i] = r_dot
        state[3, i] = theta_dot
        thrust[0, i] = u_r
        thrust[1, i] = u_theta
        spent[i] = hypot(u_r, u_theta) * dt
