"""Checkpoint selection that does not peek: every checkpoint of a run scored on held-out starts.

The scored episode of a paper scenario is its nominal start. A run's checkpoints are chosen here
on other episodes: ``episodes`` starts drawn around the nominal one from :data:`START_SPREAD`
(seeded, the same draws for every checkpoint of every run), each flown deterministically through
the evaluation harness from that start (``reset(options={"initial_state": ...})``: the same
target, t_f and thrust bound). The best checkpoint has the highest success rate over them, then
the lowest mean delta-V (where none succeeds, the smallest mean miss); its nominal episode is reported beside that held-out figure, never used
to choose it.

    python -m agents.heldout runs/leo-seed0 [runs/leo-seed1 ...] [--episodes 20] [--seed 2026]

writes ``RUN/heldout.csv`` (one row per checkpoint) and ``RUN/heldout_selected.json`` and prints a
table. Units: km, s, rad, km/s.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import numpy as np

#: Half-widths of the uniform spread of the held-out starts around the nominal one: radius (km),
#: polar angle (rad; 2e-4 rad is ~1.4 km along track in LEO, 8 km at GEO), radial and
#: circumferential velocity (km/s). Each a few tolerances (1 km, 1 m/s), so each start is a
#: different episode of the same problem, well inside what the thrust bound can absorb. A scenario
#: whose reference is the final orbit (the apogee kick) keeps its start radius: that reference
#: passes through the start.
START_SPREAD = (2.0, 2e-4, 0.002, 0.002)
#: The default number of held-out episodes and the seed of their draws.
EPISODES = 20
SEED = 2026


class HeldOutError(ValueError):
    """A run folder or option the selection cannot use; the message names it and what is allowed."""


def held_out_starts(scenario, episodes: int = EPISODES, seed: int = SEED) -> np.ndarray:
    """``episodes`` polar start states (n, 4) around ``scenario``'s initial state (:data:`START_SPREAD`)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= 1000:
        raise HeldOutError(f"episodes must be an integer in [1, 1000], got {episodes!r}")
    rng = np.random.default_rng(seed)
    r, theta, r_dot, theta_dot = scenario.initial_state
    spread = np.array(START_SPREAD)
    offsets = rng.uniform(-1.0, 1.0, size=(episodes, 4)) * spread
    if getattr(scenario, "reference", None) == "final_orbit":
        # Its reference is the final orbit through the start, which needs the target's radius.
        offsets[:, 0] = 0.0
    starts = np.empty((episodes, 4))
    starts[:, 0] = r + offsets[:, 0]
    starts[:, 1] = theta + offsets[:, 1]
    starts[:, 2] = r_dot + offsets[:, 2]
    # The circumferential velocity r * theta_dot moved by its offset, at the new radius.
    starts[:, 3] = (r * theta_dot + offsets[:, 3]) / starts[:, 0]
    return starts


def score(policy, scenario, starts: np.ndarray) -> dict:
    """Fly ``policy`` from each start (deterministic); success rate, mean and median delta-V (km/s)."""
    from baselines.harness import run_episode
    from orbit_env.scenarios import terminal_penalty

    results = [run_episode(policy, scenario, options={"initial_state": [float(v) for v in start]})
               for start in starts]
    delta_v = np.array([r.delta_v_t_f_km_s for r in results])
    success = np.array([bool(r.success) for r in results])
    miss = np.array([terminal_penalty(r.terminal_error["position_km"], r.terminal_error["velocity_km_s"],
                                      scenario.position_tolerance, scenario.velocity_tolerance) for r in results])
    return {"episodes": len(results), "success_rate": float(success.mean()), "mean_delta_v_km_s": float(delta_v.mean()),
            "median_delta_v_km_s": float(np.median(delta_v)), "mean_miss": float(miss.mean())}


def _better(candidate: dict, best: dict | None) -> bool:
    """The selection rule: the higher held-out success rate; at equal rates the lower mean delta-V,
    or, where none succeeds, the smaller mean miss (position / tolerance + velocity / tolerance)."""
    if best is None:
        return True
    if candidate["success_rate"] != best["success_rate"]:
        return candidate["success_rate"] > best["success_rate"]
    if candidate["success_rate"] == 0.0:
        return candidate["mean_miss"] < best["mean_miss"]
    return candidate["mean_delta_v_km_s"] < best["mean_delta_v_km_s"]


def checkpoints(run: Path) -> list[tuple[int, Path]]:
    """(steps, model path) of every checkpoint of ``run`` and its final model, by steps."""
    found = []
    for path in (run / "checkpoints").glob("step_*.zip"):
        match = re.fullmatch(r"step_(\d+)\.zip", path.name)
        if match:
            found.append((int(match.group(1)), path))
    if (run / "model.zip").is_file():
        from agents.train import read_training_time

        steps = read_training_time(run)[0]
        if steps not in {n for n, _ in found}:  # a checkpoint at the last step is the final model
            found.append((steps, run))
    if not found:
        raise HeldOutError(f"{str(run)!r} has no checkpoints and no model.zip: not a train.py run folder with a model")
    return sorted(found, key=lambda item: (item[0], item[1] == run))


def select(run: str | Path, *, episodes: int = EPISODES, seed: int = SEED, progress: bool = True) -> dict:
    """Score every checkpoint of ``run`` on held-out starts; write ``heldout.csv`` and
    ``heldout_selected.json``; return the selected row (with its nominal episode beside it)."""
    from agents.ppo import PPOPolicy, read_run
    from baselines.harness import run_episode

    run = Path(run)
    if not (run / "config.yml").is_file():
        raise HeldOutError(f"{str(run)!r} is not a train.py run folder (no config.yml)")
    trained_on = read_run(run)[1]
    if trained_on.kind != "scenario":
        raise HeldOutError(f"{str(run)!r} was trained on a family: its held-out episodes are the family's test split "
                           "(orbit-env evaluate --family ... --split test)")
    from orbit_env import SCENARIOS

    scenario = SCENARIOS[trained_on.name].replace(control_step=trained_on.control_step)
    starts = held_out_starts(scenario, episodes, seed)
    rows, best = [], None
    items = checkpoints(run)
    if progress:
        from tqdm.auto import tqdm

        items = tqdm(items, desc=f"held-out starts for {run.name}", unit="checkpoint")
    for steps, path in items:
        policy = PPOPolicy.from_path(path, scenario)
        row = {"num_timesteps": steps, "model": str(path), **score(policy, scenario, starts)}
        rows.append(row)
        if _better(row, best):
            best = row
    nominal = run_episode(PPOPolicy.from_path(best["model"], scenario), scenario)
    selected = {**best, "seed": seed, "start_spread": list(START_SPREAD),
                "nominal": {"delta_v_km_s": nominal.delta_v_t_f_km_s, "success": bool(nominal.success),
                            "position_km": nominal.terminal_error["position_km"],
                            "velocity_km_s": nominal.terminal_error["velocity_km_s"]}}
    with open(run / "heldout.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (run / "heldout_selected.json").write_text(json.dumps(selected, indent=2) + "\n")
    return selected


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.heldout", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="train.py run folders (trained on one scenario)")
    parser.add_argument("--episodes", type=int, default=EPISODES, help=f"held-out starts (default {EPISODES})")
    parser.add_argument("--seed", type=int, default=SEED, help=f"seed of their draws (default {SEED})")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= 1000:
        parser.error(f"--episodes must be in [1, 1000], got {args.episodes}")
    print("| run | selected steps | held-out success | held-out mean ΔV km/s | nominal ΔV km/s | nominal success |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        try:
            chosen = select(run, episodes=args.episodes, seed=args.seed)
        except HeldOutError as exc:
            parser.error(str(exc))
        nominal = chosen["nominal"]
        print(f"| {run} | {chosen['num_timesteps']:,} | {chosen['success_rate']:.0%} | {chosen['mean_delta_v_km_s']:.6f} "
              f"| {nominal['delta_v_km_s']:.6f} | {'yes' if nominal['success'] else 'no'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
