"""Kepler coasts of many polar states at once: the array form of :func:`orbit_env.kepler.kepler_propagate`.

``orbit_env.kepler.kepler_propagate`` takes one state (and any number of times); learning aids
that coast every copy of a batched environment to its own t_f need one call for N states, each
with its own duration. This module does that with the same formulas in the same order
(osculating elements, Kepler's equation by Newton iteration per element, frozen once converged),
so each row agrees with the scalar function to round-off (~1e-15 relative). Rows the scalar
function would reject (near-parabolic orbits, a solve that does not converge, a non-finite
result) are reported in a mask; :func:`coast_batch` hands those to the scalar
:func:`agents.wrappers.coast_to`, which falls back to RK4 exactly as before.

It belongs in ``orbit_env.kepler`` (one home per formula): it lives here until the core takes it.

Units: km, s, rad, km/s, rad/s; ``mu`` in km^3/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from orbit_env.kepler import _KEPLER_MAX_ITER, _KEPLER_TOL, _PARABOLIC_TOL

__all__ = ["coast_batch", "kepler_propagate_batch", "kepler_propagate_rows"]


def _newton(anomaly: np.ndarray, residual, derivative, mean_anomaly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Newton on ``residual(x) = M`` per element, each element frozen once its step is below tolerance.

    Returns (solution, converged). The scalar solver stops when its (one) element converges; the
    freeze gives every element exactly the iterates the scalar solver would give it.
    """
    x = anomaly.copy()
    active = np.ones(x.shape, dtype=bool)
    for _ in range(_KEPLER_MAX_ITER):
        index = np.flatnonzero(active)
        if not index.size:
            break
        xi = x[index]
        step = (residual(xi, index) - mean_anomaly[index]) / derivative(xi, index)
        xi = xi - step
        x[index] = xi
        done = np.abs(step) < _KEPLER_TOL * np.maximum(1.0, np.abs(xi))
        active[index[done]] = False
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
            E, converged = _newton(start, lambda v, i: v - ee[i] * np.sin(v), lambda v, i: 1.0 - ee[i] * np.cos(v), M)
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
                                   lambda v, i: ee[i] * np.cosh(v) - 1.0, M)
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


def _coast_rows(states, durations, mu, out, ok, tolerance, max_iter, parabolic_tolerance):
    """Row by row, the scalar function's own arithmetic (the kernel Numba compiles, when it is installed).

    Fills ``out`` (n, 4) and ``ok`` (n,) as :func:`kepler_propagate_batch` returns them. The
    solver's constants come in as arguments, so a cached compilation never holds stale ones.
    """
    two_pi = 2.0 * math.pi
    for i in range(states.shape[0]):
        ok[i] = False
        out[i, 0] = out[i, 1] = out[i, 2] = out[i, 3] = math.nan
        r, theta, r_dot, theta_dot = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        t = durations[i]
        if not (math.isfinite(r) and math.isfinite(theta) and math.isfinite(r_dot) and math.isfinite(theta_dot)
                and math.isfinite(t) and r > 0.0):
            continue
        h = r * r * theta_dot
        if h == 0.0:
            continue
        energy = 0.5 * (r_dot * r_dot + (r * theta_dot) * (r * theta_dot)) - mu / r
        p = h * h / mu
        e_cos = p / r - 1.0
        e_sin = r_dot * abs(h) / mu
        e = math.hypot(e_cos, e_sin)
        nu0 = math.atan2(e_sin, e_cos)
        if not (math.isfinite(energy) and math.isfinite(p) and math.isfinite(e)) or energy == 0.0:
            continue
        if abs(1.0 - e) < parabolic_tolerance:
            continue
        a = -mu / (2.0 * energy)
        direction = 1.0 if h > 0.0 else -1.0
        converged = False
        if e < 1.0:
            mean_motion = math.sqrt(mu / (a * a * a))
            E0 = 2.0 * math.atan2(math.sqrt(1.0 - e) * math.sin(nu0 / 2), math.sqrt(1.0 + e) * math.cos(nu0 / 2))
            M = (E0 - e * math.sin(E0)) + mean_motion * t
            revolutions = np.round(M / two_pi)
            M = M - two_pi * revolutions
            E = M + e * math.sin(M) if e < 0.8 else math.pi * np.sign(M)
            for _ in range(max_iter):
                step = (E - e * math.sin(E) - M) / (1.0 - e * math.cos(E))
                E = E - step
                if abs(step) < tolerance * max(1.0, abs(E)):
                    converged = True
                    break
            nu = 2.0 * math.atan2(math.sqrt(1.0 + e) * math.sin(E / 2), math.sqrt(1.0 - e) * math.cos(E / 2))
            nu = nu + two_pi * revolutions
        else:
            mean_motion = math.sqrt(mu / ((-a) * (-a) * (-a)))
            argument = math.sqrt((e - 1.0) / (e + 1.0)) * math.tan(nu0 / 2)
            if not abs(argument) < 1.0:
                continue
            F0 = 2.0 * math.atanh(argument)
            M = (e * math.sinh(F0) - F0) + mean_motion * t
            F = math.asinh(M / e)
            for _ in range(max_iter):
                step = (e * math.sinh(F) - F - M) / (e * math.cosh(F) - 1.0)
                F = F - step
                if abs(step) < tolerance * max(1.0, abs(F)):
                    converged = True
                    break
            nu = 2.0 * math.atan(math.sqrt((e + 1.0) / (e - 1.0)) * math.tanh(F / 2))
        if not converged:
            continue
        radius = p / (1.0 + e * math.cos(nu))
        row = (radius, theta + direction * (nu - nu0), (mu / abs(h)) * e * math.sin(nu), h / (radius * radius))
        if math.isfinite(row[0]) and math.isfinite(row[1]) and math.isfinite(row[2]) and math.isfinite(row[3]):
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = row
            ok[i] = True


def _compiled_coast_rows():
    """:func:`_coast_rows` compiled by Numba (compiles once per process, ~1 s), or None without Numba."""
    global _COMPILED
    if _COMPILED is None:
        try:
            import numba
        except ImportError:
            _COMPILED = False
        else:
            # "numpy" error model: a division by zero gives inf/nan (a rejected row), not an exception.
            # Cached on disk (the first compilation takes seconds): the kernel reads nothing from
            # other modules, so Numba's check of this file's timestamp is enough.
            _COMPILED = numba.njit(error_model="numpy", cache=True)(_coast_rows)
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
    """Row ``i``: :func:`agents.wrappers.coast_to` of ``states[i]`` for ``durations[i]`` s.

    ``scenarios[i]`` (or one scenario for every row, when ``len(scenarios) == 1``) gives the
    integration step of the RK4 fallback for the rows Kepler cannot coast. A zero duration
    returns the state itself, as ``coast_to`` does. Shape (n, 4), float64.
    """
    from agents.wrappers import coast_to

    x = np.asarray(states, dtype=np.float64)
    t = np.asarray(durations, dtype=np.float64)
    out, ok = kepler_propagate_rows(x, t, mu)
    still = t == 0.0
    out[still] = x[still]
    for i in np.flatnonzero(~ok & ~still).tolist():
        out[i] = coast_to(x[i], float(t[i]), scenarios[0] if len(scenarios) == 1 else scenarios[i])
    return out
