"""N copies of :class:`~orbit_env.env.OrbitTransferEnv` stepped at once with array state.

:class:`BatchedOrbitTransferEnv` is a Gymnasium :class:`~gymnasium.vector.VectorEnv` whose copies
follow the single environment exactly: the same RK4 zero-order-hold physics with the same
sub-steps (its own ``rk4_zoh`` code, run on arrays), the same observation formula, bounds, time
grid, rewards and end reasons. On the same scenario and actions it reproduces the single
environment's states, observations and rewards bit for bit. Finished copies are reset in the same
step by default (Gymnasium's "same-step" autoreset, SB3's convention), the observation they ended
with kept in ``info["final_obs"]``; with ``autoreset_mode="next_step"`` (Gymnasium's default, what
its vector wrappers need, and what ``gym.make_vec`` builds) a finished copy returns its final
observation and is reset at the next step, which ignores its action (reward 0), as
``SyncVectorEnv`` does.

Two backends do the per-copy physics (thrust limit, RK4, delta-V): plain NumPy, always there, and
an optional Numba kernel compiled from the same Python source, used when Numba is installed
(``backend="auto"``; the kernel compiles at the first step of a process, ~2 s). Both give
identical numbers; everything else is NumPy.

Units: km, s, rad, km/s, rad/s, km/s^2, as in the single environment.
"""

from __future__ import annotations

import bisect
import copy
import math
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from orbit_env import dynamics, errors
from orbit_env.array_forms import rebind_globals
from orbit_env.constants import R_EARTH
from orbit_env.dynamics import rk4_zoh
from orbit_env.env import (END_REASONS, OrbitTransferEnv, clip_start_observations, encode_observations, fuel_reference,
                           fuel_reward, terminal_reward)
from orbit_env.errors import OrbitEnvInputError, ResetNeeded
from orbit_env.perturbations import (
    PerturbationConfig, PerturbationModel, navigation_solutions, perturbation_config, rk4_zoh_j2,
)
from orbit_env.scenarios import (Scenario, ScenarioFamily, ScenarioLike, _polar_state, state_distance_batch,
                                 within_tolerances)

def _autoreset_mode(mode) -> AutoresetMode:
    """``mode`` as an AutoresetMode: one of it, or its name or value ("same_step", "NextStep", ...);
    DISABLED is not offered (a finished copy must be reset by the env)."""
    allowed = (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP)
    if isinstance(mode, AutoresetMode) and mode in allowed:
        return mode
    if isinstance(mode, str):
        for candidate in allowed:
            if mode in (candidate.value, candidate.name, candidate.name.lower()):
                return candidate
    raise OrbitEnvInputError(f"autoreset_mode must be one of {[m.name.lower() for m in allowed]} "
                             f"(or gymnasium.vector.AutoresetMode.SAME_STEP / NEXT_STEP), got {errors.describe(mode)}")


def make_vector_env(scenario: ScenarioLike | str = "paper-leo", num_envs: int = 1, *,
                    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **kwargs) -> "BatchedOrbitTransferEnv":
    """``gym.make_vec``'s vector entry point: the batched env with Gymnasium's default next-step
    autoreset, so that Gymnasium's vector wrappers take it (``autoreset_mode="same_step"`` for SB3's
    convention; :class:`BatchedOrbitTransferEnv` takes every keyword)."""
    return BatchedOrbitTransferEnv(scenario, num_envs, autoreset_mode=autoreset_mode, **kwargs)


__all__ = ["BACKENDS", "END_REASONS", "PERTURBED_INFO_KEYS", "BatchedOrbitTransferEnv", "EpisodeStarts", "make_vector_env",
           "numba_available"]

#: Where a copy's next episode begins: ``episode_starts(scenario, rng)`` returns ``(t0, state)``
#: (s; a polar state, or None for the reference's x_d(t0)) or None for the scenario's own start.
EpisodeStarts = Callable[[Scenario, np.random.Generator], "tuple[float, Sequence[float] | None] | None"]

_RUNNING, _FINAL_TIME, _CRASH, _ESCAPE, _OUT_OF_BOUNDS = range(len(END_REASONS))
_END_REASON_ARRAY = np.array(END_REASONS)
_NONE = np.zeros(0, dtype=np.int64)  # no copy (read only)
#: Up to this many finished copies, their terminal errors are computed one by one (array calls
#: cost more than the scalar functions for so few).
_FEW = 16
_NONE.flags.writeable = False
#: Entries of ``info["terminal_error"]``, as in :meth:`orbit_env.scenarios.TerminalError.as_dict`.
_TERMINAL_ERROR_KEYS = ("position_km", "velocity_km_s", "r_km", "theta_rad", "r_dot_km_s", "theta_dot_rad_s")
#: Entries ``info`` adds when perturbations are on (the single perturbed environment's).
PERTURBED_INFO_KEYS = ("commanded_thrust", "thrust_limit", "mass_ratio", "navigation_state", "missed_thrust")
#: Names accepted for ``backend``.
BACKENDS = ("auto", "numpy", "numba")

def numba_available() -> bool:
    """Whether the optional Numba backend can be used (Numba imports)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


# --------------------------------------------------------------------------------------------
# Array forms of the single environment's scalar pieces. Each one performs the scalar code's
# floating-point operations in the same order, so results agree bit for bit.
# --------------------------------------------------------------------------------------------


#: :func:`orbit_env.dynamics.thrust_magnitude` element-wise: its code with NumPy's sqrt, which is
#: IEEE's correctly rounded one like ``math.sqrt``, so the bits equal the scalar path's.
thrust_magnitude = rebind_globals(dynamics.thrust_magnitude, math=np)


def limit_thrust(u_r: np.ndarray, u_theta: np.ndarray, thrust_limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Array form of :func:`orbit_env.dynamics.limit_thrust`: scale vectors longer than the limit."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        magnitude = thrust_magnitude(u_r, u_theta)
        overflowed = magnitude == np.inf
        if overflowed.any():  # requests beyond ~1e154: into range first, as the scalar code does
            largest = np.maximum(np.abs(u_r), np.abs(u_theta))
            u_r = np.where(overflowed, u_r / largest, u_r)
            u_theta = np.where(overflowed, u_theta / largest, u_theta)
            magnitude = np.where(overflowed, thrust_magnitude(u_r, u_theta), magnitude)
    over = magnitude > thrust_limit
    divisor = np.where(over, magnitude, 1.0)
    return (np.where(over, (u_r / divisor) * thrust_limit, u_r),
            np.where(over, (u_theta / divisor) * thrust_limit, u_theta))


def substeps_for(duration: np.ndarray, max_step: float) -> np.ndarray:
    """Array form of :func:`orbit_env.dynamics.substeps_for` (integer sub-step counts)."""
    return np.maximum(1, np.ceil(duration / max_step - 1e-9)).astype(np.int64)


def step_counts(control_step: float, t_f, t_end):
    """Control steps up to t_f and after it (the overrun), as :meth:`Scenario.step_end_times` counts."""
    t_f = np.asarray(t_f, dtype=np.float64)
    t_end = np.asarray(t_end, dtype=np.float64)
    return np.ceil((t_f - 0.0) / control_step - 1e-9), np.ceil((t_end - t_f) / control_step - 1e-9)


def step_end_times(step_index, control_step: float, t_f, t_end, n_before, n_after) -> np.ndarray:
    """End time (s) of control step ``step_index`` (0-based), element-wise.

    The array form of :meth:`orbit_env.scenarios.Scenario.step_end_times` (each copy of a family
    has its own grid, so the grid is computed rather than stored): ``start + k * control_step``
    inside each of the two segments [0, t_f] and [t_f, t_end], the last step of each ending
    exactly at its end. ``n_before``, ``n_after`` come from :func:`step_counts`.
    """
    k = np.asarray(step_index) + 1
    in_overrun = k > n_before
    k_in_segment = np.where(in_overrun, k - n_before, k)
    n_in_segment = np.where(in_overrun, n_after, n_before)
    start = np.where(in_overrun, t_f, 0.0)
    stop = np.where(in_overrun, t_end, t_f)
    return np.where(k_in_segment < n_in_segment, start + k_in_segment * control_step, stop)


def _physics_step_numpy(state, actions, duration, thrust_limit, max_step, mu):
    """One control step for every copy, in place on ``state`` (4, n); NumPy backend.

    Returns (u_r, u_theta, spent): the applied thrust (km/s^2) and the delta-V spent (km/s).
    """
    a_r, a_theta = limit_thrust(actions[:, 0], actions[:, 1], 1.0)
    u_r, u_theta = a_r * thrust_limit, a_theta * thrust_limit
    return u_r, u_theta, _integrate(state, u_r, u_theta, duration, max_step, mu, rk4_zoh)


def _integrate(state, u_r, u_theta, duration, max_step, mu, rk4) -> np.ndarray:
    """Fly every copy over ``duration`` (s) under its held thrust (km/s^2), in place on ``state``
    (4, n), with ``rk4`` (``rk4_zoh`` or ``rk4_zoh_j2``, on arrays); returns the delta-V spent, km/s."""
    substeps = substeps_for(duration, max_step)
    first = int(substeps[0])
    if np.all(substeps == first):
        groups = [(first, None)]
    else:  # rk4_zoh takes one sub-step count: run each count on its own copies
        groups = [(int(count), np.flatnonzero(substeps == count)) for count in np.unique(substeps)]
    for count, index in groups:
        if index is None:
            # Copies of the rows: rk4_zoh updates its arguments with +=, in place for arrays.
            rows = [row.copy() for row in state]
            state[:] = rk4(*rows, u_r, u_theta, duration, count, mu)
        else:
            rows = [row[index] for row in state]
            state[:, index] = rk4(*rows, u_r[index], u_theta[index], duration[index], count, mu)
    return thrust_magnitude(u_r, u_theta) * duration


_step_and_observe = None  # orbit_env._vector_numba.step_and_observe, imported (and compiled) at first use


def _resolve_backend(backend: str) -> str:
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise OrbitEnvInputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "numba" if numba_available() else "numpy"
    if backend == "numba" and not numba_available():
        raise OrbitEnvInputError("backend='numba' needs the optional numba package (pip install numba)")
    return backend


def _as_actions(actions: object, n: int) -> np.ndarray:
    """Actions of shape (n, 2) as float64, or OrbitEnvInputError (not real numbers, misshapen, non-finite)."""
    if type(actions) is np.ndarray and actions.dtype.kind == "f":
        a = np.asarray(actions, dtype=np.float64)
    else:
        a = errors.real_array(actions, "actions")
    if a.shape != (n, 2):
        raise OrbitEnvInputError(f"actions must have shape ({n}, 2), got {a.shape}")
    if not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise OrbitEnvInputError(f"actions must be finite; copies {bad[:10].tolist()} are not: {a[bad[:3]].tolist()}")
    return a


class BatchedOrbitTransferEnv(VectorEnv):
    """``num_envs`` copies of :class:`~orbit_env.env.OrbitTransferEnv`, stepped as arrays.

    Args:
        scenario: a registered scenario id, a Scenario or a ScenarioFamily (each copy of a family
            draws its own scenario at every reset).
        num_envs: number of copies, >= 1.
        control_step: overrides the scenario's control step, s.
        terminal_weight: weight of the terminal reward term (as the single environment).
        backend: "auto" (Numba when installed, else NumPy), "numpy" or "numba".
        episode_starts: where each episode enters its problem (below), or None.
        perturbations: a :class:`~orbit_env.perturbations.PerturbationConfig`, a preset name
            ("none", "realistic", "harsh") or None: every copy flies the model error of
            :class:`~orbit_env.perturbations.PerturbedOrbitTransferEnv`, with its own draws (copy i
            reseeded with the seed it is reset with, as that environment is); the thrust model
            runs per copy on plain floats, the integration on arrays (NumPy whatever the backend).

    Spaces: ``single_observation_space`` and ``single_action_space`` are the single
    environment's; ``observation_space`` is (num_envs, 12) float32, ``action_space``
    (num_envs, 2) float32 in [-1, 1] (longer thrust vectors are scaled to the bound, as there).

    Invalid arguments raise :class:`~orbit_env.errors.OrbitEnvInputError` (a ``ValueError``) naming
    the argument, the value and what is allowed; ``step`` before ``reset`` raises
    :class:`~orbit_env.errors.ResetNeeded`.

    ``reset(seed=s)`` seeds copy i with ``s + i`` (or ``seed`` may be a list of num_envs seeds):
    copy i then draws the same scenarios as ``OrbitTransferEnv(...).reset(seed=s + i)`` followed
    by plain resets. Options: ``initial_state`` ([r, theta, r_dot, theta_dot] for every copy, or
    shape (num_envs, 4)), ``initial_time`` (s, one number or shape (num_envs,): enter the problem
    part-way, as the single environment's option of that name does) and ``reset_mask`` (bool
    (num_envs,): reset only those copies). Automatic resets start at t = 0, unless
    ``episode_starts`` is given: then every episode a copy starts without those options (plain and
    automatic resets) asks ``episode_starts(scenario, rng)`` (the copy's scenario and seeded
    generator) for ``(t0, state)``, entering part-way at t0 from ``state`` (None: x_d(t0)), or
    ``None`` for the usual start: a start curriculum for training.

    ``step(actions)`` takes actions of shape (num_envs, 2) (NaN, infinite or misshapen raise
    ``ValueError``) and returns ``(observations, rewards, terminated, truncated, info)`` with
    arrays of leading size num_envs; ``truncated`` is always False. A copy that terminated is
    reset at once: its returned observation is the first of the next episode. ``info`` is a dict
    of arrays describing the step just taken (for a finished copy, its last step): ``state``
    (num_envs, 4), ``t``, ``delta_v``, ``thrust`` (num_envs, 2), ``reward_fuel``,
    ``reward_terminal``; when a copy terminated also ``end_reason`` (str, "" for running
    copies), ``terminal_error`` (dict of arrays, NaN for running copies), ``success``,
    ``final_obs`` (num_envs, 12: the observation each copy reached before any reset), each with
    the boolean mask ``_<key>`` of the copies it applies to (Gymnasium's vector-info convention).
    With perturbations on, ``info`` adds the single perturbed environment's entries as arrays
    (``commanded_thrust`` (num_envs, 2), ``thrust_limit``, ``mass_ratio``, ``navigation_state``
    (num_envs, 4), ``missed_thrust``), ``state`` is the true state and the observations are
    encoded from the navigation solution; copy i then reproduces
    ``PerturbedOrbitTransferEnv(...).reset(seed=s + i)`` and its steps bit for bit.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        scenario: ScenarioLike | str = "paper-leo",
        num_envs: int = 1,
        *,
        control_step: float | None = None,
        terminal_weight: float = 0.1,
        backend: str = "auto",
        episode_starts: EpisodeStarts | None = None,
        perturbations: PerturbationConfig | str | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
    ) -> None:
        num_envs = errors.integer(num_envs, "num_envs", low=1, high=errors.MAX_NUM_ENVS)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        # The instance's own metadata: Gymnasium's wrappers read the mode from it.
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        if render_mode not in (None, "rgb_array"):
            raise OrbitEnvInputError(f"render_mode must be None or 'rgb_array' (one frame per copy from render()), "
                                     f"got {errors.describe(render_mode)}; for a window use OrbitTransferEnv(render_mode='human')")
        self.render_mode = render_mode
        self.perturbations = perturbation_config(perturbations)
        if episode_starts is not None and not callable(episode_starts):
            raise OrbitEnvInputError(f"episode_starts must be callable (scenario, rng) -> (t0, state) or None, "
                                     f"got {errors.describe(episode_starts)}")
        self._episode_starts = episode_starts
        # The single environment validates the arguments and owns the scale, bounds and spaces.
        template = OrbitTransferEnv(scenario, control_step=control_step, terminal_weight=terminal_weight)
        self.base_scenario: ScenarioLike = template.base_scenario
        self.terminal_weight = template.terminal_weight
        self.observation_scale = template.observation_scale
        self._bounds = template._bounds
        self.backend = _resolve_backend(backend)
        self.num_envs = num_envs
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        base = self.base_scenario
        # A family's draws share these; only the end points and times vary between copies.
        self._thrust_limit = base.thrust_limit
        self._max_step = base.max_integration_step
        self._mu = base.mu
        self._control_step = base.control_step
        #: The scenario each copy is flying (None before the first reset).
        self.scenarios: list[Scenario | None] = [None] * num_envs
        self._copy_rngs: list[np.random.Generator] | None = None
        n = num_envs
        self._x = np.zeros((4, n))
        self._target = np.zeros((4, n))
        self._t = np.zeros(n)
        self._step_index = np.zeros(n, dtype=np.int64)
        self._grid: np.ndarray | bool | None = None  # the one time grid of all copies, when they share it
        self._kept_values: tuple | None = None  # (scenario, its _episode_values_of)
        self._t_f = np.ones(n)
        self._t_end = np.ones(n)
        self._n_before = np.ones(n)
        self._n_after = np.zeros(n)
        self._n_steps = np.ones(n, dtype=np.int64)
        self._dv_ref = np.ones(n)
        self._escape_radius = np.ones(n)
        # Each copy's terminal-error terms (the compiled step computes a finished copy's errors).
        self._enforced = np.ones((4, n), dtype=bool)
        self._position_tolerance = np.ones(n)
        self._velocity_tolerance = np.ones(n)
        self._delta_v = np.zeros(n)
        self._thrust = np.zeros((2, n))
        #: Next-step autoreset: the copies that finished at the last step and reset at the next.
        self._pending = np.zeros(n, dtype=bool)
        self._started = False
        # Each copy's path this episode and its renderer, kept only when rendering.
        self._paths: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._renderers: list = [None] * n
        config = self.perturbations
        #: One perturbation model per copy (None: the unperturbed environment's own step).
        self._models = [PerturbationModel(config) for _ in range(n)] if config.active else None
        #: The states the observations are encoded from, when navigation has errors.
        self._navigation_x = np.zeros((4, n)) if config.navigation_errors else None

    # -- episodes ------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every copy (or those in ``options["reset_mask"]``); returns (observations, info)."""
        options = errors.options_mapping(options, ("initial_state", "initial_time", "reset_mask"))
        n = self.num_envs
        if "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (n,) or mask.dtype != bool:
                raise OrbitEnvInputError(f"reset_mask must be a bool array of shape ({n},), got {mask.dtype} {mask.shape}")
            if not self._started and not mask.all():
                raise OrbitEnvInputError("the first reset must reset every copy")
        else:
            mask = np.ones(n, dtype=bool)
        indices = np.flatnonzero(mask)
        seeds = self._check_seed(seed)
        initial_states = None
        if "initial_state" in options:
            given = errors.real_array(options["initial_state"], "options['initial_state']", "km, rad, km/s, rad/s")
            if given.shape not in ((4,), (n, 4)):
                raise OrbitEnvInputError(f"initial_state must have shape (4,) or ({n}, 4), got {given.shape}")
            initial_states = np.broadcast_to(given, (n, 4))
            for i in [0] if given.shape == (4,) else indices.tolist():
                _polar_state("options['initial_state']" + ("" if given.shape == (4,) else f"[{i}]"), initial_states[i])
        initial_times = None
        if "initial_time" in options:
            given = errors.real_array(options["initial_time"], "options['initial_time']", "s")
            if given.shape not in ((), (n,)):
                raise OrbitEnvInputError(f"initial_time must be one number or have shape ({n},), got {given.shape}")
            initial_times = np.broadcast_to(given, (n,))
        self._seed(seeds, indices)
        # A failed start leaves copies half reset: step() then asks for a full reset.
        self._started = False
        self._pending[indices] = False
        if initial_times is None:
            self._start_episodes(indices, initial_states)
        else:
            self._enter_episodes(indices, initial_times, initial_states)
        self._start_perturbations(indices)
        self._started = True
        self._start_paths(indices)
        observations = self._observations()
        if initial_states is not None or self._navigation_x is not None:
            # A start beyond the bounds (it ends at the first step) or seen beyond them by the
            # navigation solution: clipped into the space.
            observations = clip_start_observations(observations, self.single_observation_space)
        zeros = np.zeros(n)
        return observations, self._info(zeros, zeros)

    def step(self, actions):
        """Advance every copy one control step; see the class docstring for what comes back."""
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        n = self.num_envs
        a = _as_actions(actions, n)
        held = self._begin_pending_episodes()

        t_next = self._step_end_times()
        fused = self.backend == "numba" and self._models is None
        if fused:  # physics, bookkeeping, end codes, observations and terminal errors in one compiled call
            thrust, spent, reward_fuel, codes, observations, ended, compiled_terminal = self._compiled_step(a, t_next)
            self._thrust = thrust
        else:
            duration = t_next - self._t
            with np.errstate(all="ignore"):  # a diverging copy ends (see _end_codes) and is reported below
                if self._models is None:
                    u_r, u_theta, spent = _physics_step_numpy(self._x, a, duration, self._thrust_limit,
                                                              self._max_step, self._mu)
                else:
                    u_r, u_theta, spent = self._perturbed_physics_step(a, t_next, duration)
            self._step_index += 1
            self._delta_v = self._delta_v + spent
            self._thrust = np.stack((u_r, u_theta))
            reward_fuel = fuel_reward(spent, self._dv_ref)
            codes = self._end_codes()
            ended = (codes != _RUNNING).any()
        self._t = t_next
        terminated = codes != _RUNNING
        done = np.flatnonzero(terminated) if ended else _NONE
        if done.size:
            # Every non-finite state ends its episode (_end_codes), so checking the ended copies is enough.
            finite = np.isfinite(self._x[:, done]).all(axis=0)
            if not finite.all():
                self._diverged(done[~finite])
        if self._navigation_x is not None:
            self._navigate(np.arange(n))
        if held is not None:
            # The copies reset at this step (next-step autoreset) stay at their start: this step
            # moved them with actions they ignore; put them back, with nothing spent and no end.
            self._restore_held(held)
            codes[held[0]] = _RUNNING
            reward_fuel[held[0]] = 0.0
            terminated = codes != _RUNNING
            ended = terminated.any()
            done = np.flatnonzero(terminated) if ended else _NONE
        if not fused:
            observations = self._observations()
        elif held is not None:
            observations[held[0]] = self._observations(held[0])
        if self._navigation_x is not None:  # a noisy solution may leave the box: clipped, as there
            observations = np.clip(observations, self.single_observation_space.low, self.single_observation_space.high)
        if fused:
            terminal_errors, success, reward_terminal = compiled_terminal
            if held is not None:
                reward_terminal[held[0]] = 0.0
        else:
            reward_terminal = np.zeros(n)
        if self.render_mode is not None:
            for i in range(n):
                self._paths[i].append(self._x[:, i].copy())
            if held is not None:
                self._start_paths(held[0])
        if not done.size:
            info = self._info(reward_fuel, reward_terminal)
            return observations, reward_fuel + reward_terminal, terminated, np.zeros(n, dtype=bool), info

        if fused:  # a state gone huge gives an infinite terminal reward: the batch needs a reset
            finite = np.isfinite(reward_terminal[done])
            if not finite.all():
                self._diverged(done[~finite])
        else:
            terminal_errors, success = self._terminal_errors(done, reward_terminal)
        # As in the single environment: an early end may leave the box, so clip its observation.
        early = np.flatnonzero(terminated & (codes != _FINAL_TIME))
        if early.size and self._navigation_x is None:  # (with navigation every observation is clipped)
            observations[early] = np.clip(observations[early], self.single_observation_space.low,
                                          self.single_observation_space.high)
        info = self._info(reward_fuel, reward_terminal)
        info["end_reason"] = _END_REASON_ARRAY[codes]
        info["terminal_error"] = {key: terminal_errors[k] for k, key in enumerate(_TERMINAL_ERROR_KEYS)}
        info["success"] = success
        info["final_obs"] = observations.copy()
        for key in ("end_reason", "terminal_error", "success", "final_obs"):
            info[f"_{key}"] = terminated
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._pending[done] = True  # they reset at the next step; their final observation now
            return observations, reward_fuel + reward_terminal, terminated, np.zeros(n, dtype=bool), info
        self._start_episodes(done, None)
        self._start_perturbations(done)
        self._start_paths(done)
        observations[done] = self._observations(done)
        if self._navigation_x is not None:
            observations[done] = np.clip(observations[done], self.single_observation_space.low,
                                         self.single_observation_space.high)
        return observations, reward_fuel + reward_terminal, terminated, np.zeros(n, dtype=bool), info

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: the copies hold no windows or processes."""

    def render(self) -> tuple[np.ndarray, ...] | None:
        """With ``render_mode="rgb_array"``: one RGB frame per copy, its path this episode, craft and
        last thrust, as :meth:`OrbitTransferEnv.render` draws them (a copy that has just finished
        shows its new episode's start, as same-step autoreset leaves it); None otherwise."""
        if self.render_mode is None:
            return None
        if not self._started:
            raise ResetNeeded("call reset() before render()")
        from orbit_env.rendering import OrbitRenderer

        frames = []
        for i, scenario in enumerate(self.scenarios):
            renderer = self._renderers[i]
            if renderer is None or renderer.scenario is not scenario:
                renderer = self._renderers[i] = OrbitRenderer(scenario, scenario.reference_trajectory)
            path = self._paths[i]
            thrust = (0.0, 0.0) if len(path) == 1 else tuple(self._thrust[:, i])  # a new episode: no thrust yet
            frames.append(renderer.draw(path, path[-1], thrust))
        return tuple(frames)

    def _start_paths(self, indices: np.ndarray) -> None:
        """The copies ``indices`` have just started an episode: each path is its start state."""
        if self.render_mode is None:
            return
        for i in np.asarray(indices).tolist():
            self._paths[i] = [self._x[:, i].copy()]

    # -- internals -----------------------------------------------------------------------------
    def _begin_pending_episodes(self):
        """Next-step autoreset: the copies that finished at the last step begin their next episode
        now (exactly as a same-step reset would have begun it), and their start is saved so that
        this step leaves them there. Returns (indices, saved start) or None when no copy waits."""
        if not self._pending.any():
            return None
        held = np.flatnonzero(self._pending)
        self._pending[held] = False
        self._start_episodes(held, None)
        self._start_perturbations(held)
        self._start_paths(held)
        saved = (self._x[:, held].copy(), self._t[held].copy(), self._step_index[held].copy(),
                 self._delta_v[held].copy(),
                 None if self._navigation_x is None else self._navigation_x[:, held].copy(),
                 None if self._models is None else [copy.deepcopy(self._models[i]) for i in held.tolist()])
        return held, saved

    def _restore_held(self, held) -> None:
        """Put the copies of :meth:`_begin_pending_episodes` back at their saved start."""
        indices, (x, t, step_index, delta_v, navigation_x, models) = held
        self._x[:, indices] = x
        self._t[indices] = t
        self._step_index[indices] = step_index
        self._delta_v[indices] = delta_v
        self._thrust[:, indices] = 0.0
        if navigation_x is not None:
            self._navigation_x[:, indices] = navigation_x
        if models is not None:
            for i, model in zip(indices.tolist(), models):
                self._models[i] = model

    def _diverged(self, copies: np.ndarray) -> None:
        """Raise for copies whose state (or terminal reward) became non-finite; the batch needs a reset."""
        self._started = False
        raise OrbitEnvInputError(
            f"the RK4 integration diverged (non-finite state or reward) for copies {copies[:10].tolist()}; "
            f"max_integration_step = {self._max_step!r} s is too long for these trajectories (shorten it); "
            "call reset() to go on"
        )

    def _check_seed(self, seed) -> list[int | None] | int | None:
        """``seed`` checked: None, a non-negative integer, or a list of num_envs of those."""
        if isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs:
                raise OrbitEnvInputError(f"seed must be an int or a list of {self.num_envs} seeds, got {len(seed)}")
            return [errors.seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
        return errors.seed(seed)

    def _seed(self, seed, indices: np.ndarray) -> None:
        """Per-copy generators, for the scenario draws of a family and ``episode_starts`` (copy i: seed + i)."""
        if isinstance(seed, list):
            seeds = list(seed)
        elif seed is None:
            seeds = [None] * self.num_envs
        else:
            seeds = [seed + i for i in range(self.num_envs)]
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        if self._models is not None:  # as the single environment: a seeded reset restarts the streams
            for i in indices.tolist():
                if seeds[i] is not None:
                    self._models[i].reseed(seeds[i])
        if not isinstance(self.base_scenario, ScenarioFamily) and self._episode_starts is None:
            return  # a single scenario draws nothing
        if self._copy_rngs is None:
            self._copy_rngs = [seeding.np_random(s)[0] for s in seeds]
        elif any(s is not None for s in seeds):
            for i in indices.tolist():
                if seeds[i] is not None:
                    self._copy_rngs[i] = seeding.np_random(seeds[i])[0]

    def _start_episodes(self, indices: np.ndarray, initial_states: np.ndarray | None, draw_starts: bool = True) -> None:
        """Begin a new episode on copies ``indices`` (the single environment's reset, per copy);
        with ``episode_starts`` (and ``draw_starts``), each copy then draws where it enters."""
        base = self.base_scenario
        if isinstance(base, Scenario) and initial_states is None:
            self._set_episodes(indices, [base])  # every copy flies the one scenario
        else:
            scenarios = []
            for i in indices.tolist():
                scenario = base.sample(self._copy_rngs[i]) if isinstance(base, ScenarioFamily) else base
                if initial_states is not None:
                    scenario = scenario.with_initial_state(initial_states[i])
                scenarios.append(scenario)
            self._set_episodes(indices, scenarios)
        if self._episode_starts is None or initial_states is not None or not draw_starts:
            return
        for i in indices.tolist():
            drawn = self._episode_starts(self.scenarios[i], self._copy_rngs[i])
            if drawn is not None:
                t0, state = drawn
                self._enter_copy(i, t0, state, "episode_starts' start time")

    def _enter_episodes(self, indices: np.ndarray, initial_times: np.ndarray, initial_states: np.ndarray | None) -> None:
        """Copies ``indices`` enter their problem part-way (the single environment's ``initial_time``
        reset): at ``initial_times[i]`` on the scenario's grid, from ``initial_states[i]`` or x_d(t)."""
        self._start_episodes(indices, None, draw_starts=False)
        for i in indices.tolist():
            self._enter_copy(i, initial_times[i], None if initial_states is None else initial_states[i],
                             f"options['initial_time'][{i}]")

    def _enter_copy(self, i: int, t0, state, name: str) -> None:
        """Copy ``i``, its episode just started, enters it at t0 (s) from ``state`` (None: x_d(t0))."""
        scenario = self.scenarios[i]
        t0 = errors.real_number(t0, name, "s", low=0.0, high=scenario.t_f, high_inclusive=False)
        if state is None:
            state = scenario.reference_trajectory.state(t0)
        else:
            state = _polar_state(f"the state entered with {name}", state)
        self._x[:, i] = state
        self._t[i] = t0
        # The grid's end times as the single environment lists them: the first after t0.
        self._step_index[i] = bisect.bisect_right(scenario.step_end_times(), t0)

    def _set_episodes(self, indices: np.ndarray, scenarios: list[Scenario]) -> None:
        """Copies ``indices`` start flying ``scenarios``: one per copy, or one for all of them."""
        if not indices.size:
            return
        # Per-copy values gathered first, then one array assignment each (not one per copy).
        values = self._episode_values(scenarios[0]) if len(scenarios) == 1 else self._episode_values_of(scenarios)
        initial, target, t_f, t_end, n_before, n_after, dv_ref, escape_radius, enforced, tolerances = values
        self._x[:, indices] = initial
        self._t[indices] = 0.0
        self._step_index[indices] = 0
        self._delta_v[indices] = 0.0
        self._thrust[:, indices] = 0.0
        rows = indices.tolist()
        if len(scenarios) == 1 and all(self.scenarios[i] is scenarios[0] for i in rows):
            return  # copies flying the one scenario again: its per-copy constants are in place
        self._target[:, indices] = target
        self._t_f[indices] = t_f
        self._t_end[indices] = t_end
        self._n_before[indices] = n_before
        self._n_after[indices] = n_after
        self._n_steps[indices] = (n_before + n_after).astype(np.int64)
        self._dv_ref[indices] = dv_ref
        self._escape_radius[indices] = escape_radius
        self._enforced[:, indices] = enforced
        self._position_tolerance[indices], self._velocity_tolerance[indices] = tolerances
        for i, scenario in zip(rows, scenarios * len(rows) if len(scenarios) == 1 else scenarios):
            self.scenarios[i] = scenario
        if self._grid is not None and not (isinstance(self._grid, np.ndarray) and (t_f == self._grid_key[0]).all()
                                           and (t_end == self._grid_key[1]).all()):
            self._grid = None  # the copies' time grids may differ now (see _step_end_times)

    def _episode_values_of(self, scenarios: list[Scenario]) -> tuple:
        """What an episode of each of ``scenarios`` starts with, as columns: the initial states and
        targets (4, k), t_f, t_end, the steps before and after t_f, dv_ref and the escape radius (k,),
        the enforced target components (4, k) and the position and velocity tolerances (2, k)."""
        t_f = np.array([s.t_f for s in scenarios])
        t_end = np.array([s.t_end for s in scenarios])
        n_before, n_after = step_counts(self._control_step, t_f, t_end)
        # The escape radius the observation bounds were built for caps each copy's (as in the
        # single environment).
        return (np.array([s.initial_state for s in scenarios]).T, np.array([s.target_state for s in scenarios]).T,
                t_f, t_end, n_before, n_after, np.array([fuel_reference(s) for s in scenarios]),
                np.array([min(s.escape_radius, self._bounds.escape_radius) for s in scenarios]),
                np.array([s.enforced for s in scenarios], dtype=bool).T,
                np.array([(s.position_tolerance, s.velocity_tolerance) for s in scenarios]).T)

    def _episode_values(self, scenario: Scenario) -> tuple:
        """:meth:`_episode_values_of` one scenario, kept (every reset of a single scenario needs it)."""
        kept = self._kept_values
        if kept is None or kept[0] is not scenario:
            kept = self._kept_values = (scenario, self._episode_values_of([scenario]))
        return kept[1]

    def _step_end_times(self) -> np.ndarray:
        """Each copy's end time of its next control step, s (:func:`step_end_times`).

        While every copy flies the same grid (one scenario), the grid is tabulated once by the
        same function and looked up, instead of computed anew each step."""
        if self._grid is None:
            same = (self._t_f == self._t_f[0]).all() and (self._t_end == self._t_end[0]).all()
            if same:
                steps = np.arange(int(self._n_steps[0]))
                self._grid = step_end_times(steps, self._control_step, self._t_f[0], self._t_end[0],
                                            self._n_before[0], self._n_after[0])
                self._grid_key = (self._t_f[0], self._t_end[0])
            else:
                self._grid = False
        if self._grid is False:
            return step_end_times(self._step_index, self._control_step, self._t_f, self._t_end,
                                  self._n_before, self._n_after)
        # A copy past its last step has ended and been reset, so every index is on the grid.
        return self._grid[self._step_index]

    def _end_codes(self) -> np.ndarray:
        """The single environment's ``_end_reason`` for every copy, as codes into END_REASONS."""
        r, theta, r_dot, theta_dot = self._x
        bounds = self._bounds
        with np.errstate(invalid="ignore", over="ignore"):
            # Written so that NaN anywhere in the state counts as outside (or as a crash, for r).
            outside = (~(r_dot * r_dot + (r * theta_dot) ** 2 <= bounds.speed_sq)
                       | ~((bounds.theta_low <= theta) & (theta <= bounds.theta_high)))
            # Lowest priority first: each later test overrides (crash > escape > bounds > time).
            codes = np.where(self._step_index >= self._n_steps, _FINAL_TIME, _RUNNING)
            codes = np.where(outside, _OUT_OF_BOUNDS, codes)
            codes = np.where(r > self._escape_radius, _ESCAPE, codes)
            codes = np.where(~(r > R_EARTH), _CRASH, codes)  # also catches a NaN radius
        return codes

    def _start_perturbations(self, indices: np.ndarray) -> None:
        """Copies ``indices``, their episodes just begun, draw their perturbations (and are navigated)."""
        if self._models is None:
            return
        for i in indices.tolist():
            self._models[i].start_episode(self.scenarios[i], self._thrust_limit)
        if self._navigation_x is not None:
            self._navigate(indices)

    def _terminal_errors(self, done: np.ndarray, reward_terminal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The terminal errors (rows in _TERMINAL_ERROR_KEYS' order, (6, n), NaN for copies not
        in ``done``) and successes (n,) of the copies ``done``, their terminal rewards written into
        ``reward_terminal``: :meth:`Scenario.terminal_error` and ``terminal_reward`` on the rows of
        each scenario at once (``state_distance_batch`` is ``state_distance``'s array form)."""
        n = self.num_envs
        terminal_errors = np.full((len(_TERMINAL_ERROR_KEYS), n), np.nan)
        success = np.zeros(n, dtype=bool)
        if done.size <= _FEW:  # a few copies: the scalar functions are faster than array calls
            for i in done.tolist():
                scenario = self.scenarios[i]
                try:  # float ** 2 raises OverflowError for a state gone huge
                    error = scenario.terminal_error(self._x[:, i])
                    reward_terminal[i] = terminal_reward(scenario, error, self.terminal_weight)
                except OverflowError:
                    reward_terminal[i] = math.inf
                if not math.isfinite(reward_terminal[i]):
                    self._diverged(np.array([i]))
                terminal_errors[:, i] = list(error.as_dict().values())
                success[i] = error.success
            return terminal_errors, success
        groups: dict[int, tuple[Scenario, list[int]]] = {}
        for i in done.tolist():
            groups.setdefault(id(self.scenarios[i]), (self.scenarios[i], []))[1].append(i)
        for scenario, rows in groups.values():
            rows = np.array(rows)
            state = self._x[:, rows].T
            target = np.asarray(scenario.target_state, dtype=np.float64)
            enforced = np.asarray(scenario.enforced, dtype=bool)
            with np.errstate(over="ignore", invalid="ignore"):  # a state gone huge: an infinite reward, below
                position, velocity = state_distance_batch(state, target, enforced)
                reward = terminal_reward(scenario, SimpleNamespace(position_km=position, velocity_km_s=velocity),
                                         self.terminal_weight)
            if not np.isfinite(reward).all():
                self._diverged(rows[~np.isfinite(reward)])
            reward_terminal[rows] = reward
            terminal_errors[0, rows] = position
            terminal_errors[1, rows] = velocity
            terminal_errors[2:, rows] = np.where(enforced, state - target, 0.0).T
            success[rows] = within_tolerances(scenario, position, velocity)
        return terminal_errors, success

    def _compiled_step(self, actions: np.ndarray, t_next: np.ndarray):
        """The nominal step by the Numba kernel, in place on the state, the step counts and the
        delta-V so far: the applied thrust (2, n) and the spent delta-V as the backends return
        them, the fuel rewards, the end codes (as :meth:`_end_codes`), the observations (as
        :meth:`_observations`) after it, whether some copy ended, and (terminal errors,
        successes, terminal rewards) as :meth:`_terminal_errors` gives them."""
        global _step_and_observe
        if _step_and_observe is None:
            from orbit_env._vector_numba import step_and_observe as _step_and_observe
        n = self.num_envs
        thrust = np.empty((2, n))
        spent = np.empty(n)
        reward_fuel = np.empty(n)
        codes = np.empty(n, dtype=np.int64)
        observations = np.empty((n, 12), dtype=np.float32)
        terminal_errors = np.empty((len(_TERMINAL_ERROR_KEYS), n))
        success = np.empty(n, dtype=bool)
        reward_terminal = np.empty(n)
        bounds, scale = self._bounds, self.observation_scale
        ended = _step_and_observe(self._x, np.ascontiguousarray(actions), self._t, t_next, self._thrust_limit,
                                  self._max_step, self._mu, self._step_index, self._n_steps, self._delta_v, self._dv_ref,
                                  self._escape_radius, bounds.speed_sq, bounds.theta_low, bounds.theta_high,
                                  self._target, self._t_f, scale.length, scale.speed, scale.time, scale.horizon,
                                  self._enforced, self._position_tolerance, self._velocity_tolerance,
                                  float(self.terminal_weight), thrust, spent, reward_fuel, codes, observations,
                                  terminal_errors, success, reward_terminal)
        return thrust, spent, reward_fuel, codes, observations, ended, (terminal_errors, success, reward_terminal)

    def _perturbed_physics_step(self, actions: np.ndarray, t_next: np.ndarray, duration: np.ndarray):
        """The perturbed step for every copy, in place on the state: (u_r, u_theta, spent) as the backends'."""
        a_r, a_theta = limit_thrust(actions[:, 0], actions[:, 1], 1.0)
        thrust = np.empty((2, self.num_envs))
        t = self._t.tolist()
        ends = t_next.tolist()
        for i, (model, command_r, command_theta) in enumerate(zip(self._models, a_r.tolist(), a_theta.tolist())):
            thrust[:, i] = model.thrust(command_r, command_theta, t[i], ends[i], self._thrust_limit)
        rk4 = rk4_zoh_j2 if self.perturbations.j2 else rk4_zoh
        spent = _integrate(self._x, thrust[0], thrust[1], duration, self._max_step, self._mu, rk4)
        return thrust[0], thrust[1], spent

    def _navigate(self, indices: np.ndarray) -> None:
        """The navigation solutions of copies ``indices`` (their observations' states)."""
        if not indices.size:
            return
        noises = np.array([self._models[i].navigation_noise() for i in indices.tolist()])
        self._navigation_x[:, indices] = navigation_solutions(self._x[:, indices].T, noises, self.perturbations).T

    def _observations(self, index: np.ndarray | None = None) -> np.ndarray:
        x = self._x if self._navigation_x is None else self._navigation_x
        if index is not None and self.backend == "numba":  # a few copies: the compiled formula
            from orbit_env._vector_numba import observe

            scale = self.observation_scale
            out = np.empty((len(index), 12), dtype=np.float32)
            observe(x, self._target, self._t, self._t_f, np.asarray(index, dtype=np.int64), scale.length, scale.speed,
                    scale.time, scale.horizon, out)
            return out
        if index is None:
            return encode_observations(x, self._target, self._t, self._t_f, self.observation_scale)
        return encode_observations(x[:, index], self._target[:, index], self._t[index], self._t_f[index],
                                   self.observation_scale)

    def _info(self, reward_fuel, reward_terminal) -> dict[str, Any]:
        # Copies: the internal arrays change in place at the next step or reset.
        info = {
            "state": self._x.T.copy(),
            "t": self._t.copy(),
            "delta_v": self._delta_v.copy(),
            "thrust": self._thrust.T.copy(),
            "reward_fuel": reward_fuel,
            "reward_terminal": reward_terminal,
        }
        if self._models is not None:  # PERTURBED_INFO_KEYS
            models = self._models
            info["commanded_thrust"] = np.array([model.commanded for model in models])
            info["thrust_limit"] = np.array([model.thrust_limit for model in models])
            info["mass_ratio"] = np.array([model.mass_ratio for model in models])
            info["navigation_state"] = (self._x if self._navigation_x is None else self._navigation_x).T.copy()
            info["missed_thrust"] = np.array([model.missed for model in models])
        return info
