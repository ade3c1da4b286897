"""``orbit-env evaluate``: every method through the same environment, beside the paper's numbers.

For each scenario and protocol, each method is built for the scenario it flies under that protocol
(:meth:`ReferenceController.scenario_for_protocol`), flown by the one harness
(:func:`baselines.harness.run_episode`) and reported: our delta-V, the paper's printed delta-V and
the relative difference, the terminal errors and ``success``.

Methods join by being listed in :data:`METHODS` ("module:attribute" of a class or factory called
as ``factory(scenario)``). Other packages add methods through the ``orbit_env.methods`` entry-point
group (that is how ``agents`` contributes ``ppo`` without ``baselines`` importing it).
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from dataclasses import dataclass
from importlib.metadata import entry_points

from baselines.base import PROTOCOLS
from baselines.harness import EpisodeResult, run_episode
from baselines.paper import PRINTED_DELTA_V
from orbit_env import SCENARIOS, Scenario

#: Built-in methods, in report order: name -> "module:attribute".
METHODS: dict[str, str] = {
    "impulsive": "baselines.impulsive:ImpulsiveLambert",
    "min_energy": "baselines.min_energy:MinimumEnergyController",
    "fbl_lq": "baselines.fbl_lq:FeedbackLinearizationLQ",
    "sliding_mode": "baselines.sliding_mode:SlidingModeController",
    "sliding_mode_strict": "baselines.sliding_mode:StrictSlidingModeController",
    "fuel_optimal": "baselines.fuel_optimal:FuelOptimalController",
}
#: The scenarios with printed results (the families are for learning).
PAPER_SCENARIOS = [name for name, s in SCENARIOS.items() if isinstance(s, Scenario)]
ENTRY_POINT_GROUP = "orbit_env.methods"


def available_methods() -> dict[str, str]:
    """Built-in methods plus those other installed packages register as entry points."""
    methods = dict(METHODS)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        methods.setdefault(entry.name, entry.value)
    return methods


def load_method(name: str):
    """The class or factory registered as ``name``."""
    methods = available_methods()
    if name not in methods:
        raise ValueError(f"unknown method {name!r}; known: {list(methods)}")
    module_name, attribute = methods[name].split(":")
    return getattr(importlib.import_module(module_name), attribute)


@dataclass
class MethodResult:
    """One method on one scenario under one protocol, as reported."""

    method: str
    protocol: str
    delta_v_km_s: float | None
    paper_delta_v_km_s: float | None
    terminal_error: dict | None
    success: bool | None
    seconds: float
    episode: EpisodeResult | None = None
    note: str = ""
    error: str = ""
    floor_km_s: float | None = None

    @property
    def ratio_to_floor(self) -> float | None:
        """Our delta-V over the scenario's thrust-bounded minimum-fuel delta-V."""
        if self.delta_v_km_s is None or not self.floor_km_s:
            return None
        return self.delta_v_km_s / self.floor_km_s

    def as_json(self) -> dict:
        return {
            "delta_v_km_s": self.delta_v_km_s,
            "ratio_to_fuel_optimal": self.ratio_to_floor,
            "paper_delta_v_km_s": self.paper_delta_v_km_s,
            "terminal_error": self.terminal_error,
            "success": self.success,
            "wall_time_s": self.seconds,
            **({"note": self.note} if self.note else {}),
            **({"error": self.error} if self.error else {}),
        }


def evaluate_method(name: str, scenario: Scenario, protocol: str) -> MethodResult:
    """Build ``name`` for ``scenario`` under ``protocol``, fly one episode, collect the result."""
    factory = load_method(name)
    # The printed totals are the paper's protocol: compare with them only there.
    printed = PRINTED_DELTA_V.get(scenario.name, {}).get(name) if protocol == "paper" else None
    start = time.perf_counter()
    flown_scenario = factory.scenario_for_protocol(scenario, protocol) if hasattr(factory, "scenario_for_protocol") else scenario
    policy = factory(flown_scenario)
    episode = run_episode(policy, flown_scenario, method=name)
    seconds = time.perf_counter() - start
    delta_v = episode.delta_v_km_s if protocol == "paper" else episode.delta_v_t_f_km_s
    note = ""
    if hasattr(policy, "delta_v_analytic"):
        note = f"impulsive burns (analytic); flown as finite burns: {episode.delta_v_km_s:.6f} km/s"
        return MethodResult(name, protocol, policy.delta_v_analytic, printed, episode.terminal_error,
                            None, seconds, episode, note)
    return MethodResult(name, protocol, delta_v, printed, episode.terminal_error, episode.success,
                        seconds, episode, note)


def fuel_optimal_floor(scenario: Scenario) -> float | None:
    """The scenario's thrust-bounded minimum-fuel delta-V (km/s; cached for the paper's), or None."""
    try:
        from baselines.fuel_optimal import fuel_optimal_solution

        return fuel_optimal_solution(scenario).delta_v
    except (ValueError, ImportError):
        return None


def evaluate(scenarios: list[str], protocols: list[str], methods: list[str]) -> dict:
    """{protocol: {scenario id: [MethodResult, ...]}} for every combination."""
    results: dict = {}
    floors = {sid: fuel_optimal_floor(SCENARIOS[sid]) for sid in scenarios}
    for protocol in protocols:
        for scenario_id in scenarios:
            scenario = SCENARIOS[scenario_id]
            rows = results.setdefault(protocol, {}).setdefault(scenario_id, [])
            for name in methods:
                try:
                    row = evaluate_method(name, scenario, protocol)
                except (ValueError, ImportError) as exc:
                    # A method that does not apply to a scenario says so instead of stopping the run.
                    row = MethodResult(name, protocol, None, None, None, None, 0.0, error=str(exc))
                row.floor_km_s = floors[scenario_id]
                rows.append(row)
    return results


def _fmt(value, spec: str, missing: str = "-") -> str:
    return missing if value is None else format(value, spec)


def format_table(scenario_id: str, protocol: str, rows: list[MethodResult]) -> str:
    """A plain-text table for one scenario under one protocol."""
    head = (f"{'method':20s} {'ΔV km/s':>10s} {'÷ floor':>8s} {'paper':>10s} {'diff':>8s} "
            f"{'pos err km':>11s} {'vel err m/s':>11s} {'success':>8s} {'time s':>7s}")
    floor = rows[0].floor_km_s if rows else None
    lines = [f"== {scenario_id}, {protocol} protocol (fuel-optimal floor {_fmt(floor, '.6f')} km/s)",
             head, "-" * len(head)]
    for row in rows:
        if row.error:
            lines.append(f"{row.method:20s} not run: {row.error}")
            continue
        diff = None
        if row.delta_v_km_s is not None and row.paper_delta_v_km_s:
            diff = 100.0 * (row.delta_v_km_s - row.paper_delta_v_km_s) / row.paper_delta_v_km_s
        err = row.terminal_error or {}
        lines.append(
            f"{row.method:20s} {_fmt(row.delta_v_km_s, '10.6f'):>10s} {_fmt(row.ratio_to_floor, '8.5f'):>8s} "
            f"{_fmt(row.paper_delta_v_km_s, '10.6g'):>10s} "
            f"{_fmt(diff, '+7.2f') + ('%' if diff is not None else ''):>8s} "
            f"{_fmt(err.get('position_km'), '11.3f'):>11s} "
            f"{_fmt(None if 'velocity_km_s' not in err else err['velocity_km_s'] * 1e3, '11.3f'):>11s} "
            f"{'n/a' if row.success is None else str(row.success):>8s} {row.seconds:7.2f}"
        )
        if row.note:
            lines.append(f"{'':20s}   {row.note}")
    return "\n".join(lines)


def results_json(results: dict) -> dict:
    """The ``--json`` document: ``{"scenario": {id: {"protocol", "methods"}}}`` for one protocol,
    or ``{protocol: that}`` when several were run."""
    per_protocol = {
        protocol: {"scenario": {sid: {"protocol": protocol,
                                      "fuel_optimal_floor_km_s": rows[0].floor_km_s if rows else None,
                                      "methods": {r.method: r.as_json() for r in rows}}
                                for sid, rows in by_scenario.items()}}
        for protocol, by_scenario in results.items()
    }
    return next(iter(per_protocol.values())) if len(per_protocol) == 1 else per_protocol


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="orbit-env evaluate",
        description="Run every reference method through the environment on the paper's scenarios "
                    "and print our delta-V beside the paper's printed values.",
    )
    parser.add_argument("--scenario", action="append", choices=PAPER_SCENARIOS, metavar="ID",
                        help=f"scenario id, repeatable (default: all of {PAPER_SCENARIOS})")
    parser.add_argument("--protocol", choices=[*PROTOCOLS, "both"], default="both",
                        help="paper: the paper's reading, reproducing its numbers; strict: every method "
                             "must meet the success criterion at t_f; both (default)")
    parser.add_argument("--method", action="append", metavar="NAME",
                        help=f"method, repeatable (default: all of {list(available_methods())})")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    parser.add_argument("--plots", metavar="DIR", help="also write the paper's figures as PNGs into DIR")
    args = parser.parse_args(argv)
    protocols = list(PROTOCOLS) if args.protocol == "both" else [args.protocol]
    methods = args.method or list(available_methods())
    for name in methods:
        if name not in available_methods():
            parser.error(f"unknown method {name!r}; known: {list(available_methods())}")
    results = evaluate(args.scenario or PAPER_SCENARIOS, protocols, methods)
    for protocol, by_scenario in results.items():
        for scenario_id, rows in by_scenario.items():
            print(format_table(scenario_id, protocol, rows))
            print()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results_json(results), fh, indent=2, default=float)
        print(f"wrote {args.json}")
    if args.plots:
        from baselines.plots import write_figures

        for path in write_figures(results, args.plots):
            print(f"wrote {path}")
    return 0
