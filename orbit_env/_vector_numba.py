"""Numba kernel of the batched environment's physics (optional: imported only when Numba is).

The kernel runs the single environment's own code: :func:`orbit_env.dynamics.rk4_zoh`'s pieces
``rk4_coefficients`` and ``rk4_substep``, ``equations_of_motion``, ``thrust_magnitude``,
``limit_thrust`` and ``substeps_for``, ``orbit_env.env``'s ``end_code``, ``_observation_entries``
and ``_terminal_reward_entry``, and ``orbit_env.scenarios``' ``terminal_error_entries``, are compiled from their Python source (their globals pointed at
compiled helpers), so the physics is not written again (the NumPy backend in ``orbit_env.vector`` runs the same code on arrays). Numba does not
contract a*b + c into fused multiply-adds without ``fastmath``, so results equal CPython's and
NumPy's bit for bit.
"""

from __future__ import annotations

import sys

import numba
import numpy as np

from orbit_env import constants, dynamics, env, scenarios
from orbit_env.array_forms import numba_cache_keyed_on, rebind_globals

# "numpy" error model: a division by zero gives inf/nan (and then a "crash" end) as in NumPy,
# instead of raising inside the loop. Cached on disk in a folder keyed on every module the kernel
# is compiled from (orbit_env.array_forms.numba_cache_keyed_on): Numba alone would check only
# each function's own file, and a kernel could keep running an old dynamics.py after an edit.
_JIT = {"error_model": "numpy", "cache": True}


def _compile(function, **globals_replaced):
    """njit ``function``'s own code, with some of the globals it calls replaced by compiled ones."""
    return numba.njit(**_JIT)(rebind_globals(function, **globals_replaced))


def _physics_step(state, actions, duration, thrust_limit, max_step, mu, thrust, spent):
    """One control step of every copy: the single environment's step, copy by copy.

    Each copy's thrust is limited and held, and its state advanced by ``rk4_zoh``'s sub-steps
    (``rk4_coefficients``, then ``substeps_for(dt, max_step)`` times ``rk4_substep``), taken
    sub-step by sub-step across all copies: the inner loop runs over the copies, which the
    compiler vectorizes (the same operations per copy, so the same bits).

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
    n = actions.shape[0]
    substeps = np.empty(n, dtype=np.int64)
    h = np.empty(n)
    half = np.empty(n)
    sixth = np.empty(n)
    most = 0
    for i in range(n):
        a_r, a_theta = limit_thrust(actions[i, 0], actions[i, 1], 1.0)
        thrust[0, i] = a_r * thrust_limit
        thrust[1, i] = a_theta * thrust_limit
        substeps[i] = substeps_for(duration[i], max_step)
        h[i], half[i], sixth[i] = rk4_coefficients(duration[i], substeps[i])
        most = max(most, substeps[i])
    for k in range(most):
        for i in range(n):
            if k < substeps[i]:
                state[0, i], state[1, i], state[2, i], state[3, i] = rk4_substep(
                    state[0, i], state[1, i], state[2, i], state[3, i], thrust[0, i], thrust[1, i], h[i], half[i],
                    sixth[i], mu)
    for i in range(n):
        spent[i] = thrust_magnitude(thrust[0, i], thrust[1, i]) * duration[i]


def _step_and_observe(state, actions, t, t_next, thrust_limit, max_step, mu, step_index, n_steps, delta_v, dv_ref,
                      escape_radius, speed_sq, theta_low, theta_high, target, t_f, length, speed, time, horizon,
                      enforced, position_tolerance, velocity_tolerance, terminal_weight,
                      thrust, spent, reward_fuel, codes, observations, terminal_errors, success, reward_terminal):
    """The batched step's per-copy work in one call: :func:`physics_step` from ``t`` to
    ``t_next`` (s, (n,)), the step counted (``step_index``, in place) and its delta-V added to
    ``delta_v`` (km/s, in place) and rewarded (``fuel_reward``), then each copy's end code and
    observation (the single environment's ``end_code`` and ``_observation_entries``), and for
    each copy whose episode ended its terminal error and reward (``Scenario.terminal_error``'s
    ``terminal_error_entries``, ``terminal_reward``'s ``_terminal_reward_entry``). Returns
    whether some copy's episode ended.

    Args (besides physics_step's):
        n_steps: each copy's number of control steps (the last one ends it), (n,); ``dv_ref``
            its fuel reference, km/s.
        escape_radius: km, (n,); ``speed_sq`` (km^2/s^2), ``theta_low``, ``theta_high`` (rad): the
            observation box.
        target: the targets, (4, n); ``t_f`` the transfer times, s, (n,); ``length`` ..
            ``horizon``: the observation scale (km, km/s, s, s).
        enforced: (4, n) bool, the target components each copy enforces; ``position_tolerance``
            (km), ``velocity_tolerance`` (km/s): (n,); ``terminal_weight`` the terminal reward's weight.
        reward_fuel: out, (n,); ``codes``: out, (n,) int64, the end codes (orbit_env.env.END_REASONS);
            ``observations``: out, (n, 12) float32.
        terminal_errors: out, (6, n): position (km), velocity (km/s) and the four component
            errors of each copy that ended, NaN for the others; ``success``: out, (n,) bool;
            ``reward_terminal``: out, (n,), 0 for the copies still flying.
    """
    n = actions.shape[0]
    duration = np.empty(n)
    for i in range(n):
        duration[i] = t_next[i] - t[i]
    physics_step(state, actions, duration, thrust_limit, max_step, mu, thrust, spent)
    ended = False
    for i in range(n):
        step_index[i] += 1
        delta_v[i] = delta_v[i] + spent[i]
        reward_fuel[i] = fuel_reward(spent[i], dv_ref[i])
        x = (state[0, i], state[1, i], state[2, i], state[3, i])
        codes[i] = end_code(x[0], x[1], x[2], x[3], step_index[i] >= n_steps[i], escape_radius[i], speed_sq,
                            theta_low, theta_high)
        goal = (target[0, i], target[1, i], target[2, i], target[3, i])
        if codes[i] != 0:
            ended = True
            error = terminal_error_entries(x, goal, (enforced[0, i], enforced[1, i], enforced[2, i], enforced[3, i]),
                                           position_tolerance[i], velocity_tolerance[i])
            terminal_errors[0, i], terminal_errors[1, i], terminal_errors[2, i] = error[0], error[1], error[2]
            terminal_errors[3, i], terminal_errors[4, i], terminal_errors[5, i] = error[3], error[4], error[5]
            success[i] = error[6]
            reward_terminal[i] = terminal_reward_entry(error[0], error[1], position_tolerance[i],
                                                       velocity_tolerance[i], terminal_weight)
        else:
            for k in range(6):
                terminal_errors[k, i] = np.nan
            success[i] = False
            reward_terminal[i] = 0.0
        entries = observation_entries(x, goal, t_next[i], t_f[i], length, speed, time, horizon)
        for k in range(12):
            observations[i, k] = entries[k]
    return ended


def _observe(state, target, t, t_f, index, length, speed, time, horizon, observations):
    """The observations (``_observation_entries``, float32) of copies ``index`` into rows 0.. of
    ``observations`` (len(index), 12); the other arguments as :func:`step_and_observe`'s."""
    for row in range(index.shape[0]):
        i = index[row]
        entries = observation_entries((state[0, i], state[1, i], state[2, i], state[3, i]),
                                      (target[0, i], target[1, i], target[2, i], target[3, i]), t[i], t_f[i],
                                      length, speed, time, horizon)
        for k in range(12):
            observations[row, k] = entries[k]


with numba_cache_keyed_on(constants, dynamics, env, scenarios, sys.modules[__name__]):
    thrust_magnitude = _compile(dynamics.thrust_magnitude)
    equations_of_motion = _compile(dynamics.equations_of_motion)
    rk4_coefficients = _compile(dynamics.rk4_coefficients)
    rk4_substep = _compile(dynamics.rk4_substep, equations_of_motion=equations_of_motion)
    limit_thrust = _compile(dynamics.limit_thrust, thrust_magnitude=thrust_magnitude)
    substeps_for = _compile(dynamics.substeps_for)
    end_code = _compile(env.end_code)
    fuel_reward = _compile(env.fuel_reward)
    observation_entries = _compile(env._observation_entries)
    meets_tolerances = _compile(scenarios._meets_tolerances)
    terminal_error_entries = _compile(scenarios.terminal_error_entries, _polar_distance=_compile(scenarios._polar_distance),
                                      _meets_tolerances=meets_tolerances)
    terminal_reward_entry = _compile(env._terminal_reward_entry, terminal_penalty=_compile(scenarios.terminal_penalty))
    physics_step = numba.njit(**_JIT)(_physics_step)
    step_and_observe = numba.njit(**_JIT)(_step_and_observe)
    observe = numba.njit(**_JIT)(_observe)
