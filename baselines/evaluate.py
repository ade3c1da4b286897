"""``orbit-env evaluate``: every method through the same environment, beside the paper's numbers.

For each scenario and protocol, each method is built for the scenario it flies under that protocol
(:meth:`ReferenceController.scenario_for_protocol`), flown by the one harness
(:func:`baselines.harness.run_episode`) and reported: our delta-V, the paper's printed delta-V and
the relative difference, the terminal errors and ``success``.

Methods join by being listed in :data:`baselines.methods.METHODS` ("module:attribute" of a class or
factory called as ``factory(scenario)``). Other packages add methods through the
``orbit_env.methods`` entry-point group (that is how ``agents`` contributes ``ppo`` without
``baselines`` importing it).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.base import PROTOCOLS
from baselines.harness import EpisodeResult, run_episode
from baselines.methods import MODEL_METHOD_PREFIX, available_methods, load_method, method_column_width, missing_extras
from baselines.paper import PRINTED_DELTA_V
from baselines.parallel import SERIAL, ParallelError, Workers
from orbit_env.cli import check_output_argument, int_in_range, write_results_json
from orbit_env import SCENARIOS, Scenario, ScenarioFamily, get_scenario
from orbit_env.perturbations import PRESETS, PerturbedOrbitTransferEnv
from orbit_env.scenarios import SPLITS, ScenarioFileError, load_scenario_file

#: The registered single scenarios (the paper's two); the families are evaluated with --family.
PAPER_SCENARIOS = [name for name, s in SCENARIOS.items() if isinstance(s, Scenario)]
FAMILIES = [name for name, s in SCENARIOS.items() if isinstance(s, ScenarioFamily)]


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


def evaluate_method(name: str, scenario: Scenario, protocol: str, *, perturbations=None,
                    draw_seed: int = 0) -> MethodResult:
    """Build ``name`` for ``scenario`` under ``protocol``, fly one episode, collect the result.

    With ``perturbations`` (a preset name or ``PerturbationConfig``) the episode is flown on a
    ``PerturbedOrbitTransferEnv`` seeded with ``draw_seed``, planned from the nominal start.
    """
    factory = load_method(name)
    # The printed totals are the paper's protocol: compare with them only there.
    # (and only for the registered scenario itself, not a variant that kept its name).
    printed = None
    if protocol == "paper" and SCENARIOS.get(scenario.name) == scenario:
        printed = PRINTED_DELTA_V.get(scenario.name, {}).get(name)
    start = time.perf_counter()
    flown_scenario = factory.scenario_for_protocol(scenario, protocol) if hasattr(factory, "scenario_for_protocol") else scenario
    policy = factory(flown_scenario)
    if perturbations is None:
        episode = run_episode(policy, flown_scenario, method=name)
    else:
        env = PerturbedOrbitTransferEnv(flown_scenario, perturbations=perturbations)
        episode = run_episode(policy, flown_scenario, method=name, seed=draw_seed, env=env, plan_from_nominal=True)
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


def evaluate(scenarios: list, protocols: list[str], methods: list[str], *, workers: Workers = SERIAL) -> dict:
    """{protocol: {scenario name: [MethodResult, ...]}} for every combination.

    ``scenarios`` holds registered ids or Scenario objects (e.g. from a scenario file). With
    parallel ``workers`` every floor and every (protocol, scenario, method) episode is one task;
    the results are the serial ones, in the same order.
    """
    resolved = [get_scenario(s) for s in scenarios]
    floors = dict(zip((s.name for s in resolved), workers.map(fuel_optimal_floor, resolved)))
    cases = [(name, scenario, protocol) for protocol in protocols for scenario in resolved for name in methods]
    rows = workers.map(_evaluate_case, cases)
    results: dict = {}
    for (name, scenario, protocol), row in zip(cases, rows):
        row.floor_km_s = floors[scenario.name]
        results.setdefault(protocol, {}).setdefault(scenario.name, []).append(row)
    return results


def _evaluate_case(case: tuple) -> MethodResult:
    """One ``(method, scenario, protocol)`` of :func:`evaluate` (a module-level function: a Ray task)."""
    return _evaluate_or_explain(*case)


def _evaluate_or_explain(name: str, scenario: Scenario, protocol: str, **perturbed) -> MethodResult:
    try:
        return evaluate_method(name, scenario, protocol, **perturbed)
    except (ValueError, ImportError, FloatingPointError) as exc:
        # A method that does not apply to a scenario says so instead of stopping the run.
        return MethodResult(name, protocol, None, None, None, None, 0.0, error=f"{type(exc).__name__}: {exc}")


# -- families ------------------------------------------------------------------------------------
@dataclass
class FamilyEvaluation:
    """Every method on ``episodes`` members of a family's split, and the summary per method."""

    family: str
    split: str
    seed: int
    protocol: str
    methods: list[str]
    perturbation: str | None = None
    members: list[Scenario] = field(default_factory=list)
    floors: list[float | None] = field(default_factory=list)
    floor_seconds: list[float] = field(default_factory=list)
    rows: list[list[MethodResult]] = field(default_factory=list)

    def summary(self) -> dict[str, dict]:
        """Per method: success rate, delta-V / floor over successes (median, p90, max), wall time."""
        out = {}
        for j, name in enumerate(self.methods):
            rows = [episode[j] for episode in self.rows]
            ok = [r for r in rows if r.success]
            ratios = np.array([r.ratio_to_floor for r in ok if r.ratio_to_floor is not None])
            seconds = np.array([r.seconds for r in rows])
            analytic = all(r.success is None and not r.error for r in rows)
            never_run = all(r.error for r in rows)
            out[name] = {
                "episodes": len(rows),
                "successes": len(ok),
                "success_rate": None if analytic or never_run else len(ok) / len(rows),
                "ratio_to_floor_median": float(np.median(ratios)) if ratios.size else None,
                "ratio_to_floor_p90": float(np.percentile(ratios, 90)) if ratios.size else None,
                "ratio_to_floor_max": float(ratios.max()) if ratios.size else None,
                "wall_time_s_total": float(seconds.sum()),
                "wall_time_s_median": float(np.median(seconds)) if seconds.size else None,
                "errors": sum(1 for r in rows if r.error),
            }
            if analytic:  # impulsive: no flight to succeed; its ratio over every member
                ratios = np.array([r.ratio_to_floor for r in rows if r.ratio_to_floor is not None])
                out[name].update({"ratio_to_floor_median": float(np.median(ratios)) if ratios.size else None,
                                  "ratio_to_floor_p90": float(np.percentile(ratios, 90)) if ratios.size else None,
                                  "ratio_to_floor_max": float(ratios.max()) if ratios.size else None})
        return out

    def as_json(self) -> dict:
        floor_times = np.array(self.floor_seconds) if self.floor_seconds else np.zeros(0)
        return {
            "split": self.split, "seed": self.seed, "episodes": len(self.members), "protocol": self.protocol,
            **({"perturbation": _described_perturbation(self.perturbation)} if self.perturbation else {}),
            "floor_solve_seconds_median": float(np.median(floor_times)) if floor_times.size else None,
            "floor_solve_seconds_max": float(floor_times.max()) if floor_times.size else None,
            "summary": self.summary(),
            "episode_records": [
                {"scenario": s.name, "fuel_optimal_floor_km_s": floor,
                 "initial_state": list(s.initial_state), "target_state": list(s.target_state), "t_f": s.t_f,
                 "methods": {r.method: r.as_json() for r in rows}}
                for s, floor, rows in zip(self.members, self.floors, self.rows)
            ],
        }


def evaluate_family(family_id: str, *, split: str = "test", episodes: int = 100, seed: int = 0,
                    methods: list[str], protocol: str = "strict", progress: bool = True,
                    perturbations: str | None = None, workers: Workers = SERIAL) -> FamilyEvaluation:
    """Fly every method on members ``seed`` .. ``seed + episodes - 1`` of ``family_id``'s ``split``.

    The floor of each member comes from the package's cache (the test split) or is solved now
    (its solve time is reported); a member whose floor cannot be found has no ratios. With
    ``perturbations`` (a preset name) member k is flown under perturbation draw k of
    :func:`baselines.monte_carlo.draw_seeds` (``seed``), planned from the nominal start. With
    parallel ``workers`` each member (its floor and every method) is one task; progress lines
    count members as they finish.
    """
    family = SCENARIOS.get(family_id) if isinstance(family_id, str) else None
    if not isinstance(family, ScenarioFamily):
        raise ValueError(f"family_id must be one of {FAMILIES}, got {family_id!r}")
    result = FamilyEvaluation(family_id, split, seed, protocol, list(methods), perturbations)
    started = time.perf_counter()
    seeds = [None] * episodes
    if perturbations is not None:
        from baselines.monte_carlo import draw_seeds

        seeds = draw_seeds(seed, episodes)
    members = list(family.members(split, episodes, start=seed))
    finished = []

    def report(index: int, outcome: tuple) -> None:
        finished.append(index)
        if progress:
            floor, _, rows = outcome
            done = sum(1 for r in rows if r.success)
            print(f"[{len(finished)}/{episodes}] {members[index].name}: floor {_fmt(floor, '.6f')} km/s, "
                  f"{done}/{len(rows)} methods succeed (elapsed {time.perf_counter() - started:.0f} s)",
                  file=sys.stderr, flush=True)

    cases = [(member, tuple(methods), protocol, perturbations, draw_seed) for member, draw_seed in zip(members, seeds)]
    for member, (floor, floor_seconds, rows) in zip(members, workers.map(_evaluate_member, cases, report)):
        result.members.append(member)
        result.floors.append(floor)
        result.floor_seconds.append(floor_seconds)
        result.rows.append(rows)
    return result


def _evaluate_member(case: tuple) -> tuple[float | None, float, list[MethodResult]]:
    """One family member of :func:`evaluate_family`: its floor, the floor's solve time, each method's row."""
    member, methods, protocol, perturbations, draw_seed = case
    perturbed = {} if perturbations is None else {"perturbations": perturbations, "draw_seed": draw_seed}
    t0 = time.perf_counter()
    floor = fuel_optimal_floor(member)
    floor_seconds = _floor_seconds(member, time.perf_counter() - t0)
    rows = []
    for name in methods:
        row = _evaluate_or_explain(name, member, protocol, **perturbed)
        row.floor_km_s = floor
        row.episode = None  # histories of 100 episodes x every method are not kept
        rows.append(row)
    return floor, floor_seconds, rows


def _floor_seconds(member: Scenario, measured: float) -> float:
    """The floor's solve time: the cached solve's own figure when it came from the cache."""
    try:
        from baselines.fuel_optimal import fuel_optimal_solution

        solution = fuel_optimal_solution(member)
    except (ValueError, ImportError):
        return measured
    return float(solution.stats.get("solve_seconds", measured)) if solution.from_cache else measured


def format_family_table(evaluation: FamilyEvaluation) -> str:
    """A plain-text summary table of a family evaluation."""
    width = method_column_width(evaluation.methods)
    head = (f"{'method':{width}s} {'success':>9s} {'÷ floor median':>15s} {'p90':>8s} {'max':>8s} "
            f"{'time s (total)':>15s}")
    floor_times = [t for t in evaluation.floor_seconds]
    under = "" if evaluation.perturbation is None else f" under {evaluation.perturbation!r} (one draw per member)"
    lines = [f"== family {evaluation.family}, {evaluation.split} split, members {evaluation.seed}.."
             f"{evaluation.seed + len(evaluation.members) - 1}, {evaluation.protocol} protocol{under} "
             f"(floor solves: median {_fmt(float(np.median(floor_times)) if floor_times else None, '.1f')} s, "
             f"max {_fmt(max(floor_times) if floor_times else None, '.1f')} s; "
             f"{sum(f is not None for f in evaluation.floors)}/{len(evaluation.floors)} floors found)",
             head, "-" * len(head)]
    for name, s in evaluation.summary().items():
        if s["errors"] == s["episodes"]:
            rate = "not run"
        else:
            rate = "n/a" if s["success_rate"] is None else f"{100 * s['success_rate']:.0f} %"
        lines.append(f"{name:{width}s} {rate:>9s} {_fmt(s['ratio_to_floor_median'], '15.4f'):>15s} "
                     f"{_fmt(s['ratio_to_floor_p90'], '8.4f'):>8s} {_fmt(s['ratio_to_floor_max'], '8.4f'):>8s} "
                     f"{s['wall_time_s_total']:15.1f}")
        if s["errors"]:
            first = next(r[evaluation.methods.index(name)].error for r in evaluation.rows
                         if r[evaluation.methods.index(name)].error)
            lines.append(f"{'':{width}s}   {s['errors']} not run, e.g. {first[:150]}")
    return "\n".join(lines)


def _fmt(value, spec: str, missing: str = "-") -> str:
    return missing if value is None else format(value, spec)


def format_table(scenario_id: str, protocol: str, rows: list[MethodResult]) -> str:
    """A plain-text table for one scenario under one protocol."""
    width = method_column_width([row.method for row in rows])
    head = (f"{'method':{width}s} {'ΔV km/s':>10s} {'÷ floor':>8s} {'paper':>10s} {'diff':>8s} "
            f"{'pos err km':>11s} {'vel err m/s':>11s} {'success':>8s} {'time s':>7s}")
    floor = rows[0].floor_km_s if rows else None
    lines = [f"== {scenario_id}, {protocol} protocol (fuel-optimal floor {_fmt(floor, '.6f')} km/s)",
             head, "-" * len(head)]
    for row in rows:
        if row.error:
            lines.append(f"{row.method:{width}s} not run: {row.error}")
            continue
        diff = None
        if row.delta_v_km_s is not None and row.paper_delta_v_km_s:
            diff = 100.0 * (row.delta_v_km_s - row.paper_delta_v_km_s) / row.paper_delta_v_km_s
        err = row.terminal_error or {}
        lines.append(
            f"{row.method:{width}s} {_fmt(row.delta_v_km_s, '10.6f'):>10s} {_fmt(row.ratio_to_floor, '8.5f'):>8s} "
            f"{_fmt(row.paper_delta_v_km_s, '10.6g'):>10s} "
            f"{_fmt(diff, '+7.2f') + ('%' if diff is not None else ''):>8s} "
            f"{_fmt(err.get('position_km'), '11.3f'):>11s} "
            f"{_fmt(None if 'velocity_km_s' not in err else err['velocity_km_s'] * 1e3, '11.3f'):>11s} "
            f"{'n/a' if row.success is None else str(row.success):>8s} {row.seconds:7.2f}"
        )
        if row.note:
            lines.append(f"{'':{width}s}   {row.note}")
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


def _check_output_dir(parser: argparse.ArgumentParser, option: str, path: str | None) -> None:
    """Exit 2 before any work when ``path`` cannot be used as an output folder."""
    if path is None:
        return
    target = Path(path)
    if not path.strip():
        parser.error(f"{option}: the path is empty")
    if target.exists() and not target.is_dir():
        parser.error(f"{option} {path!r}: exists and is not a folder")
    existing = target if target.exists() else next((p for p in target.parents if p.exists()), Path("."))
    if not os.access(existing, os.W_OK):
        parser.error(f"{option} {path!r}: {str(existing)!r} is not writable")


#: Most episodes one command flies (a family's members or a preset's draws): ~10 s of flight each
#: for the slowest methods, so hours on this 2-core machine at the bound.
MAX_EPISODES = 10_000
#: Largest seed (NumPy's SeedSequence takes any, Gymnasium's reset 64 bits: the smaller).
MAX_SEED = 2**63 - 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="orbit-env evaluate",
        description="Run every reference method through the environment and print delta-V, the "
                    "ratio to the minimum-fuel floor and the terminal errors: on the paper's "
                    "scenarios beside its printed values (default), on scenarios of a file, or on "
                    "a family's members with a summary per method.",
    )
    parser.add_argument("--scenario", action="append", choices=PAPER_SCENARIOS, metavar="ID",
                        help=f"registered scenario id, repeatable (default: all of {PAPER_SCENARIOS})")
    parser.add_argument("--scenario-file", metavar="PATH",
                        help="YAML or JSON file of scenarios ({scenarios: [{name, initial_state, "
                             "target_state, t_f, thrust_limit_g | thrust_limit, ...}]}; see the README)")
    parser.add_argument("--family", choices=FAMILIES, metavar="ID",
                        help=f"evaluate a family's members instead (one of {FAMILIES})")
    parser.add_argument("--split", choices=SPLITS, default="test",
                        help="with --family: the held-out test split (default; floors cached) or the "
                             "train split (member i is reset(seed=i)'s draw)")
    parser.add_argument("--perturb", choices=sorted(PRESETS), metavar="PRESET",
                        help=f"fly every method under model error and disturbances (one of {sorted(PRESETS)}; "
                             "see docs/perturbations.md): --episodes independent draws per scenario, or one "
                             "draw per member with --family; success is strict (at t_f)")
    parser.add_argument("--episodes", type=int_in_range(1, MAX_EPISODES, "a whole number"), default=100,
                        help="with --family: how many members; with --perturb: how many draws (default 100)")
    parser.add_argument("--seed", type=int_in_range(0, MAX_SEED, "a whole number"), default=0,
                        help="with --family: the first member's index; with --perturb: the draws' root "
                             "seed (default 0)")
    parser.add_argument("--protocol", choices=[*PROTOCOLS, "both"], default=None,
                        help="paper: the paper's reading, reproducing its numbers; strict: every method "
                             "must meet the success criterion at t_f; both (default for scenarios; "
                             "families: strict)")
    parser.add_argument("--method", action="append", metavar="NAME",
                        help=f"method, repeatable (default: all of {list(available_methods())})")
    parser.add_argument("--model", action="append", metavar="PATH",
                        help="also fly a model trained by train.py, repeatable: a run folder (its final model), "
                             "its best/ folder or a checkpoint RUN/checkpoints/step_N.zip; reported as the "
                             "method 'model:PATH', beside the methods (all of them unless --method is given; "
                             "needs the rl extra)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    parser.add_argument("--plots", metavar="DIR", help="also write figures as PNGs into DIR")
    parser.add_argument("--workers", type=int_in_range(1, 1024, "a whole number"), default=1, metavar="N",
                        help="fly the episodes (family members with their floors, Monte-Carlo draws, methods) "
                             "as Ray tasks on N local CPUs (default 1: serially, no Ray); the results equal "
                             "the serial run's, in the same order. Needs the scale extra")
    parser.add_argument("--ray-address", metavar="ADDRESS",
                        help="run the tasks on the Ray cluster at ADDRESS (e.g. 'auto' on a cluster node, or "
                             "HEAD_IP:6379; default: RAY_ADDRESS if set, else a local instance)")
    args = parser.parse_args(argv)
    methods = args.method or list(available_methods())
    for name in methods:
        if name.startswith(MODEL_METHOD_PREFIX):
            parser.error(f"--method {name!r}: a trained model is given as --model PATH")
        if name not in available_methods():
            parser.error(f"--method: unknown method {name!r}; known: {list(available_methods())}")
    lacking = {name: missing_extras(name) for name in methods}
    for name, missing in lacking.items():
        if missing and args.method:  # asked for by name: it cannot run here
            extra, projects = next(iter(missing.items()))
            parser.error(f"--method {name}: needs the {extra!r} extra ({', '.join(projects)} not installed): "
                         f"pip install 'orbit-env[{extra}]'")
        if missing:  # the default list: the rest runs, this one is left out and said so
            extra = next(iter(missing))
            print(f"orbit-env evaluate: leaving out {name} (needs pip install 'orbit-env[{extra}]')", file=sys.stderr)
    methods = [name for name in methods if not lacking[name]]
    for path in args.model or []:
        # Absolute, so a worker (a Ray task, another node's process) finds the same files.
        name = MODEL_METHOD_PREFIX + str(Path(path).resolve())
        try:
            load_method(name)
        except ImportError as exc:
            parser.error(f"--model {path!r}: the learning stack is not installed ({exc}); "
                         "pip install -e '.[rl]' (scripts/setup.sh does)")
        except ValueError as exc:  # agents' ModelLoadError is a ValueError
            parser.error(f"--model: {exc}")
        methods.append(name)
    if args.family and (args.scenario or args.scenario_file):
        parser.error("--family evaluates a family's members: give it without --scenario / --scenario-file")
    given = argv if argv is not None else sys.argv[1:]
    if not args.family and any(a == "--split" or a.startswith("--split=") for a in given):
        parser.error("--split goes with --family")
    if not (args.family or args.perturb) and any(a.split("=")[0] in ("--episodes", "--seed") for a in given):
        parser.error("--episodes and --seed go with --family or --perturb")
    if args.perturb and args.protocol == "both":
        parser.error("--perturb flies one protocol: --protocol strict (default) or paper")
    check_output_argument(parser, "--json", args.json)
    _check_output_dir(parser, "--plots", args.plots)
    if args.plots and importlib.util.find_spec("matplotlib") is None:
        parser.error("--plots needs matplotlib, which is not installed: pip install 'orbit-env[plots]'")
    try:
        workers = Workers(args.workers, args.ray_address)
    except ParallelError as exc:
        parser.error(f"--workers / --ray-address: {exc}")
    try:
        with workers:
            return _run(parser, args, methods, workers)
    except ParallelError as exc:
        parser.exit(2, f"orbit-env evaluate: error: {exc}\n")
    except OutputError as exc:
        print(f"orbit-env evaluate: error: {exc} (the tables above were computed; nothing was written)",
              file=sys.stderr)
        return 1


def _run(parser: argparse.ArgumentParser, args, methods: list[str], workers: Workers = SERIAL) -> int:
    if args.family:
        if args.protocol == "both":
            parser.error("--protocol both is for single scenarios; a family is evaluated under one protocol")
        return _main_family(args, methods, workers)
    scenarios: list = list(args.scenario or [])
    if args.scenario_file:
        try:
            scenarios.extend(load_scenario_file(args.scenario_file))
        except ScenarioFileError as exc:
            parser.error(f"--scenario-file: {exc}")
    if args.perturb:
        return _main_perturbed(args, methods, scenarios or PAPER_SCENARIOS, workers)
    protocol = args.protocol or "both"
    protocols = list(PROTOCOLS) if protocol == "both" else [protocol]
    results = evaluate(scenarios or PAPER_SCENARIOS, protocols, methods, workers=workers)
    for protocol, by_scenario in results.items():
        for scenario_id, rows in by_scenario.items():
            print(format_table(scenario_id, protocol, rows))
            print()
    if args.json:
        _write_json(args.json, results_json(results))
    if args.plots:
        from baselines.plots import write_figures

        try:
            paths = write_figures(results, args.plots)
        except OSError as exc:
            raise OutputError(f"cannot write --plots into {args.plots!r}: {exc.strerror or exc}") from None
        for path in paths:
            print(f"wrote {path}")
    return 0


def _main_perturbed(args, methods: list[str], scenarios: list, workers: Workers = SERIAL) -> int:
    from baselines.monte_carlo import evaluate_perturbed, format_perturbed_table, perturbed_json

    resolved = [get_scenario(s) for s in scenarios]
    floors = dict(zip((s.name for s in resolved), workers.map(fuel_optimal_floor, resolved)))
    by_scenario = evaluate_perturbed(resolved, methods, args.perturb, draws=args.episodes, seed=args.seed,
                                     protocol=args.protocol or "strict", workers=workers)
    for scenario_id, rows in by_scenario.items():
        print(format_perturbed_table(scenario_id, args.perturb, rows, methods, draws=args.episodes,
                                     seed=args.seed, floor=floors[scenario_id]))
        print()
    if args.json:
        _write_json(args.json, perturbed_json(by_scenario, methods, args.perturb, draws=args.episodes,
                                              seed=args.seed, floors=floors))
    if args.plots:
        from baselines.plots import write_perturbed_spread

        try:
            paths = write_perturbed_spread(by_scenario, methods, args.perturb, args.plots)
        except OSError as exc:
            raise OutputError(f"cannot write --plots into {args.plots!r}: {exc.strerror or exc}") from None
        for path in paths:
            print(f"wrote {path}")
    return 0


def _described_perturbation(preset: str) -> dict:
    """A preset's name and every value, for the JSON documents."""
    return {"preset": preset, **PRESETS[preset].as_dict()}


def _main_family(args, methods: list[str], workers: Workers = SERIAL) -> int:
    evaluation = evaluate_family(args.family, split=args.split, episodes=args.episodes, seed=args.seed,
                                 methods=methods, protocol=args.protocol or "strict", perturbations=args.perturb,
                                 workers=workers)
    print(format_family_table(evaluation))
    if args.json:
        _write_json(args.json, {"family": {args.family: evaluation.as_json()}})
    if args.plots:
        from baselines.plots import write_family_histogram

        try:
            path = write_family_histogram(evaluation, args.plots)
        except OSError as exc:
            raise OutputError(f"cannot write --plots into {args.plots!r}: {exc.strerror or exc}") from None
        print(f"wrote {path}")
    return 0


class OutputError(OSError):
    """The results could not be written (a full disk, a folder that vanished): said in one line."""


def _write_json(path: str, document: dict) -> None:
    """Write ``document`` atomically (a temporary file beside ``path``, then a rename).

    Raises:
        OutputError: when the file system refuses (the temporary file is removed, ``path`` is
            left as it was).
    """
    try:
        write_results_json(path, document)
    except ValueError as exc:
        raise OutputError(str(exc)) from None
    print(f"wrote {path}")
