"""Monte-Carlo robustness runs: fly a method N times under independent draws of a perturbation preset.

``python -m baselines.monte_carlo --scenarios paper-leo paper-geo --methods sliding_mode_strict
fbl_lq fuel_optimal --preset realistic --draws 20`` prints one line per (scenario, method) and
optionally writes JSON. Units: km, km/s, s.

The episode loop below mirrors :func:`baselines.harness.run_episode` (which takes the perturbed
environment as ``env=``) but for one step the harness has no place for yet: the policy first
sees the noise-free start (planning on the ground); giving the harness that option would let
this loop go.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from baselines.evaluate import load_method
from orbit_env import Scenario, errors, get_scenario
from orbit_env.env import clip_start_observations, encode_observation
from orbit_env.perturbations import PRESETS, PerturbationConfig, PerturbedOrbitTransferEnv, perturbation_config

#: The errors one draw may end with (a controller's own ValueError family included); others
#: propagate.
_DRAW_ERRORS = (ValueError, ArithmeticError, RuntimeError)


@dataclass
class MonteCarloResult:
    """Statistics of one method on one scenario over ``draws`` perturbed episodes.

    Attributes:
        method, scenario, preset: what was flown (preset: the name, or "custom").
        draws: episodes flown; errors: those that raised (counted as failures, left out of the
            delta-V and error statistics), with their messages in ``error_messages``.
        success_rate: fraction of all draws meeting the scenario's success criterion.
        delta_v_median_km_s, delta_v_p90_km_s: applied delta-V over the whole episode, km/s.
        position_error_p90_km, velocity_error_p90_km_s: 90th percentiles of the terminal errors.
        wall_time_s: wall-clock time of all draws (controller construction included), s.
        seeds: the env seed of each draw (each reproduces its draw).
    """

    method: str
    scenario: str
    preset: str
    draws: int
    errors: int
    success_rate: float
    delta_v_median_km_s: float | None
    delta_v_p90_km_s: float | None
    position_error_p90_km: float | None
    velocity_error_p90_km_s: float | None
    wall_time_s: float
    seeds: list[int] = field(default_factory=list)
    delta_v_km_s: list[float] = field(default_factory=list)
    position_error_km: list[float] = field(default_factory=list)
    velocity_error_km_s: list[float] = field(default_factory=list)
    error_messages: list[str] = field(default_factory=list)

    def line(self) -> str:
        """One summary line for a terminal."""
        def fmt(value, spec, scale=1.0):
            return "-" if value is None else format(scale * value, spec)
        return (f"{self.scenario:10s} {self.method:20s} {self.preset:9s} n={self.draws:3d} "
                f"success={self.success_rate:6.1%} dV med={fmt(self.delta_v_median_km_s, '.6f')} "
                f"p90={fmt(self.delta_v_p90_km_s, '.6f')} km/s  pos p90={fmt(self.position_error_p90_km, '.4f')} km  "
                f"vel p90={fmt(self.velocity_error_p90_km_s, '.4f', 1e3)} m/s  "
                f"errors={self.errors}  {self.wall_time_s:.1f} s")


def fly_perturbed(policy, env: PerturbedOrbitTransferEnv, seed: int, *, plan_from_nominal: bool = True) -> dict:
    """One episode of ``policy`` (SB3 ``predict``) on ``env``; the final info.

    With ``plan_from_nominal`` the policy first sees the noise-free start observation with
    ``episode_start=True`` (the maneuver is planned on the ground from the nominal state, so a
    planning controller does not re-plan from a noisy fix), then flies closed loop on the
    navigation solution from its first action on.
    """
    obs, info = env.reset(seed=seed)
    if plan_from_nominal:
        scenario = env.scenario
        clean = clip_start_observations(
            encode_observation(info["state"], scenario.target_state, info["t"], scenario.t_f, env.observation_scale),
            env.observation_space)
        policy.predict(clean, episode_start=np.array([True]), deterministic=True)
        episode_start = False
    else:
        episode_start = True
    terminated = truncated = False
    while not (terminated or truncated):
        action, _ = policy.predict(obs, episode_start=np.array([episode_start]), deterministic=True)
        episode_start = False
        obs, _, terminated, truncated, info = env.step(action)
    return info


def monte_carlo(
    method: str,
    scenario: Scenario | str,
    perturbations: PerturbationConfig | str = "realistic",
    *,
    draws: int = 20,
    seed: int = 0,
    plan_from_nominal: bool = True,
    protocol: str = "strict",
) -> MonteCarloResult:
    """Fly ``method`` ``draws`` times on ``scenario`` under independent draws of ``perturbations``.

    Args:
        method: a name of :func:`baselines.evaluate.available_methods`.
        scenario: a Scenario or registered id (one scenario, not a family).
        perturbations: a preset name or a PerturbationConfig.
        draws: number of episodes (>= 1).
        seed: root seed; draw i uses env seed ``SeedSequence(seed).generate_state(draws)[i]``.
        plan_from_nominal: see :func:`fly_perturbed`.
        protocol: the evaluation protocol the method's scenario is chosen under.
    """
    preset = perturbations if isinstance(perturbations, str) else "custom"
    config = perturbation_config(perturbations)
    scenario = get_scenario(scenario)
    draws = errors.integer(draws, "draws", low=1)
    started = time.perf_counter()
    factory = load_method(method)
    flown = factory.scenario_for_protocol(scenario, protocol) if hasattr(factory, "scenario_for_protocol") else scenario
    policy = factory(flown)
    env = PerturbedOrbitTransferEnv(flown, perturbations=config)
    seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(draws, dtype=np.uint32)]
    successes, delta_v, position, velocity, messages = 0, [], [], [], []
    for draw_seed in seeds:
        try:
            info = fly_perturbed(policy, env, draw_seed, plan_from_nominal=plan_from_nominal)
        except _DRAW_ERRORS as error:
            messages.append(f"seed {draw_seed}: {type(error).__name__}: {error}")
            continue
        successes += bool(info["success"])
        delta_v.append(float(info["delta_v"]))
        position.append(float(info["terminal_error"]["position_km"]))
        velocity.append(float(info["terminal_error"]["velocity_km_s"]))
    env.close()

    def quantile(values, q):
        return float(np.quantile(values, q)) if values else None

    return MonteCarloResult(
        method=method, scenario=scenario.name, preset=preset, draws=draws, errors=len(messages),
        success_rate=successes / draws,
        delta_v_median_km_s=quantile(delta_v, 0.5), delta_v_p90_km_s=quantile(delta_v, 0.9),
        position_error_p90_km=quantile(position, 0.9), velocity_error_p90_km_s=quantile(velocity, 0.9),
        wall_time_s=time.perf_counter() - started, seeds=seeds, delta_v_km_s=delta_v,
        position_error_km=position, velocity_error_km_s=velocity, error_messages=messages,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper-leo", "paper-geo"])
    parser.add_argument("--methods", nargs="+", default=["sliding_mode_strict", "fbl_lq", "fuel_optimal"])
    parser.add_argument("--preset", default="realistic", choices=sorted(PRESETS))
    parser.add_argument("--draws", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replan-from-first-fix", action="store_true",
                        help="let planning controllers plan from the first (noisy) observation")
    parser.add_argument("--json", help="write every result (per-draw values included) to this file")
    args = parser.parse_args(argv)
    results = []
    for scenario_id in args.scenarios:
        for method in args.methods:
            result = monte_carlo(method, scenario_id, args.preset, draws=args.draws, seed=args.seed,
                                 plan_from_nominal=not args.replan_from_first_fix)
            print(result.line(), flush=True)
            results.append(asdict(result))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            command = "python -m baselines.monte_carlo " + " ".join(sys.argv[1:] if argv is None else argv)
            json.dump({"command": command, "results": results}, handle, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
