"""The one evaluation harness: drive any SB3-style predictor through the environment.

Every evaluation flies through :func:`run_episode`: it steps the same
:class:`~orbit_env.OrbitTransferEnv` (or a perturbed subclass) for every method and records what
the reports and figures need. (Training has its own loop: SB3's rollouts in ``agents.train``.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orbit_env import OrbitTransferEnv, Scenario
from orbit_env.env import clip_start_observations, encode_observation
from orbit_env.errors import OrbitEnvInputError


@dataclass
class EpisodeResult:
    """One episode of one method.

    Attributes:
        method: the method's name.
        scenario: the scenario flown (after any protocol changes).
        delta_v_km_s: total delta-V = integral of |u| dt over the whole episode, km/s.
        delta_v_t_f_km_s: delta-V spent up to t_f, km/s (equal to the above without overrun).
        terminal_error: the final ``info["terminal_error"]`` (km, km/s, rad, rad/s).
        success: the scenario's success criterion at the episode's end.
        end_reason: why the episode ended ("final_time", "crash", ...).
        times: control-step end times, s, starting with 0; shape (n + 1,).
        states: polar states at ``times``; shape (n + 1, 4).
        thrusts: thrust [u_r, u_theta] applied over each step, km/s^2; shape (n, 2).
        extras: method-specific histories (e.g. sliding variables), each shape (n, ...).
    """

    method: str
    scenario: Scenario
    delta_v_km_s: float
    delta_v_t_f_km_s: float
    terminal_error: dict
    success: bool
    end_reason: str
    times: np.ndarray
    states: np.ndarray
    thrusts: np.ndarray
    extras: dict = field(default_factory=dict)


def run_episode(policy, scenario: Scenario, *, method: str | None = None, seed: int = 0,
                env: OrbitTransferEnv | None = None, plan_from_nominal: bool = False,
                options: dict | None = None) -> EpisodeResult:
    """Fly one episode of ``scenario`` with ``policy`` (anything with SB3's ``predict``).

    ``env`` flies it on another environment of the same scenario (e.g. a
    ``orbit_env.perturbations.PerturbedOrbitTransferEnv``); by default a plain
    ``OrbitTransferEnv(scenario)``. The harness closes it at the end either way.

    With ``plan_from_nominal`` the policy first sees the start's true state, noise-free, with
    ``episode_start=True`` (the maneuver planned on the ground from the nominal state, so that a
    planning controller does not plan from a noisy fix), its action discarded; then it flies
    closed loop on what the environment observes from its first action on. Without navigation
    noise this changes nothing.

    ``options`` go to the environment's ``reset`` (e.g. ``{"initial_state": [r, theta, r_dot,
    theta_dot]}``: the same problem from another start, its reference solved anew).
    """
    if not callable(getattr(policy, "predict", None)):
        raise OrbitEnvInputError(f"policy must have SB3's predict(observation, state, episode_start, "
                                 f"deterministic) method; got {type(policy).__name__}")
    if env is None:
        env = OrbitTransferEnv(scenario)
    elif not isinstance(env, OrbitTransferEnv):
        raise OrbitEnvInputError(f"env must be an OrbitTransferEnv (or a subclass), got {type(env).__name__}")
    obs, info = env.reset(seed=seed, options=options)
    times, states, thrusts = [info["t"]], [info["state"]], []
    delta_v_t_f = None
    episode_start = True
    if plan_from_nominal:
        clean = clip_start_observations(
            encode_observation(info["state"], env.scenario.target_state, info["t"], env.scenario.t_f,
                               env.observation_scale), env.observation_space)
        policy.predict(clean, episode_start=np.array([True]), deterministic=True)
        episode_start = False
    terminated = truncated = False
    while not (terminated or truncated):
        action, _ = policy.predict(obs, episode_start=np.array([episode_start]), deterministic=True)
        episode_start = False
        obs, _, terminated, truncated, info = env.step(action)
        times.append(info["t"])
        states.append(info["state"])
        thrusts.append(info["thrust"])
        if delta_v_t_f is None and info["t"] >= scenario.t_f:
            delta_v_t_f = info["delta_v"]
    env.close()
    name = method or getattr(policy, "name", type(policy).__name__)
    extras = policy.episode_extras() if hasattr(policy, "episode_extras") else {}
    return EpisodeResult(
        method=name,
        scenario=scenario,
        delta_v_km_s=info["delta_v"],
        delta_v_t_f_km_s=info["delta_v"] if delta_v_t_f is None else delta_v_t_f,
        terminal_error=info["terminal_error"],
        success=bool(info["success"]),
        end_reason=info["end_reason"],
        times=np.array(times),
        states=np.array(states),
        thrusts=np.array(thrusts),
        extras=extras,
    )
