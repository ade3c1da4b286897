"""stable-baselines3's VecEnv face of the batched environment.

:class:`OrbitVecEnv` steps :class:`orbit_env.vector.BatchedOrbitTransferEnv` (N copies as arrays)
and speaks SB3's VecEnv protocol: ``reset() -> obs``, ``step_async`` / ``step_wait`` returning
``(obs, rewards, dones, infos)`` with a list of info dicts, automatic reset with the episode's
last observation in ``infos[i]["terminal_observation"]``, SB3 Monitor's episode statistics in
``infos[i]["episode"]`` at each episode's end, ``seed`` and ``set_options`` applied at the next
reset, ``render_mode="rgb_array"`` frames from ``get_images``. On the same seeds and actions it
returns what a ``DummyVecEnv`` of N Monitor-wrapped ``OrbitTransferEnv`` returns, without the
per-copy Python loop.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from orbit_env.errors import ResetNeeded
from orbit_env.vector import PERTURBED_INFO_KEYS, BatchedOrbitTransferEnv

#: What ``render_mode`` may be: frames come from ``get_images`` (SB3 tiles them for "human").
RENDER_MODES = (None, "rgb_array")
#: Per-step entries of the batched info copied into each copy's dict when ``full_info`` is set
#: (with perturbations on, also orbit_env.vector.PERTURBED_INFO_KEYS).
STEP_INFO_KEYS = ("state", "t", "delta_v", "thrust", "reward_fuel", "reward_terminal")


class OrbitVecEnv(VecEnv):
    """N copies of the orbit-transfer environment as one SB3 VecEnv.

    Args:
        scenario: scenario id, Scenario or ScenarioFamily (as for the single environment).
        num_envs: number of copies.
        control_step: overrides the scenario's control step, s.
        terminal_weight: weight of the terminal reward term.
        backend: the batched environment's backend ("auto", "numpy" or "numba").
        perturbations: model error for every copy (a preset name or a PerturbationConfig; None:
            the nominal model), as for :class:`orbit_env.vector.BatchedOrbitTransferEnv`.
        full_info: give every copy's info dict the step entries (``state``, ``t``, ``delta_v``,
            ``thrust``, ``reward_fuel``, ``reward_terminal``), as the single environment does.
            Off by default: building N dicts of arrays per step costs more than the step itself
            at large N, and SB3's algorithms read only the entries of finished episodes. Finished
            copies always get the full set, plus ``terminal_observation``, ``end_reason``,
            ``terminal_error``, ``success`` and ``is_success`` (SB3's success-rate key).
        env: an existing BatchedOrbitTransferEnv to wrap instead of building one.
        render_mode: None, or "rgb_array": ``get_images()`` (and so SB3's ``render()`` and
            ``VecVideoRecorder``) draws each copy's path so far, as the single environment does.

    At the end of each episode ``infos[i]["episode"]`` holds what SB3's Monitor records:
    ``{"r": return, "l": length, "t": seconds since this VecEnv was made}`` (so PPO's
    ``rollout/ep_rew_mean`` is logged without a VecMonitor; a VecMonitor around it overwrites
    the entry with the same numbers).

    Attributes of the batched environment are shared by all copies: ``get_attr(name)`` returns
    that value once per copy, except ``"scenario"``, which is each copy's current Scenario.
    ``set_attr`` and ``env_method`` act on the batched environment (``set_attr`` only for all
    copies at once).
    """

    def __init__(
        self,
        scenario="paper-leo",
        num_envs: int = 8,
        *,
        control_step: float | None = None,
        terminal_weight: float = 0.1,
        backend: str = "auto",
        perturbations=None,
        full_info: bool = False,
        env: BatchedOrbitTransferEnv | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r} (for a window, "
                             "use OrbitTransferEnv(render_mode='human'))")
        if env is None:
            env = BatchedOrbitTransferEnv(scenario, num_envs, control_step=control_step,
                                          terminal_weight=terminal_weight, backend=backend,
                                          perturbations=perturbations, render_mode=render_mode)
        elif env.render_mode != render_mode:
            raise ValueError(f"render_mode {render_mode!r} differs from the wrapped env's {env.render_mode!r}: "
                             "build the BatchedOrbitTransferEnv with the same render_mode")
        self.env = env
        self.full_info = bool(full_info)
        self._actions: np.ndarray | None = None
        self._render_mode = render_mode
        n = env.num_envs
        self._episode_returns = np.zeros(n)
        self._episode_lengths = np.zeros(n, dtype=np.int64)
        self._t_start = time.time()
        #: The last step's rewards in float64 (``step_wait`` returns them as float32, as SB3 does).
        self.last_rewards = np.zeros(n)
        super().__init__(n, env.single_observation_space, env.single_action_space)

    # -- the VecEnv protocol -------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(seed is not None for seed in self._seeds) else None
        options = self._reset_options_for_batch()
        observations, info = self.env.reset(seed=seeds, options=options)
        self.reset_infos = self._copy_infos(info, np.arange(self.num_envs)) if self.full_info else [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        observations, rewards, terminated, truncated, info = self.env.step(actions)
        dones = terminated | truncated
        n = self.num_envs
        infos = self._copy_infos(info, np.arange(n)) if self.full_info else [{} for _ in range(n)]
        self._episode_returns += rewards
        self._episode_lengths += 1
        if dones.any():
            index = np.flatnonzero(dones)
            done = index.tolist()
            if not self.full_info:
                for i, entries in zip(done, self._copy_infos(info, index)):
                    infos[i] = entries
            # Each column gathered once for all finished copies, then read as Python values.
            final_obs = info["final_obs"][index]
            errors = {key: values[index].tolist() for key, values in info["terminal_error"].items()}
            truncated_only = (truncated[index] & ~terminated[index]).tolist()
            reasons = info["end_reason"][index].tolist()
            successes = info["success"][index].tolist()
            returns = self._episode_returns[index].tolist()
            lengths = self._episode_lengths[index].tolist()
            elapsed = round(time.time() - self._t_start, 6)
            for k, i in enumerate(done):
                entry = infos[i]
                entry["terminal_observation"] = final_obs[k]
                entry["TimeLimit.truncated"] = bool(truncated_only[k])
                entry["end_reason"] = str(reasons[k])
                entry["terminal_error"] = {key: float(values[k]) for key, values in errors.items()}
                entry["success"] = entry["is_success"] = bool(successes[k])
                # As SB3's Monitor: the episode's return, length and the time since creation.
                entry["episode"] = {"r": round(returns[k], 6), "l": int(lengths[k]), "t": elapsed}
            self._episode_returns[index] = 0.0
            self._episode_lengths[index] = 0
        # The float64 rewards, before SB3's float32: wrappers that add to them do so at full precision.
        self.last_rewards = rewards
        return observations, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        targets = self._get_indices(indices)
        if attr_name == "render_mode":
            return [self._render_mode for _ in targets]
        if attr_name == "scenario":
            return [self.env.scenarios[i] for i in targets]
        value = getattr(self.env, attr_name)
        return [value for _ in targets]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError("the copies share their attributes: set_attr applies to all of them at once")
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # The copies are bare environments: no Gymnasium wrapper (Monitor included) around them.
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Each copy's frame (its path so far, as ``OrbitTransferEnv.render``: the batched env's
        ``render()``), or None when not rendering."""
        if self._render_mode is None:
            return [None for _ in range(self.num_envs)]
        try:
            return list(self.env.render())
        except ResetNeeded:
            raise RuntimeError("call reset() before get_images()") from None

    def _get_indices(self, indices: VecEnvIndices) -> list[int]:
        return list(super()._get_indices(indices))

    def _reset_options_for_batch(self) -> dict[str, Any] | None:
        """SB3 keeps one options dict per copy; the batched reset takes one for all."""
        given = [options for options in self._options if options]
        if not given:
            return None
        if len(given) != self.num_envs or any(options != given[0] for options in given):
            if set().union(*given) - {"initial_state"}:
                raise ValueError("per-copy reset options other than 'initial_state' are not supported")
            if len(given) != self.num_envs:
                raise ValueError("'initial_state' must be given for every copy or none")
            return {"initial_state": np.array([options["initial_state"] for options in self._options], dtype=float)}
        return dict(given[0])

    @staticmethod
    def _copy_infos(info: dict[str, Any], indices) -> list[dict[str, Any]]:
        """The step entries of the batched info, one dict per copy in ``indices`` (rows: copies of
        the batched arrays; scalars: Python numbers)."""
        index = np.asarray(indices, dtype=np.int64)
        columns = []
        for key in (*STEP_INFO_KEYS, *PERTURBED_INFO_KEYS):
            if key in info:
                values = np.asarray(info[key])[index]  # a fresh array: its rows belong to no one else
                columns.append((key, list(values) if values.ndim > 1 else values.tolist()))
        return [{key: column[k] for key, column in columns} for k in range(len(index))]
