"""Monte-Carlo robustness runs: fly a method N times under independent draws of a perturbation preset.

``orbit-env evaluate --perturb realistic --episodes 100 --seed 0 [--scenario ID]`` flies every
method through :func:`evaluate_perturbed` and prints :func:`format_perturbed_table`; ``--json``
writes :func:`perturbed_json`. Units: km, km/s, s.

Every draw is one :func:`baselines.harness.run_episode` on a fresh perturbed environment, the
policy planned once per (method, scenario) from the nominal start. ``orbit-env evaluate --perturb
PRESET`` runs the same function for every method and writes the table.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from baselines.methods import load_method, method_column_width
from baselines.harness import run_episode
from baselines.parallel import SERIAL, Workers
from orbit_env import Scenario, errors, get_scenario
from orbit_env.perturbations import PerturbationConfig, PerturbedOrbitTransferEnv, perturbation_config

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
        final_states: the true polar state at each flown draw's end (km, rad, km/s, rad/s).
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
    final_states: list[list[float]] = field(default_factory=list)

    def line(self) -> str:
        """One summary line for a terminal."""
        def fmt(value, spec, scale=1.0):
            return "-" if value is None else format(scale * value, spec)
        return (f"{self.scenario:10s} {self.method:20s} {self.preset:9s} n={self.draws:3d} "
                f"success={self.success_rate:6.1%} dV med={fmt(self.delta_v_median_km_s, '.6f')} "
                f"p90={fmt(self.delta_v_p90_km_s, '.6f')} km/s  pos p90={fmt(self.position_error_p90_km, '.4f')} km  "
                f"vel p90={fmt(self.velocity_error_p90_km_s, '.4f', 1e3)} m/s  "
                f"errors={self.errors}  {self.wall_time_s:.1f} s")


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
        plan_from_nominal: see :func:`baselines.harness.run_episode`.
        protocol: the evaluation protocol the method's scenario is chosen under.
    """
    preset = perturbations if isinstance(perturbations, str) else "custom"
    config = perturbation_config(perturbations)
    scenario = get_scenario(scenario)
    draws = errors.integer(draws, "draws", low=1)
    seeds = draw_seeds(seed, draws)
    flight = fly_draws((method, scenario, config, tuple(seeds), plan_from_nominal, protocol))
    return summarize_draws(method, scenario.name, preset, seeds, [flight])


@dataclass
class DrawFlights:
    """What :func:`fly_draws` returns: per draw, its outcome, or the message of the error it ended with."""

    outcomes: list  # per seed: (success, delta-V km/s, position error km, velocity error km/s, final state) or str
    seconds: float  # wall time of the whole call, the policy's construction included


def fly_draws(case: tuple) -> DrawFlights:
    """Fly one method on one scenario under the perturbation draws of ``seeds``, one policy for all.

    ``case`` is ``(method, scenario, PerturbationConfig, seeds, plan_from_nominal, protocol)`` (one
    tuple, so it can be a Ray task). Each draw is a pure function of its seed: flying a list of
    seeds in one call or split over several gives the same outcomes.
    """
    method, scenario, config, seeds, plan_from_nominal, protocol = case
    started = time.perf_counter()
    factory = load_method(method)
    flown = factory.scenario_for_protocol(scenario, protocol) if hasattr(factory, "scenario_for_protocol") else scenario
    policy = factory(flown)
    outcomes: list = []
    for draw_seed in seeds:
        try:
            episode = run_episode(policy, flown, method=method, seed=draw_seed,
                                  env=PerturbedOrbitTransferEnv(flown, perturbations=config),
                                  plan_from_nominal=plan_from_nominal)
        except _DRAW_ERRORS as error:
            outcomes.append(f"seed {draw_seed}: {type(error).__name__}: {error}")
            continue
        outcomes.append((bool(episode.success), float(episode.delta_v_km_s),
                         float(episode.terminal_error["position_km"]),
                         float(episode.terminal_error["velocity_km_s"]),
                         [float(v) for v in episode.states[-1]]))
    return DrawFlights(outcomes, time.perf_counter() - started)


def summarize_draws(method: str, scenario_name: str, preset: str, seeds: list[int],
                    flights: list[DrawFlights]) -> MonteCarloResult:
    """The statistics of the draws of ``seeds``, flown in ``flights`` (consecutive chunks, in order)."""
    outcomes = [outcome for flight in flights for outcome in flight.outcomes]
    flown = [o for o in outcomes if not isinstance(o, str)]
    delta_v = [o[1] for o in flown]
    position = [o[2] for o in flown]
    velocity = [o[3] for o in flown]

    def quantile(values, q):
        return float(np.quantile(values, q)) if values else None

    return MonteCarloResult(
        method=method, scenario=scenario_name, preset=preset, draws=len(seeds),
        errors=len(outcomes) - len(flown), success_rate=sum(o[0] for o in flown) / len(seeds),
        delta_v_median_km_s=quantile(delta_v, 0.5), delta_v_p90_km_s=quantile(delta_v, 0.9),
        position_error_p90_km=quantile(position, 0.9), velocity_error_p90_km_s=quantile(velocity, 0.9),
        wall_time_s=sum(flight.seconds for flight in flights), seeds=list(seeds), delta_v_km_s=delta_v,
        position_error_km=position, velocity_error_km_s=velocity,
        error_messages=[o for o in outcomes if isinstance(o, str)], final_states=[o[4] for o in flown],
    )


def draw_seeds(seed: int, draws: int) -> list[int]:
    """The env seed of each draw of a Monte-Carlo run rooted at ``seed`` (each reproduces its draw)."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(draws, dtype=np.uint32)]


def evaluate_perturbed(scenarios: list, methods: list[str], perturbations: PerturbationConfig | str, *,
                       draws: int, seed: int, protocol: str = "strict", progress: bool = True,
                       workers: Workers = SERIAL) -> dict[str, list["MonteCarloResult | str"]]:
    """{scenario name: [MonteCarloResult, or the reason a method could not run, per method]}.

    Every method flies the same ``draws`` perturbation draws (the seeds of :func:`draw_seeds`) on
    every scenario: what ``orbit-env evaluate --perturb`` prints. With parallel ``workers`` each
    (scenario, method) is split into ``workers.capacity`` chunks of consecutive draws, one task each;
    the statistics are the serial ones (``wall_time_s`` then sums the chunks' times).
    """
    preset = perturbations if isinstance(perturbations, str) else "custom"
    config = perturbation_config(perturbations)
    draws = errors.integer(draws, "draws", low=1)
    seeds = draw_seeds(seed, draws)
    chunks = min(draws, workers.capacity) if workers.parallel else 1
    bounds = np.linspace(0, draws, chunks + 1).round().astype(int)
    resolved = [get_scenario(s) for s in scenarios]
    pairs = [(scenario, method) for scenario in resolved for method in methods]
    cases = [(method, scenario, config, tuple(seeds[lo:hi]), True, protocol)
             for scenario, method in pairs for lo, hi in zip(bounds[:-1], bounds[1:])]
    flights = workers.map(_fly_or_explain, cases)
    out: dict[str, list] = {}
    for k, (scenario, method) in enumerate(pairs):
        parts = flights[k * chunks:(k + 1) * chunks]
        failure = next((part for part in parts if isinstance(part, str)), None)
        result = failure if failure is not None else summarize_draws(method, scenario.name, preset, seeds, parts)
        out.setdefault(scenario.name, []).append(result)
        if progress:
            line = result.line() if isinstance(result, MonteCarloResult) else f"{scenario.name} {method}: not run: {result}"
            print(line, file=sys.stderr, flush=True)
    return out


def _fly_or_explain(case: tuple) -> "DrawFlights | str":
    """:func:`fly_draws`, or the reason the method does not apply to the scenario."""
    try:
        return fly_draws(case)
    except (ValueError, ImportError) as exc:
        return f"{type(exc).__name__}: {exc}"


def _floor_ratio(result: "MonteCarloResult", floor: float | None) -> float | None:
    if floor is None or result.delta_v_median_km_s is None:
        return None
    return result.delta_v_median_km_s / floor


def format_perturbed_table(scenario_id: str, preset: str, rows: list, methods: list[str], *, draws: int,
                           seed: int, floor: float | None) -> str:
    """The plain-text table of one scenario under one preset."""
    width = method_column_width(methods)
    head = (f"{'method':{width}s} {'success':>8s} {'ΔV med km/s':>12s} {'p90':>10s} {'÷ floor':>8s} "
            f"{'pos p90 km':>11s} {'vel p90 m/s':>12s} {'errors':>6s} {'time s':>7s}")
    floor_text = "-" if floor is None else f"{floor:.6f} km/s"
    lines = [f"== {scenario_id} under {preset!r}: {draws} draws (seed {seed}), strict success at t_f "
             f"(nominal floor {floor_text})", head, "-" * len(head)]

    def fmt(value, spec, scale=1.0):
        return "-" if value is None else format(scale * value, spec)

    for method, row in zip(methods, rows):
        if isinstance(row, str):
            lines.append(f"{method:{width}s} not run: {row[:150]}")
            continue
        lines.append(
            f"{method:{width}s} {100 * row.success_rate:7.0f}% {fmt(row.delta_v_median_km_s, '12.6f')} "
            f"{fmt(row.delta_v_p90_km_s, '10.6f')} {fmt(_floor_ratio(row, floor), '8.4f')} "
            f"{fmt(row.position_error_p90_km, '11.3f')} {fmt(row.velocity_error_p90_km_s, '12.3f', 1e3)} "
            f"{row.errors:6d} {row.wall_time_s:7.1f}")
    return "\n".join(lines)


def perturbed_json(by_scenario: dict, methods: list[str], perturbations: PerturbationConfig | str, *,
                   draws: int, seed: int, floors: dict) -> dict:
    """The ``--json`` document of ``orbit-env evaluate --perturb``: ``{"scenario": {id: {"perturbation",
    "methods": {name: {"success_rate", "delta_v_km_s_median", "delta_v_km_s_p90",
    "position_error_km_p90", "velocity_error_km_s_p90", ...}}}}}``."""
    config = perturbation_config(perturbations)
    preset = perturbations if isinstance(perturbations, str) else "custom"
    described = {"preset": preset, **config.as_dict()}
    document: dict = {"scenario": {}}
    for scenario_id, rows in by_scenario.items():
        entry = {"perturbation": described, "draws": draws, "seed": seed, "protocol": "strict",
                 "draw_seeds": draw_seeds(seed, draws), "fuel_optimal_floor_km_s": floors.get(scenario_id),
                 "methods": {}}
        for method, row in zip(methods, rows):
            if isinstance(row, str):
                entry["methods"][method] = {"error": row}
                continue
            entry["methods"][method] = {
                "success_rate": row.success_rate,
                "delta_v_km_s_median": row.delta_v_median_km_s,
                "delta_v_km_s_p90": row.delta_v_p90_km_s,
                "ratio_to_fuel_optimal_median": _floor_ratio(row, floors.get(scenario_id)),
                "position_error_km_p90": row.position_error_p90_km,
                "velocity_error_km_s_p90": row.velocity_error_p90_km_s,
                "wall_time_s": row.wall_time_s,
                "errors": row.errors,
                "error_messages": row.error_messages,
                "delta_v_km_s": row.delta_v_km_s,
                "position_error_km": row.position_error_km,
                "velocity_error_km_s": row.velocity_error_km_s,
                "final_states": row.final_states,
            }
        document["scenario"][scenario_id] = entry
    return document
