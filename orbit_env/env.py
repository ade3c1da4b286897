"""The Gymnasium environment for thrust-bounded planar orbital maneuvers, and its observation codec."""

from __future__ import annotations

import bisect
import importlib.util
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from orbit_env import errors
from orbit_env.array_forms import rebind_globals
from orbit_env.constants import R_EARTH
from orbit_env.dynamics import limit_thrust, rk4_zoh, substeps_for, thrust_magnitude
from orbit_env.errors import OrbitEnvInputError, ResetNeeded
from orbit_env.units import CanonicalUnits
from orbit_env.scenarios import (
    SCENARIOS,
    Scenario,
    ScenarioFamily,
    ScenarioLike,
    _polar_state,
    get_scenario,
    terminal_penalty,
)

#: Names of the observation entries, in order (see OrbitTransferEnv's docstring for the units).
OBSERVATION_NAMES = (
    "r", "theta", "r_dot", "theta_dot",
    "r_error", "theta_error", "r_dot_error", "theta_dot_error",
    "cos_theta_error", "sin_theta_error",
    "time", "time_to_go",
)
OBS_SIZE = len(OBSERVATION_NAMES)


@dataclass(frozen=True)
class ObservationScale(CanonicalUnits):
    """Units of the normalized observation.

    The canonical units (:class:`orbit_env.units.CanonicalUnits`) of the larger of the
    scenario's radii, plus the time horizon.

    Attributes:
        length: km; radii are divided by it.
        time: s; sqrt(length^3 / mu), the inverse mean motion at ``length``.
        horizon: s; times are divided by it (the longest episode of the scenario or family).
        speed: km/s (a property); radial velocities are divided by it (the circular speed at ``length``).
        time_resolution: s (a property); how coarsely a time decoded from a float32 observation
            is known, the margin by which it finds its control step.
    """

    horizon: float

    @property
    def time_resolution(self) -> float:
        """How coarsely a time read from a float32 observation is known, s: a few float32
        epsilons (1e-6) of the horizon. A time-indexed plan looks its step up with this margin;
        without it a boundary time rounded down lands one step early."""
        return 1e-6 * self.horizon

    @classmethod
    def for_scenario(cls, scenario: ScenarioLike | str) -> "ObservationScale":
        """The scale an environment built on ``scenario`` (or a family, or an id) uses."""
        scenario = _base_scenario(scenario)
        units = CanonicalUnits.for_length(scenario.length_scale, scenario.mu)
        horizon = scenario.t_end if isinstance(scenario, Scenario) else scenario.max_t_end
        return cls(length=units.length, time=units.time, horizon=horizon)


@dataclass(frozen=True)
class DecodedObservation:
    """The physical content of observation(s): arrays with the observation's leading shape.

    Attributes:
        state: polar state [r, theta, r_dot, theta_dot], km, rad, km/s, rad/s; shape (..., 4).
        target: target polar state, same units; shape (..., 4).
        error: state minus target, from the observation's error entries, which are small
            numbers and so keep more absolute precision in float32 than ``state`` (at GEO radius
            float32 r/L resolves only ~2.5 m; the error entries resolve millimetres near the
            target). A reader that knows the target exactly should use :meth:`state_from_target`.
        t: time since the start of the episode, s.
        t_f: the scenario's transfer time, s.
    """

    state: np.ndarray
    target: np.ndarray
    error: np.ndarray
    t: np.ndarray
    t_f: np.ndarray

    def state_from_target(self, exact_target) -> np.ndarray:
        """The state as ``exact_target + error``, shape (..., 4): the observed state to the error
        entries' precision (millimetres near the target) instead of the state entries' (~2.5 m
        at GEO radius), given the exact target the observation was encoded against."""
        return np.asarray(exact_target, dtype=float) + self.error


def _observation_entries(state, target, t, t_f, length, speed, time, horizon) -> tuple:
    """The 12 observation entries in float64, before the float32 cast; the scale's ``length``
    (km), ``speed`` (km/s), ``time`` and ``horizon`` (s) as plain floats.

    One formula for every path: plain floats with ``math`` (the single environment, and the
    batched environment's compiled kernel) or arrays of shape (n,) through
    :data:`_observation_entries_on_arrays` (``math`` bound to NumPy), so they agree bit for bit.
    """
    r, theta, r_dot, theta_dot = state
    rt, thetat, r_dott, theta_dott = target
    d_theta = theta - thetat
    return (
        r / length, theta, r_dot / speed, theta_dot * time,
        (r - rt) / length, d_theta, (r_dot - r_dott) / speed, (theta_dot - theta_dott) * time,
        math.cos(d_theta), math.sin(d_theta),
        t / horizon, (t_f - t) / horizon,
    )


_observation_entries_on_arrays = rebind_globals(_observation_entries, math=np)


#: Why an episode ends, by code (:func:`end_code`); "" for one still running.
END_REASONS = ("", "final_time", "crash", "escape", "out_of_bounds")


def end_code(r, theta, r_dot, theta_dot, past_final_step, escape_radius, speed_sq, theta_low, theta_high) -> int:
    """Why the episode of state [r, theta, r_dot, theta_dot] (km, rad, km/s, rad/s) ends, as an
    index into :data:`END_REASONS` (0: it goes on); the first that applies of a crash (also a NaN
    radius), an escape beyond ``escape_radius`` (km), leaving the observation box (speed^2 above
    ``speed_sq`` km^2/s^2, theta outside [theta_low, theta_high] rad), the last control step.
    Plain floats: the single environment's test, compiled into the batched kernel."""
    if not r > R_EARTH:  # also catches a NaN radius
        return 2
    if r > escape_radius:
        return 3
    # Written so that a NaN speed counts as outside (the batched kernel relies on every
    # non-finite state ending its episode).
    if not r_dot * r_dot + (r * theta_dot) ** 2 <= speed_sq or not theta_low <= theta <= theta_high:
        return 4
    if past_final_step:
        return 1
    return 0


def encode_observation(state, target, t: float, t_f: float, scale: ObservationScale) -> np.ndarray:
    """Normalized float32 observation of a polar state and target (km, rad, km/s, rad/s) at t (s);
    an :class:`OrbitEnvInputError` when an entry is not finite (a NaN or infinite input)."""
    observation = np.array(_observation_entries(state, target, t, t_f, scale.length, scale.speed, scale.time,
                                                scale.horizon), dtype=np.float32)
    if not np.isfinite(observation).all():
        raise OrbitEnvInputError(f"encode_observation: the state, target and times must be finite numbers; got "
                                 f"state {errors.describe(state)}, target {errors.describe(target)}, t {t!r}, t_f {t_f!r}")
    return observation


def encode_observations(states, targets, t, t_f, scale: ObservationScale, out: np.ndarray | None = None) -> np.ndarray:
    """Batched :func:`encode_observation`: float32 observations of shape (n, 12).

    Args:
        states: polar states [r, theta, r_dot, theta_dot], km, rad, km/s, rad/s, as 4 rows of
            shape (n,) (an array of shape (4, n) or a sequence of 4 arrays).
        targets: target polar states, same layout and units.
        t: times since the start of each episode, s, shape (n,).
        t_f: transfer times, s, shape (n,) or a scalar.
        scale: the observation scale.
        out: optional float32 array of shape (n, 12) to write into.

    Each row equals ``encode_observation`` of that copy exactly (same operations in float64).
    """
    entries = _observation_entries_on_arrays(states, targets, t, t_f, scale.length, scale.speed, scale.time,
                                             scale.horizon)
    # Rows of a (12, n) float64 block, then one cast of its transpose: faster than writing the
    # float32 columns one by one.
    block = np.empty((OBS_SIZE, np.shape(t)[0]))
    for row, entry in enumerate(entries):
        block[row] = entry
    if out is None:
        return block.T.astype(np.float32)
    out[...] = block.T
    return out


def decode_observation(observation, scale: ObservationScale) -> DecodedObservation:
    """The physical state, target and times in observation(s) of shape (..., 12).

    This is the one way a classical controller reads the environment; the inverse of
    :func:`encode_observation` up to float32 rounding.
    """
    obs = errors.real_array(observation, "observation")
    if obs.shape[-1:] != (OBS_SIZE,):
        raise OrbitEnvInputError(f"an observation has {OBS_SIZE} entries, got shape {obs.shape}")
    if not np.isfinite(obs).all():
        raise OrbitEnvInputError(f"an observation's entries must be finite; got {errors.describe(observation)}")
    if not isinstance(scale, ObservationScale):
        raise OrbitEnvInputError(f"scale must be an ObservationScale; got {errors.describe(scale)}")
    state, error, t, t_f = _decoded_entries(np.moveaxis(obs, -1, 0), scale.length, scale.speed, scale.time, scale.horizon)
    state, error = np.stack(state, axis=-1), np.stack(error, axis=-1)
    return DecodedObservation(state=state, target=state - error, error=error, t=t, t_f=t_f)


def _decoded_entries(o, length: float, speed: float, time: float, horizon: float) -> tuple:
    """``(state, error, t, t_f)`` of one observation's entries ``o[0..11]`` (km, rad, km/s,
    rad/s, s; state and error as 4-tuples), in float64.

    Arithmetic only: ``o`` is a row (plain floats, or a compiled kernel's row) or the entries of
    many observations as arrays, ``np.moveaxis(obs, -1, 0)``; one formula for both, the inverse
    of :func:`_observation_entries`.
    """
    state = (o[0] * length, o[1] * 1.0, o[2] * speed, o[3] / time)
    error = (o[4] * length, o[5] * 1.0, o[6] * speed, o[7] / time)
    t = o[10] * horizon
    return state, error, t, t + o[11] * horizon


_HAS_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None


class OrbitTransferEnv(gym.Env):
    """Planar thrust-bounded orbital transfer after Lee & Cochran (1997).

    ## Description
    A spacecraft, a point mass in the inverse-square field of a point Earth, moves in a plane under
    the paper's equations of motion (1)-(2) in polar coordinates ``[r, theta, r_dot, theta_dot]``.
    Each step the agent commands a thrust acceleration in the local polar frame, held constant for
    one control step (zero-order hold) while RK4 integrates the motion. The task is a
    :class:`~orbit_env.scenarios.Scenario`: reach the target state at ``t_f`` (only the enforced
    components count) while spending as little delta-V = integral of |u| dt as possible. Units in
    the physics: km, s, rad, km/s, rad/s, km/s^2.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``; the thrust is ``u = thrust_limit * action`` and then scaled
    down to magnitude ``thrust_limit`` if longer: the paper bounds |u|, not each component.

    | Num | Action | Min | Max | Unit of the physical value |
    |-----|--------|-----|-----|----------------------------|
    | 0   | radial thrust u_r / thrust_limit | -1 | 1 | km/s^2 |
    | 1   | circumferential thrust u_theta / thrust_limit | -1 | 1 | km/s^2 |

    Actions with NaN or infinite entries, of a shape other than (2,), or not real numbers (strings,
    complex, dicts) raise :class:`~orbit_env.errors.OrbitEnvInputError` (a ``ValueError``).

    ## Observation Space
    ``Box(low, high, (12,), float32)`` with finite bounds derived from the scenario. With
    L = ``observation_scale.length`` (km), T = ``observation_scale.time`` (s), V = L/T (km/s) and
    H = ``observation_scale.horizon`` (s); ``*_error`` is state minus target:

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 0   | r / L | - |
    | 1   | theta (unwrapped) | rad |
    | 2   | r_dot / V | - |
    | 3   | theta_dot * T | - |
    | 4   | (r - r_f) / L | - |
    | 5   | theta - theta_f | rad |
    | 6   | (r_dot - r_dot_f) / V | - |
    | 7   | (theta_dot - theta_dot_f) * T | - |
    | 8   | cos(theta - theta_f) | - |
    | 9   | sin(theta - theta_f) | - |
    | 10  | t / H | - |
    | 11  | (t_f - t) / H, the time to go | - |

    :func:`decode_observation` turns an observation back into the physical state, target and
    times; it is how the reference controllers read the environment.

    ## Rewards
    Each step: ``reward_fuel = -|u| dt / dv_ref``, the delta-V spent as a fraction of ``dv_ref``,
    the impulsive delta-V of the scenario's reference (so an episode's fuel terms add up to minus
    the delta-V in units of the impulsive solution). On the last step also
    ``reward_terminal = -terminal_weight * (position_error / position_tolerance +
    velocity_error / velocity_tolerance)``. Both terms are in ``info``.

    ## Starting State
    The scenario's ``initial_state`` (a family draws a new scenario each reset from the seeded
    ``np_random``); ``reset(options={"initial_state": [r, theta, r_dot, theta_dot]})`` starts from
    another state, with the reference trajectory solved anew (an invalid state raises
    :class:`~orbit_env.errors.OrbitEnvInputError`). ``options={"initial_time": t0}`` (s, 0 <= t0 <
    t_f) enters the same problem part-way instead: the episode starts at t0 on the scenario's
    time grid (the first step ends at the next grid time), from ``initial_state`` if given, else
    from the reference trajectory's state x_d(t0); the scenario, its reference, target and ``dv_ref``
    stay those of the full problem, so the steps from t0 on are the full episode's steps from the
    same state (a start curriculum, e.g. along the minimum-fuel trajectory). The observation space
    is built once, from the scenario given to the constructor: a start state beyond its bounds
    (past the escape radius, faster than the speed bound, outside the angle bounds) is accepted,
    its observation clipped into the space, and the first step ends the episode ("escape" or
    "out_of_bounds").

    ## Episode End
    Termination: at the scenario's end time ``t_f + overrun`` (the observation holds the time to
    go, so this is part of the task, not a truncation); on a crash (r <= R_EARTH); on escape
    (r > escape_radius, the smaller of the episode's and the one the observation bounds were built
    for); or, as a guard, when the state leaves the observation bounds.
    ``info["end_reason"]`` says which ("final_time", "crash", "escape", "out_of_bounds"), and the
    last ``info`` holds ``terminal_error`` (dict, km and km/s) and ``success``. There is no
    truncation. ``step`` after the end (or before the first ``reset``) raises
    :class:`~orbit_env.errors.ResetNeeded` (a ``RuntimeError`` and Gymnasium's ``ResetNeeded``).
    Should the integration ever diverge (a non-finite state or reward, possible only where
    ``max_integration_step`` is far too long for the trajectory), ``step`` raises
    :class:`~orbit_env.errors.OrbitEnvInputError` rather than return NaN.

    ## Info
    Every step: ``state`` (physical polar state, float64), ``t`` (s), ``delta_v`` (km/s spent so
    far), ``thrust`` (the applied [u_r, u_theta], km/s^2), ``reward_fuel``, ``reward_terminal``.

    ## Arguments
    ``gym.make("orbit_env/OrbitTransfer-v0", scenario="paper-leo", control_step=None,
    terminal_weight=0.1, render_mode=None)``: ``scenario`` is a registered id, a Scenario or a
    ScenarioFamily; ``control_step`` (s) overrides the scenario's; ``render_mode`` is
    ``"rgb_array"`` or ``"human"``. Invalid arguments raise
    :class:`~orbit_env.errors.OrbitEnvInputError`, naming the argument, the value and what is
    allowed (the ranges are in :mod:`orbit_env.errors`).

    ## Version History
    * v0: initial version.
    """

    # "human" (a matplotlib window) only where matplotlib is installed (the plots extra): a core-only
    # install offers what it can draw, so Gymnasium's check_env, which opens every listed mode, passes.
    metadata = {"render_modes": (["human"] if _HAS_MATPLOTLIB else []) + ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: ScenarioLike | str = "paper-leo",
        *,
        control_step: float | None = None,
        terminal_weight: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        base = _base_scenario(scenario)
        if control_step is not None:
            step = errors.real_number(control_step, "control_step", "s", low=0.0, low_inclusive=False)
            base = _with_control_step(base, step)
        terminal_weight = errors.real_number(terminal_weight, "terminal_weight", low=0.0, high=errors.MAX_TERMINAL_WEIGHT)
        if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in self.metadata["render_modes"]):
            raise OrbitEnvInputError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.base_scenario = base
        self.terminal_weight = float(terminal_weight)
        self.render_mode = render_mode
        self.observation_scale = ObservationScale.for_scenario(base)
        self._bounds = _StateBounds.for_scenario(base, self.observation_scale)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(self._bounds.obs_low, self._bounds.obs_high, dtype=np.float32)
        self.scenario: Scenario | None = None
        self._renderer = None
        # step() raises ResetNeeded while this is set: before the first reset, after the end.
        self._ended = True

    # -- episode ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # A failed reset (a bad seed or option included) leaves no episode to step on.
        self._ended = True
        seed = errors.seed(seed)
        options = errors.options_mapping(options, ("initial_state", "initial_time"))
        initial_state = None
        if "initial_state" in options:
            initial_state = _polar_state("options['initial_state']", options["initial_state"])
        super().reset(seed=seed)
        if isinstance(self.base_scenario, ScenarioFamily):
            scenario = self.base_scenario.sample(self.np_random)
        else:
            scenario = self.base_scenario
        initial_time = 0.0
        if "initial_time" in options:
            # A start part-way: the same problem (reference, target, t_f), entered at initial_time.
            initial_time = errors.real_number(options["initial_time"], "options['initial_time']", "s", low=0.0,
                                              high=scenario.t_f, high_inclusive=False)
        elif initial_state is not None:
            scenario = scenario.with_initial_state(initial_state)
        self.scenario = scenario
        self._escape_radius = min(scenario.escape_radius, self._bounds.escape_radius)
        self.reference = scenario.reference_trajectory
        self._target = scenario.target_state
        self._mu = scenario.mu
        self._thrust_limit = scenario.thrust_limit
        self._max_step = scenario.max_integration_step
        self._dv_ref = fuel_reference(scenario)
        self._times = scenario.step_end_times()
        # The first step ends at the first grid time after the start (a start between two grid
        # times flies a shorter first step, as the last step before t_f may be).
        self._step_index = bisect.bisect_right(self._times, initial_time)
        if "initial_time" not in options:
            initial_state = scenario.initial_state
        elif initial_state is None:  # on the reference trajectory x_d(t)
            initial_state = tuple(float(v) for v in self.reference.state(initial_time))
        self._x = initial_state
        self._t = initial_time
        self._delta_v = 0.0
        self._last_thrust = (0.0, 0.0)
        self._path = [initial_state]
        observation = clip_start_observations(self._observation(), self.observation_space)
        self._ended = False
        if self.render_mode == "human":
            self.render()
        return observation, self._info(0.0, 0.0)

    def step(self, action):
        a_r, a_theta = self._command(action)
        u_r, u_theta = a_r * self._thrust_limit, a_theta * self._thrust_limit
        duration = self._times[self._step_index] - self._t
        start = self._x
        x = rk4_zoh(*start, u_r, u_theta, duration, substeps_for(duration, self._max_step), self._mu)
        return self._conclude_step(start, u_r, u_theta, duration, x)

    # -- the two halves of a step that every variant of the environment shares ---------------------
    def _command(self, action) -> tuple[float, float]:
        """The validated normalized command of ``action``, its magnitude bounded by 1."""
        if self._ended:
            raise ResetNeeded("call reset() before step()" if self.scenario is None
                              else "the episode has ended; call reset() before step()")
        # Fast path for the usual float array of shape (2,); anything else is validated first.
        if type(action) is not np.ndarray or action.dtype.kind != "f" or action.shape != (2,):
            action = _as_action(action)
        a_r, a_theta = float(action[0]), float(action[1])
        if not (math.isfinite(a_r) and math.isfinite(a_theta)):
            raise OrbitEnvInputError(f"action must be finite, got {action!r}")
        # Bound the normalized command first: a huge finite action cannot overflow that way.
        return limit_thrust(a_r, a_theta, 1.0)

    def _conclude_step(self, start, u_r: float, u_theta: float, duration: float, x):
        """Book a step that flew from ``start`` to ``x`` under thrust (u_r, u_theta) km/s^2 for
        ``duration`` s: time, delta-V, end and rewards, observation and info (Gymnasium's 5-tuple)."""
        self._x = x
        if not math.isfinite(x[0] + x[1] + x[2] + x[3]):  # one check catches NaN and inf anywhere
            self._ended = True
            raise OrbitEnvInputError(_divergence_message(self.scenario, start, (u_r, u_theta), duration, x))
        self._t = self._times[self._step_index]
        self._step_index += 1
        spent = thrust_magnitude(u_r, u_theta) * duration
        self._delta_v += spent
        self._last_thrust = (u_r, u_theta)
        if self.render_mode is not None:
            self._path.append(self._x)

        try:  # float ** 2 raises OverflowError (instead of giving inf) for a state gone huge
            reason = self._end_reason()
            terminated = reason is not None
            reward_fuel = fuel_reward(spent, self._dv_ref)
            reward_terminal = 0.0
            info_extra = None
            if terminated:
                self._ended = True
                error = self.scenario.terminal_error(self._x)
                reward_terminal = terminal_reward(self.scenario, error, self.terminal_weight)
                if not math.isfinite(reward_terminal):
                    raise OverflowError
                info_extra = {"end_reason": reason, "terminal_error": error.as_dict(), "success": error.success}
        except OverflowError:
            self._ended = True
            raise OrbitEnvInputError(_divergence_message(self.scenario, start, (u_r, u_theta), duration, x)) from None
        observation = self._step_observation(terminated and reason != "final_time")
        info = self._info(reward_fuel, reward_terminal)
        if info_extra:
            info.update(info_extra)
        if self.render_mode == "human":
            self.render()
        return observation, reward_fuel + reward_terminal, terminated, False, info

    def _step_observation(self, ended_early: bool) -> np.ndarray:
        """The observation after a step; an early end (crash, escape, bounds) is clipped into the space."""
        observation = self._observation()
        if ended_early:
            observation = np.clip(observation, self.observation_space.low, self.observation_space.high)
        return observation

    def _end_reason(self) -> str | None:
        bounds = self._bounds
        code = end_code(*self._x, self._step_index >= len(self._times), self._escape_radius, bounds.speed_sq,
                        bounds.theta_low, bounds.theta_high)
        return END_REASONS[code] or None

    def _observation(self) -> np.ndarray:
        return encode_observation(self._x, self._target, self._t, self.scenario.t_f, self.observation_scale)

    def _info(self, reward_fuel: float, reward_terminal: float) -> dict[str, Any]:
        return {
            "state": np.array(self._x),
            "t": self._t,
            "delta_v": self._delta_v,
            "thrust": np.array(self._last_thrust),
            "reward_fuel": reward_fuel,
            "reward_terminal": reward_terminal,
        }

    # -- rendering -------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.scenario is None:
            raise ResetNeeded("call reset() before render()")
        from orbit_env.rendering import OrbitRenderer

        if self._renderer is None or self._renderer.scenario is not self.scenario:
            self._renderer = OrbitRenderer(self.scenario, self.reference, human=self.render_mode == "human")
        frame = self._renderer.draw(self._path, self._x, self._last_thrust)
        if self.render_mode == "human":
            self._renderer.show(frame, fps=self.metadata["render_fps"])
            return None
        return frame

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def fuel_reference(scenario: Scenario) -> float:
    """dv_ref of the fuel reward, km/s: the impulsive delta-V of the scenario's reference.

    A reference needing (almost) no impulse would make the fuel term blow up: it then falls back
    to the most delta-V the thrust bound allows over t_f.
    """
    dv_ref = scenario.reference_trajectory.impulsive_delta_v
    return dv_ref if dv_ref > 1e-9 else scenario.thrust_limit * scenario.t_f


def fuel_reward(spent, dv_ref):
    """A step's fuel reward: the delta-V it spent (km/s) as a fraction of ``dv_ref``
    (:func:`fuel_reference`), negative. Arithmetic only (floats, arrays, the batched kernel)."""
    return -spent / dv_ref


def terminal_reward(scenario: Scenario, error, terminal_weight: float) -> float:
    """The last step's reward term for ``error``, a :class:`~orbit_env.scenarios.TerminalError`."""
    return _terminal_reward_entry(error.position_km, error.velocity_km_s, scenario.position_tolerance,
                                  scenario.velocity_tolerance, terminal_weight)


def _terminal_reward_entry(position_km, velocity_km_s, position_tolerance, velocity_tolerance, terminal_weight):
    """:func:`terminal_reward` on the numbers themselves (floats or arrays; compiled into the batched step)."""
    return -terminal_weight * terminal_penalty(position_km, velocity_km_s, position_tolerance, velocity_tolerance)


def _base_scenario(scenario: object) -> ScenarioLike:
    """The ``scenario`` argument (a registered id, a Scenario or a ScenarioFamily), checked."""
    if isinstance(scenario, (Scenario, ScenarioFamily)):
        return scenario
    if not isinstance(scenario, str) or scenario not in SCENARIOS:
        raise OrbitEnvInputError(
            f"unknown scenario {scenario!r}; scenario must be a Scenario, a ScenarioFamily or one of "
            f"{sorted(SCENARIOS)}"
        )
    return get_scenario(scenario)


def _with_control_step(base: ScenarioLike, control_step: float) -> ScenarioLike:
    """``base`` with another control step, validated by the Scenario (or family) itself."""
    import dataclasses

    try:
        return base.replace(control_step=control_step) if isinstance(base, Scenario) else dataclasses.replace(
            base, control_step=control_step)
    except OrbitEnvInputError:
        raise
    except (ValueError, TypeError, ArithmeticError) as error:  # a family's own checks
        raise OrbitEnvInputError(f"control_step = {control_step!r} s: {error}") from error


def _as_action(action: object) -> np.ndarray:
    """A non-fast-path action as a float64 array of shape (2,), or OrbitEnvInputError."""
    a = errors.real_array(action, "action")
    if a.shape != (2,):
        raise OrbitEnvInputError(f"action must have shape (2,), got {a.shape}: {errors.describe(action)}")
    return a


def clip_start_observations(observations: np.ndarray, space: spaces.Box) -> np.ndarray:
    """Start observation(s), shape (12,) or (n, 12), clipped into the observation ``space``.

    A reset option may start beyond the bounds the space was built for; the first step then ends
    the episode, as for any early end, whose observation is clipped the same way. Observations
    inside the space come back as they are (the same array).
    """
    with np.errstate(invalid="ignore"):
        if ((observations >= space.low) & (observations <= space.high)).all():
            return observations
    if not np.isfinite(observations).all():  # the validated start states cannot give this
        raise OrbitEnvInputError(f"non-finite start observation {observations.tolist()}")
    return np.clip(observations, space.low, space.high)


def _divergence_message(scenario: Scenario, start, thrust, duration: float, end) -> str:
    return (
        f"the RK4 integration diverged: a control step of {duration!r} s from state {tuple(start)} with thrust "
        f"{tuple(thrust)} km/s^2 ended at {tuple(end)}; max_integration_step = {scenario.max_integration_step!r} s "
        "is too long for this trajectory (shorten it)"
    )


@dataclass(frozen=True)
class _StateBounds:
    """Bounds on the state that hold for any bounded-thrust episode, and the observation box.

    Speed: |dv/dt| <= |u| + |g| <= thrust_limit + mu / R_EARTH^2 while above the surface, so
    |v| <= v0 + (thrust_limit + mu / R_EARTH^2) * horizon; a crash step may end at most one control
    step below the surface. The polar angle moves at most |v| / r per second.
    """

    speed_sq: float
    theta_low: float
    theta_high: float
    obs_low: np.ndarray
    obs_high: np.ndarray
    #: km; the escape radius the observation bounds are built for (episodes end beyond it).
    escape_radius: float

    @classmethod
    def for_scenario(cls, scenario: ScenarioLike, scale: ObservationScale) -> "_StateBounds":
        if isinstance(scenario, Scenario):
            r0, theta0, r_dot0, theta_dot0 = scenario.initial_state
            v0 = math.hypot(r_dot0, r0 * theta_dot0)
            theta_targets = (scenario.target_state[1],)
            thrust_limit = scenario.thrust_limit
            r_escape = scenario.escape_radius
            dt = scenario.control_step
        else:
            theta0 = 0.0
            v0 = math.sqrt(scenario.mu / scenario.radius_range[0])
            theta_targets = tuple(scenario.angle_range)
            thrust_limit = scenario.thrust_limit
            r_escape = scenario.escape_radius
            dt = scenario.control_step
        mu, horizon = scenario.mu, scale.horizon
        v_max = v0 + (thrust_limit + mu / R_EARTH**2) * horizon
        r_min = max(R_EARTH - v_max * dt, 0.1 * R_EARTH)
        theta_span = v_max / r_min * horizon + 2.0 * math.pi
        theta_low, theta_high = theta0 - theta_span, theta0 + theta_span
        d_theta = theta_span + max(abs(theta0 - t) for t in theta_targets) + 2.0 * math.pi
        L, V, T = scale.length, scale.speed, scale.time
        r_hi = (r_escape + v_max * dt) / L
        vr = v_max / V
        rate = v_max / r_min * T
        high = np.array(
            [r_hi, theta_high, vr, rate, r_hi, d_theta, 2 * vr, 2 * rate, 1.0, 1.0, 1.0, 1.0], dtype=np.float32
        )
        low = np.array(
            [0.0, theta_low, -vr, -rate, -r_hi, -d_theta, -2 * vr, -2 * rate, -1.0, -1.0, 0.0, -1.0], dtype=np.float32
        )
        if not (np.isfinite(high).all() and np.isfinite(low).all()):
            raise OrbitEnvInputError(
                f"scenario {scenario.name!r}: its scales give observation bounds beyond float32 "
                f"(high = {high.tolist()}); shorten t_f or lower the thrust bound"
            )
        if isinstance(scenario, Scenario):
            rt, _, r_dott, theta_dott = scenario.target_state
            if not r_dott * r_dott + (rt * theta_dott) ** 2 <= v_max * v_max:
                raise OrbitEnvInputError(
                    f"scenario {scenario.name!r}: target speed {math.hypot(r_dott, rt * theta_dott)!r} km/s exceeds "
                    f"the speed any episode can reach, {v_max!r} km/s (the observation bounds are built on it)"
                )
        return cls(speed_sq=v_max * v_max, theta_low=theta_low, theta_high=theta_high, obs_low=low, obs_high=high,
                   escape_radius=r_escape)
