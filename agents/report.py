"""Summarize ``train.py`` run folders: each seed's final (and best) model on the strict task.

``python -m agents.report runs/geo-seed0 runs/geo-seed1 ...`` flies each run's final model, and
its ``best/`` model where there is one, deterministically through the evaluation harness on the
scenario it was trained for, and prints a Markdown table (ΔV, ÷ floor, terminal errors, success,
steps, wall time) with the mean and spread over the runs: the README's seed tables come from it.
With ``--plots DIR`` it also draws the runs' learning curves on held-out starts (:mod:`agents.curves`).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
from pathlib import Path

from orbit_env import ENV_IDS, SCENARIOS, ScenarioFamily


def _scenario_id(env_id: str) -> str:
    for scenario_id, registered in ENV_IDS.items():
        if registered == env_id:
            return scenario_id
    raise SystemExit(f"no scenario is registered as {env_id!r}")


def _best_evaluation(folder: Path) -> dict:
    path = folder / "best" / "evaluation.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"cannot read {path}: {exc}") from None


def summarize(folders: list[Path], best: bool = False) -> list[dict]:
    """One row per run folder: the strict-protocol episode of its final (or best) model.

    ``steps`` is the step count of the model scored (the best checkpoint's with ``best``);
    ``seconds`` the wall time spent training the whole run (``training_time.txt``).
    """
    from agents.config import read_run_config
    from agents.ppo import PPOPolicy
    from agents.train import read_training_time
    from baselines.evaluate import fuel_optimal_floor
    from baselines.harness import run_episode

    rows = []
    for folder in folders:
        config = read_run_config(folder)
        scenario_id = _scenario_id(config["env_id"])
        if isinstance(SCENARIOS[scenario_id], ScenarioFamily):
            # A family's run is scored here on its checkpoint evaluations' task, the member of
            # reset(seed=0) (its held-out test split: orbit-env evaluate --family ID --model RUN).
            from agents.ppo import read_run
            from agents.train import EvaluationTask

            flown = EvaluationTask.for_run(config["env_id"], config, read_run(folder)[1]).scenario
            policy = PPOPolicy.from_run_folder(folder, flown, best=best)
            # A training member's floor is solved here (~5 s); a floor-aided policy has just solved
            # it for its plan, which this reads instead of solving again.
            from baselines.floor_plan import floor_plan

            floor = floor_plan(flown).delta_v
        else:
            # The id, not the Scenario: the policy flies it at the step it was trained on.
            policy = PPOPolicy.from_run_folder(folder, scenario_id, best=best)
            floor = fuel_optimal_floor(SCENARIOS[scenario_id])
        result = run_episode(policy, policy.scenario)
        steps, seconds = read_training_time(folder)
        if best:
            evaluation = _best_evaluation(folder)
            steps = int(evaluation["num_timesteps"])
        rows.append({
            "run": folder.name, "seed": config.get("seed"), "delta_v_km_s": result.delta_v_km_s,
            "ratio_to_floor": result.delta_v_km_s / floor if floor else None,
            "position_km": result.terminal_error["position_km"],
            "velocity_m_s": 1000.0 * result.terminal_error["velocity_km_s"],
            "success": result.success, "steps": steps, "seconds": seconds,
        })
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| seed | ΔV km/s | ÷ floor | position error | velocity error | success | steps | wall time |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        ratio = f"{row['ratio_to_floor']:.4f}" if row["ratio_to_floor"] else "—"
        lines.append(f"| {row['seed']} | {row['delta_v_km_s']:.6f} | {ratio} | {row['position_km']:.3f} km | "
                     f"{row['velocity_m_s']:.3f} m/s | {'yes' if row['success'] else 'no'} | "
                     f"{row['steps']:,} | {row['seconds']:.0f} s |")
    dv = [row["delta_v_km_s"] for row in rows]
    wins = sum(row["success"] for row in rows)
    if len(dv) > 1:
        lines.append(f"\nΔV over {len(rows)} runs: {statistics.mean(dv):.6f} ± {statistics.stdev(dv):.6f} km/s "
                     f"(mean ± sample standard deviation); success {wins}/{len(rows)}.")
    else:  # one run has no spread to report
        lines.append(f"\nOne run: ΔV {dv[0]:.6f} km/s; success {wins}/1.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.report", description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", type=Path, help="train.py run folders (--log-dir)")
    parser.add_argument("--best", action="store_true", help="score each run's best/ model instead of its final one")
    parser.add_argument("--plots", type=Path, metavar="DIR",
                        help="also write learning curves over the runs (held-out success and ΔV ÷ floor against "
                             "steps and wall clock, mean, IQM and 95%% bootstrap interval) into DIR; each run needs "
                             "its heldout.csv (python -m agents.heldout RUN)")
    args = parser.parse_args(argv)
    from agents.config import ConfigError
    from agents.curves import CurvesError
    from agents.errors import ModelLoadError

    if args.plots is not None and importlib.util.find_spec("matplotlib") is None:
        parser.error("--plots needs matplotlib (pip install 'orbit-env[plots]')")
    try:
        rows = summarize(args.folders, best=args.best)
        print(markdown(rows))
        if args.plots is not None:
            for path in learning_curves(args.folders, args.plots):
                print(f"wrote {path}")
    except (ConfigError, ModelLoadError, CurvesError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    return 0


def learning_curves(folders: list[Path], plots: Path) -> list[Path]:
    """The curves of :mod:`agents.curves` for run folders of one registered scenario."""
    from agents.config import read_run_config
    from agents.curves import CurvesError, plot, read_run_curve
    from baselines.evaluate import fuel_optimal_floor

    env_ids = {read_run_config(folder)["env_id"] for folder in folders}
    if len(env_ids) != 1:
        raise CurvesError(f"curves over runs of one task; these trained on {sorted(env_ids)}")
    scenario_id = _scenario_id(env_ids.pop())
    if isinstance(SCENARIOS[scenario_id], ScenarioFamily):
        raise CurvesError(f"{scenario_id} is a family: curves over its members are not made yet (a single scenario's runs)")
    floor = fuel_optimal_floor(SCENARIOS[scenario_id])
    return plot([read_run_curve(folder) for folder in folders], floor, scenario_id, plots)


if __name__ == "__main__":
    raise SystemExit(main())
