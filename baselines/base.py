"""The one controller interface: stable-baselines3's predictor shape.

Every reference method is a :class:`ReferenceController`: ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (action, state)``, for one observation of shape (12,)
or a batch (n, 12). SB3's ``evaluate_policy``, this project's harness and the PPO agent are all
scored the same way through it.

A controller reads the physical state only through :func:`orbit_env.decode_observation`, keeps
per-episode memory for each batch slot (reset where ``episode_start`` is true), and returns the
normalized action ``u / thrust_limit`` (the environment's action convention), never longer than 1.
Gains are computed once, at construction; subclasses implement :meth:`_thrust`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from orbit_env import ObservationScale, Scenario, decode_observation, get_scenario
from orbit_env.dynamics import limit_thrust


#: Evaluation protocols: "paper" reproduces the printed numbers with the paper's own reading;
#: "strict" asks every method to meet the scenario's success criterion at t_f.
PROTOCOLS = ("paper", "strict")


class ReferenceController:
    """Base class of the reference methods (SB3 ``PolicyPredictor`` protocol).

    Args:
        scenario: the scenario (or its registered id) the controller is designed for.

    Subclasses set :attr:`name` and implement :meth:`_thrust`; they may override
    :meth:`_start_episode` to build per-episode memory from the first observation.
    """

    name: str = "reference"

    def __init__(self, scenario: Scenario | str) -> None:
        scenario = get_scenario(scenario)
        if not isinstance(scenario, Scenario):
            raise ValueError(f"{type(self).__name__} needs one Scenario, not a family ({scenario.name!r})")
        self.scenario = scenario
        self.observation_scale = ObservationScale.for_scenario(scenario)
        self._memory: list[Any] = []

    @classmethod
    def scenario_for_protocol(cls, scenario: Scenario, protocol: str) -> Scenario:
        """The scenario this method flies under ``protocol`` ("paper" or "strict").

        The strict protocol flies the scenario as it is. The paper protocol changes nothing
        either, except for methods whose printed results need the paper's own reading (the
        sliding-mode controller overrides this).
        """
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
        return scenario

    # -- SB3 predictor shape ---------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Normalized thrust action(s) for observation(s) of shape (12,) or (n, 12).

        ``episode_start`` (bool or array of n bools) marks slots whose episode has just begun;
        their memory is rebuilt. ``state`` is passed through untouched (the memory lives here,
        per batch slot), and ``deterministic`` is accepted for SB3 compatibility: every
        reference method is deterministic.
        """
        single, decoded, states, starts = self._read(observation, episode_start)
        n = len(states)
        if len(self._memory) != n:
            self._memory = [None] * n
            starts = np.ones(n, dtype=bool)
        actions = np.empty((n, 2), dtype=np.float32)
        for i in range(n):
            x, t = states[i], float(decoded.t[i])
            if starts[i] or self._memory[i] is None:
                self._memory[i] = self._start_episode(x, decoded.target[i], t)
            thrust = np.asarray(self._thrust(x, t, self._memory[i]), dtype=np.float64)
            actions[i] = self._normalize(thrust)
        return (actions[0] if single else actions), state

    def _read(self, observation, episode_start):
        """What :meth:`predict` reads from its arguments: whether one observation came (not a
        batch), the decoded observations, the polar states (n, 4) they carry
        (:func:`observed_states`) and which slots start an episode (n,), a writable copy."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        decoded = decode_observation(batch, self.observation_scale)
        states = observed_states(batch, decoded, self.scenario.target_state)
        n = batch.shape[0]
        starts = (np.zeros(n, dtype=bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (n,)).copy())
        return single, decoded, states, starts

    def reset(self) -> None:
        """Forget every episode's memory."""
        self._memory = []

    # -- hooks -----------------------------------------------------------------------------------
    def _start_episode(self, state: np.ndarray, target: np.ndarray, t: float) -> Any:
        """Per-episode memory from the first observation; by default the scenario for it.

        When the episode starts from the scenario's own initial state (to float32 precision), or
        the slot is first seen after t = 0, the scenario itself is used, so its exact reference
        trajectory is tracked; otherwise a copy starting from the observed state, with its own
        reference.
        """
        nominal = np.asarray(self.scenario.initial_state)
        # A slot first seen mid-episode keeps the nominal, time-indexed plan: rebuilding it from
        # that state would restart the clock of the reference.
        if t > 0.5 * self.scenario.control_step or np.allclose(state, nominal, rtol=1e-6, atol=1e-9):
            return self.scenario
        return self.scenario.with_initial_state(state)

    def _thrust(self, state: np.ndarray, t: float, memory: Any) -> np.ndarray:
        """Thrust [u_r, u_theta] (km/s^2) at polar state ``state`` and time ``t`` (s)."""
        raise NotImplementedError

    # -- helpers ---------------------------------------------------------------------------------
    def _normalize(self, thrust: np.ndarray) -> np.ndarray:
        """Thrust (km/s^2) to the action convention, magnitude at most 1."""
        action = thrust / self.scenario.thrust_limit
        if not np.isfinite(action).all():
            raise FloatingPointError(f"{self.name}: non-finite thrust {thrust!r}")
        return np.array(limit_thrust(float(action[0]), float(action[1]), 1.0))


def observed_states(observations: np.ndarray, decoded, target) -> np.ndarray:
    """The polar states (n, 4) that observations (n, 12) carry, to the best of their precision.

    float32 keeps a relative precision, so the smaller of the two encodings of each component is
    the more precise one in absolute terms (float32 r/L is ~2.5 m at GEO; the error entry is
    millimetres near the target). Where the observed target is ``target`` (the scenario's), each
    component is taken from whichever of "state" or "exact target + error" was encoded as the
    smaller number; elsewhere from the state entries. ``decoded``: the observations'
    :func:`orbit_env.decode_observation`.
    """
    target = np.asarray(target, dtype=np.float64)
    same_target = np.all(np.isclose(decoded.target, target, rtol=1e-5, atol=1e-7), axis=-1, keepdims=True)
    error_is_finer = np.abs(observations[:, 4:8]) < np.abs(observations[:, 0:4])
    return np.where(same_target & error_is_finer, decoded.state_from_target(target), decoded.state)


def saturate(thrust: np.ndarray, limit: float) -> np.ndarray:
    """Scale a thrust vector (km/s^2) down to magnitude ``limit`` if it is longer: the
    environment's own bound (:func:`orbit_env.dynamics.limit_thrust`), as an array."""
    return np.array(limit_thrust(float(thrust[0]), float(thrust[1]), limit))


def nearest_step_index(step_starts: np.ndarray, t: float) -> int:
    """Index of the control step whose start time (s) is nearest ``t`` (s).

    Time-indexed plans use it: ``t`` arrives through a float32 observation, a few tenths of a
    millisecond off the grid, so an exact lookup would land on the wrong step now and then.
    """
    later = min(int(np.searchsorted(step_starts, t)), step_starts.size - 1)
    earlier = max(later - 1, 0)
    return earlier if abs(step_starts[earlier] - t) <= abs(step_starts[later] - t) else later
