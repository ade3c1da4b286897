"""Numba kernel of the batched learning aids (optional: imported only when Numba is).

One pass over the copies computes what :class:`agents.batched_wrappers.BatchedLearningAids` needs
each step: the shaping potential (the zero-effort miss of the coast to t_f, or the distance to
the target) and the error features before their squashing (the errors now and, with
``predicted``, of the observed state coasted to t_f). The NumPy path computes the same with ~100
array calls a step, each a few microseconds at a few hundred copies; here they are one call.

Nothing is written again: the kernel is compiled from the functions the NumPy path runs on arrays
(:func:`orbit_env.env._decoded_entries`, :func:`agents.features.tolerance_error_entries`,
:func:`orbit_env.scenarios._polar_distance`, :func:`orbit_env.scenarios.terminal_penalty`) and
from the Kepler row kernel's :func:`orbit_env.kepler._coast_row`. Numba does not contract
a*b + c into fused multiply-adds without ``fastmath``; the transcendental functions are LLVM's
rather than NumPy's, so results agree with the NumPy path to round-off (tests/test_batched_training.py).
"""

from __future__ import annotations

import sys

import numba

from agents import features
from agents.features import signed_log, tolerance_error_entries
from orbit_env import constants, env, kepler, scenarios
from orbit_env.array_forms import njit_chain, numba_cache_keyed_on
from orbit_env.env import _decoded_entries
from orbit_env.scenarios import _polar_distance, terminal_penalty

#: What the potential measures: nothing, the coast to t_f, the target with the polar angle free.
SHAPING_NONE, SHAPING_COAST, SHAPING_TARGET = 0, 1, 2

# Cached on disk in a folder keyed on every module the kernel is compiled from
# (orbit_env.array_forms.numba_cache_keyed_on): Numba alone checks only each function's own file.
_JIT = {"error_model": "numpy", "cache": True}


def _aids_rows(x, t, t_f, obs, target, enforced, position_tolerance, velocity_tolerance, along_weight,
               length, speed, time, horizon, mu, shaping, potential_weight, features, predicted,
               kepler_tolerance, kepler_max_iter, parabolic_tolerance, raw, potential, out):
    """The potential and the observations with their features of every copy; False if a coast
    needs the fallback.

    Args:
        x: the copies' true states, shape (4, n), km, rad, km/s, rad/s; ``t``, ``t_f`` (n,), s.
        obs: the environment's observations, (n, 12) float32 (the features read what a policy sees).
        target: (n, 4); ``enforced`` (n, 4) bool; the tolerances (n,), km and km/s;
            ``along_weight`` (n,): 1.0 where the polar angle is enforced, 0.0 where it is free.
        length, speed, time, horizon: the observation scale (km, km/s, s, s); ``mu`` km^3/s^2.
        shaping: SHAPING_NONE, SHAPING_COAST or SHAPING_TARGET; ``potential_weight`` multiplies
            the terminal penalty (-shaping weight * terminal weight).
        features, predicted: compute the current errors, and those of the coast to t_f.
        kepler_tolerance, kepler_max_iter, parabolic_tolerance: the Kepler solver's constants.
        raw: scratch, (n, 8) float64: the errors in tolerance units (columns 4-7 with ``predicted``).
        potential: out, (n,).
        out: out, with ``features``: the observations followed by their features
            (:func:`agents.features.signed_log` of the errors), (n, 16 or 20) float32.

    Returns False when some coast is one Kepler's solution refuses (near-parabolic, ...): the
    caller then takes the NumPy path, which integrates those rows instead.
    """
    for i in range(obs.shape[0]):
        g = (target[i, 0], target[i, 1], target[i, 2], target[i, 3])
        if shaping == SHAPING_COAST:
            s = (x[0, i], x[1, i], x[2, i], x[3, i])
            duration = t_f[i] - t[i]
            if duration != 0.0:  # a zero duration keeps the state itself, as orbit_env.kepler.coast
                ok, a, b, c, d = _coast_row(s[0], s[1], s[2], s[3], duration, mu, kepler_tolerance,
                                            kepler_max_iter, parabolic_tolerance)
                if not ok:
                    return False
                s = (a, b, c, d)
            # orbit_env.scenarios.state_distance: a component not enforced takes the state's value.
            goal = (g[0] if enforced[i, 0] else s[0], g[1] if enforced[i, 1] else s[1],
                    g[2] if enforced[i, 2] else s[2], g[3] if enforced[i, 3] else s[3])
            position, velocity = _distance(s[0], s[1], s[2], s[3], goal[0], goal[1], goal[2], goal[3])
            potential[i] = potential_weight * _penalty(position, velocity, position_tolerance[i], velocity_tolerance[i])
        elif shaping == SHAPING_TARGET:
            s = (x[0, i], x[1, i], x[2, i], x[3, i])
            goal = (g[0] if enforced[i, 0] else s[0], s[1],  # the polar angle free: the distance to the orbit
                    g[2] if enforced[i, 2] else s[2], g[3] if enforced[i, 3] else s[3])
            position, velocity = _distance(s[0], s[1], s[2], s[3], goal[0], goal[1], goal[2], goal[3])
            potential[i] = potential_weight * _penalty(position, velocity, position_tolerance[i], velocity_tolerance[i])
        else:
            potential[i] = 0.0
        if not features:
            continue
        _, error, t_obs, t_f_obs = _decoded(obs[i], length, speed, time, horizon)
        # DecodedObservation.state_from_target: the exact target plus the observed errors.
        seen = (g[0] + error[0], g[1] + error[1], g[2] + error[2], g[3] + error[3])
        now = _errors(seen, g, position_tolerance[i], velocity_tolerance[i], along_weight[i])
        raw[i, 0], raw[i, 1], raw[i, 2], raw[i, 3] = now
        if predicted:
            to_go = t_f_obs - t_obs
            ahead = seen
            if to_go != 0.0:
                ok, a, b, c, d = _coast_row(seen[0], seen[1], seen[2], seen[3], to_go, mu, kepler_tolerance,
                                            kepler_max_iter, parabolic_tolerance)
                if not ok:
                    return False
                ahead = (a, b, c, d)
            later = _errors(ahead, g, position_tolerance[i], velocity_tolerance[i], along_weight[i])
            raw[i, 4], raw[i, 5], raw[i, 6], raw[i, 7] = later
    if features:
        columns = 8 if predicted else 4
        squashed = _signed_log(raw[:, :columns])
        width = obs.shape[1]
        for i in range(obs.shape[0]):
            for k in range(width):
                out[i, k] = obs[i, k]
            for k in range(columns):
                out[i, width + k] = squashed[i, k]
    return True


with numba_cache_keyed_on(constants, env, features, kepler, scenarios, sys.modules[__name__]):
    _coast_row = njit_chain(vars(kepler), ("_coast_row",))["_coast_row"]
    _decoded = numba.njit(**_JIT)(_decoded_entries)
    _errors = numba.njit(**_JIT)(tolerance_error_entries)
    _distance = numba.njit(**_JIT)(_polar_distance)
    _penalty = numba.njit(**_JIT)(terminal_penalty)
    _signed_log = numba.njit(**_JIT)(signed_log)
    aids_rows = numba.njit(**_JIT)(_aids_rows)
