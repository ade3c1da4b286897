"""Seed and hyperparameter sweeps of ``train.py`` as Ray Tune trials, each an ordinary run folder.

``python train.py --env ID --seeds 0-4 [--sweep KEY=V1,V2 ...] --log-dir DIR`` trains one trial
per (seed, grid point): the run folder ``DIR/seed<k>/`` (``DIR/<key>-<value>_.../seed<k>/`` with a
grid), trained by :func:`agents.train.run_training` exactly as ``train.py --seed k --log-dir
DIR/seed<k>`` would (checkpoints, evaluations, ``best/``, resume). Tune only schedules the trials;
their state lives in the run folders. Beside them:

* ``sweep.yml``: the sweep (env, seeds, grid, the other options), what ``--resume`` continues;
* ``logs/<trial>.log``: each trial's own output;
* ``report.md``: at the end, the seed table of every grid point (:mod:`agents.report`), final and
  ``best/`` models, and the sweep's wall time beside the sum of its runs' training times.

``--resume`` keeps finished trials, resumes the others from their last checkpoint and starts again
those that had none. Each trial holds ``--cpus-per-trial`` CPUs and ``--torch-threads`` torch
threads, so trials do not oversubscribe the cores; Ray runs as many at once as the CPUs allow.
Locally Ray starts in-process on this machine's cores; ``--ray-address`` (or ``RAY_ADDRESS``)
attaches to a running cluster (every node needs this package installed and the run folder on a
shared file system).
"""

from __future__ import annotations

import argparse
import contextlib
import re
import shlex
import shutil
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import ConfigError, apply_overrides, load_config

SWEEP_FILE = "sweep.yml"
REPORT_FILE = "report.md"
LOG_FOLDER = "logs"
#: The sweep's wall time summed over the invocations that ran trials and ended (a killed one is not counted).
WALL_TIME_FILE = "wall_time.txt"
_WALL_TIME_LINE = re.compile(r"(\d+(?:\.\d+)?) s over (\d+) invocations?\n?")
#: The options a sweep records and ``--resume`` keeps (the trials' own resume rules apply inside).
RECORDED = ("env", "seeds", "sweep", "hyperparams", "config", "timesteps", "n_envs", "checkpoint_freq",
            "torch_threads", "cpus_per_trial")


#: Most trials one sweep may hold (a typo such as --seeds 0-99999 is refused, not scheduled).
MAX_TRIALS = 1000


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,2,7"`` -> [0, 2, 7]; ranges and lists mix (``"0-2,5"``)."""
    seeds: list[int] = []
    for part in str(text).split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not match:
            raise ConfigError(f"--seeds: {text!r} is not a list of seeds such as 0-4 or 0,2,7 (whole numbers >= 0)")
        low = int(match.group(1))
        high = int(match.group(2)) if match.group(2) is not None else low
        if high < low:
            raise ConfigError(f"--seeds: the range {part.strip()!r} runs backwards; write {high}-{low}")
        if high - low + 1 + len(seeds) > MAX_TRIALS:
            raise ConfigError(f"--seeds: {text!r} names more than {MAX_TRIALS} seeds")
        seeds.extend(range(low, high + 1))
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds: {text!r} names a seed twice")
    return seeds


def _split_values(values: str) -> list[str]:
    """Split ``1e-4,3e-4`` or ``[64,64],[128,128]`` at the commas outside brackets."""
    parts, depth, start = [], 0, 0
    for index, char in enumerate(values):
        depth += char in "[{(" and 1 or 0
        depth -= char in "]})" and 1 or 0
        if char == "," and depth == 0:
            parts.append(values[start:index])
            start = index + 1
    parts.append(values[start:])
    return [part.strip() for part in parts]


def parse_grid(items: list[str]) -> list[tuple[str, list[str]]]:
    """``["learning_rate=1e-4,3e-4", "n_envs=256,512"]`` -> [(key, [value texts]), ...]."""
    from agents.config import allowed_keys

    grid: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        texts = _split_values(values)
        if not sep or not key or not all(texts):
            raise ConfigError(f"--sweep: {item!r} is not of the form key=value1,value2,...")
        if key in (k for k, _ in grid):
            raise ConfigError(f"--sweep: {key} is given twice")
        if key in ("seed", "n_timesteps"):
            raise ConfigError(f"--sweep: {key} is not swept: use --seeds / --timesteps")
        if key not in allowed_keys():
            raise ConfigError(f"--sweep: unknown hyperparameter {key!r}; allowed: {sorted(allowed_keys())}")
        if len({point_folder(((key, text),)) for text in texts}) != len(texts):
            raise ConfigError(f"--sweep: {item!r} names a value twice (or two values with one folder name)")
        grid.append((key, texts))
    if len(grid_points(grid)) > MAX_TRIALS:
        raise ConfigError(f"--sweep: the grid has more than {MAX_TRIALS} points")
    return grid


def grid_points(grid: list[tuple[str, list[str]]]) -> list[tuple[tuple[str, str], ...]]:
    """Every combination of the grid's values, the first key varying slowest (one empty point if none)."""
    points: list[tuple[tuple[str, str], ...]] = [()]
    for key, values in grid:
        points = [point + ((key, value),) for point in points for value in values]
    return points


def point_folder(point: tuple[tuple[str, str], ...]) -> str:
    """The folder name of a grid point: ``learning_rate-1e-4_n_envs-256`` ("" for no grid)."""
    return "_".join(f"{key}-{re.sub(r'[^A-Za-z0-9.+-]', '', value)}" for key, value in point)


@dataclass
class Trial:
    """One (grid point, seed) of a sweep and its run folder."""

    seed: int
    point: tuple[tuple[str, str], ...]
    run_dir: Path

    @property
    def name(self) -> str:
        return "/".join(p for p in (point_folder(self.point), f"seed{self.seed}") if p)

    def overrides(self, base: list[str]) -> list[str]:
        return [*base, *(f"{key}={value}" for key, value in self.point)]


def trial_status(trial: Trial, n_timesteps: int) -> str:
    """``done`` (a final model at the planned steps), ``partial`` (a checkpoint to resume) or ``new``."""
    from agents.train import latest_checkpoint

    manifest = latest_checkpoint(trial.run_dir) if trial.run_dir.is_dir() else None
    if manifest is None:
        return "new"
    if (trial.run_dir / "model.zip").is_file() and int(manifest["num_timesteps"]) >= n_timesteps:
        return "done"
    return "partial"


@dataclass
class SweepPlan:
    """A checked sweep: its folder, the recorded options, the trials and what each needs."""

    log_dir: Path
    options: dict[str, Any]
    trials: list[Trial]
    n_timesteps: int
    status: dict[str, str]
    command: str
    ray_address: str | None = None


def _options(args: argparse.Namespace) -> dict[str, Any]:
    options = {key: getattr(args, key) for key in RECORDED}
    options["config"] = _absolute(options["config"])
    return options


def _absolute(path: str | None) -> str | None:
    """A ``--config`` path made absolute: Ray runs each trial in a working directory of its own."""
    return None if path is None else str(Path(path).resolve())


#: Defaults of the recorded options that a resume may change (train.py's own defaults).
_DEFAULTS = {"torch_threads": 1, "cpus_per_trial": 1}


def read_sweep_record(log_dir: Path) -> dict[str, Any]:
    """A sweep folder's ``sweep.yml``, checked (a hand edit that breaks it is a :class:`ConfigError`)."""
    import yaml

    path = log_dir / SWEEP_FILE
    if not path.is_file():
        raise ConfigError(f"--resume: no {SWEEP_FILE} in {log_dir}: it is not a sweep folder (train.py "
                          "--log-dir DIR --resume without --seeds resumes a single run)")
    try:
        record = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, OSError) as exc:
        raise ConfigError(f"{path}: cannot be read: {' '.join(str(exc).split())}") from None
    if not isinstance(record, dict) or set(record) != set(RECORDED):
        raise ConfigError(f"{path}: must be a mapping of exactly {list(RECORDED)} (as train.py wrote it)")
    kinds = {"env": (str,), "seeds": (str,), "sweep": (list, type(None)), "hyperparams": (list,),
             "config": (str, type(None)), "timesteps": (int, type(None)), "n_envs": (int, type(None)),
             "checkpoint_freq": (int, type(None)), "torch_threads": (int,), "cpus_per_trial": (int,)}
    for key, allowed in kinds.items():
        value = record[key]
        if not isinstance(value, allowed) or isinstance(value, bool) or (
                isinstance(value, list) and not all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{path}: {key} must be {' or '.join(t.__name__ for t in allowed)}, got {value!r}")
        if isinstance(value, int) and value < 1:
            raise ConfigError(f"{path}: {key} must be >= 1, got {value!r}")
    return record


def plan_sweep(args: argparse.Namespace) -> SweepPlan:
    """Check a sweep's command line (or the recorded sweep on ``--resume``) and every trial's plan.

    No Ray, torch or SB3 import: every mistake shows before anything starts.
    """
    from agents.train import RESUME_CHANGEABLE, check_env_id

    log_dir = Path(args.log_dir)
    if args.resume:
        recorded = read_sweep_record(log_dir)
        for key in ("env", "seeds", "sweep", "n_envs", "config"):
            given, kept = getattr(args, key), recorded.get(key)
            if key == "config":  # (a sweep recorded before paths were made absolute kept the relative one)
                given, kept = _absolute(given), _absolute(kept)
            if given not in (None, []) and given != kept:
                raise ConfigError(f"--resume: the sweep in {log_dir} was started with --{key.replace('_', '-')} "
                                  f"{recorded.get(key)!r}, not {given!r}; a resumed sweep keeps its trials")
        swept = {key for key, _ in parse_grid(list(recorded["sweep"] or []))}
        for item in args.hyperparams:
            key = item.partition("=")[0].strip()
            if key in swept or key not in RESUME_CHANGEABLE:
                why = "it is swept" if key in swept else f"a resumed run may change only {', '.join(RESUME_CHANGEABLE)}"
                raise ConfigError(f"--resume --hyperparams {item!r}: {why}")
        options = {**recorded, "config": _absolute(recorded.get("config"))}
        # What a resumed run may change passes through to each trial; resources may change too.
        for key in ("timesteps", "checkpoint_freq"):
            if getattr(args, key) is not None:
                options[key] = getattr(args, key)
        for key in ("torch_threads", "cpus_per_trial"):
            if getattr(args, key) != _DEFAULTS[key]:
                options[key] = getattr(args, key)
        options["hyperparams"] = [*recorded["hyperparams"], *args.hyperparams]
    else:
        if args.env is None:
            raise ConfigError("--env is required for a new sweep (--resume takes the sweep's own)")
        if log_dir.exists() and (not log_dir.is_dir() or any(log_dir.iterdir())):
            raise ConfigError(f"the sweep folder {log_dir} is not empty (or is a file); --resume continues the "
                              "sweep in it, or pick another --log-dir")
        options = _options(args)
    check_env_id(options["env"])
    if options["seeds"] is None:
        options["seeds"] = "0"  # --sweep alone: the grid at seed 0
    seeds = parse_seeds(options["seeds"])
    grid = parse_grid(list(options["sweep"] or []))
    for key, _ in grid:
        if key == "n_envs" and options["n_envs"] is not None:
            raise ConfigError("--sweep n_envs=... and --n-envs both set the number of copies; give one")
    base = load_config(options["env"], options["config"])
    trials = []
    for point in grid_points(grid):
        # Each grid point's hyperparameters checked now, not when its trial starts.
        apply_overrides(base, [*options["hyperparams"], *(f"{k}={v}" for k, v in point)])
        for seed in seeds:
            folder = log_dir.joinpath(*(p for p in (point_folder(point),) if p), f"seed{seed}")
            trials.append(Trial(seed, point, folder))
    n_timesteps = options["timesteps"] or apply_overrides(base, options["hyperparams"]).get("n_timesteps")
    if n_timesteps is None:
        raise ConfigError("no n_timesteps: give --timesteps or set n_timesteps in the hyperparameters")
    n_timesteps = int(n_timesteps)
    status = {trial.name: trial_status(trial, n_timesteps) for trial in trials}
    command = shlex.join([sys.executable, *sys.argv])
    return SweepPlan(log_dir, options, trials, n_timesteps, status, command, getattr(args, "ray_address", None))


def trial_arguments(plan: SweepPlan, trial: Trial) -> argparse.Namespace:
    """The ``train.py`` arguments of one trial (a resume when it has a checkpoint)."""
    options = plan.options
    resume = plan.status[trial.name] != "new"
    # The grid point's values last, on a resume too: they are the trial's own (unchanged) values.
    return argparse.Namespace(
        env=options["env"], seed=trial.seed, log_dir=str(trial.run_dir.resolve()), resume=resume,
        timesteps=options["timesteps"], n_envs=options["n_envs"], config=options["config"],
        hyperparams=trial.overrides(list(options["hyperparams"])),
        checkpoint_freq=options["checkpoint_freq"], torch_threads=options["torch_threads"], no_progress_bar=True,
    )


def train_trial(tune_config: dict[str, Any]) -> None:
    """The Tune trainable: train (or resume) one trial's run folder, its output into its log."""
    from ray import tune

    from agents.train import plan_run, read_training_time, run_training

    spec = tune_config["trial"]
    args = argparse.Namespace(**spec["args"])
    log = Path(spec["log"])
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as fh, contextlib.redirect_stdout(fh), contextlib.redirect_stderr(fh):
        print(f"== {time.strftime('%Y-%m-%d %H:%M:%S')} {'resume' if args.resume else 'start'} {args.log_dir}",
              flush=True)
        try:
            plan = plan_run(args)
            plan.command = spec["command"]
            run_training(plan)
        except BaseException:
            traceback.print_exc(file=fh)  # the console says "see the log": the reason is here
            raise
    run_dir = Path(args.log_dir)
    steps, seconds = read_training_time(run_dir)
    tune.report({"num_timesteps": steps, "training_seconds": seconds, **last_evaluation(run_dir)})


def last_evaluation(run_dir: Path) -> dict[str, Any]:
    """The last row of a run's ``evaluations.csv`` (ΔV, errors, success), or {} without one."""
    import csv

    path = run_dir / "evaluations.csv"
    if not path.is_file():
        return {}
    rows = list(csv.DictReader(path.open()))
    if not rows:
        return {}
    row = rows[-1]
    return {"delta_v_km_s": float(row["delta_v_km_s"]), "position_km": float(row["position_km"]),
            "velocity_km_s": float(row["velocity_km_s"]), "success": row["success"] in ("True", "true", "1")}


def _clear_unstarted(trial: Trial) -> None:
    """Remove what a trial killed before its first checkpoint left (config, command, logs): nothing learned."""
    if trial.run_dir.is_dir():
        shutil.rmtree(trial.run_dir)


def run_sweep(plan: SweepPlan) -> int:
    """Run the plan's unfinished trials on Ray Tune, then write and print the report; exit status."""
    import os

    import yaml

    # Tune's own console output (a configuration box, result tables) off: one line per trial instead.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    from ray import tune

    from agents.train import EXIT_INTERRUPTED, _atomic_write_text
    from baselines.parallel import RaySession

    plan.log_dir.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(plan.log_dir / SWEEP_FILE, yaml.safe_dump(plan.options, sort_keys=False))
    todo = [t for t in plan.trials if plan.status[t.name] != "done"]
    for trial in plan.trials:
        if plan.status[trial.name] == "done":
            print(f"{trial.name}: finished before, kept ({trial.run_dir})", flush=True)
        elif plan.status[trial.name] == "new":
            _clear_unstarted(trial)
    started = time.perf_counter()
    failed: list[str] = []
    if todo:
        specs = [{"args": vars(trial_arguments(plan, t)), "name": t.name, "command": f"{plan.command}  # trial {t.name}",
                  "log": str((plan.log_dir / LOG_FOLDER / f"{t.name.replace('/', '__')}.log").resolve())}
                 for t in todo]
        by_name = {spec["name"]: spec for spec in specs}

        ended: list[str] = []

        class OneLinePerTrial(tune.Callback):
            def on_trial_complete(self, iteration, trials, trial, **info):
                ended.append(trial.config["trial"]["name"])
                result = trial.last_result or {}
                name = trial.config["trial"]["name"]
                dv = result.get("delta_v_km_s")
                outcome = (f"ΔV {dv:.6f} km/s, {result.get('position_km', float('nan')):.3f} km / "
                           f"{1e3 * result.get('velocity_km_s', float('nan')):.3f} m/s, "
                           f"success {'yes' if result.get('success') else 'no'}") if dv is not None else "no evaluation"
                print(f"[{len(ended)}/{len(todo)}] {name}: {result.get('num_timesteps', 0):,} steps in "
                      f"{result.get('training_seconds', 0.0):.0f} s, {outcome}", flush=True)

            def on_trial_error(self, iteration, trials, trial, **info):
                name = trial.config["trial"]["name"]
                failed.append(name)
                ended.append(name)
                print(f"[{len(ended)}/{len(todo)}] {name}: FAILED; see {by_name[name]['log']}", flush=True)

        cpus = int(plan.options["cpus_per_trial"])
        print(f"sweep of {len(plan.trials)} trials ({len(todo)} to run) on Ray, {cpus} CPU(s) and "
              f"{plan.options['torch_threads']} torch thread(s) each; folder {plan.log_dir}", flush=True)
        with RaySession(address=plan.ray_address):
            tuner = tune.Tuner(
                tune.with_resources(train_trial, {"cpu": cpus}),
                param_space={"trial": tune.grid_search(specs)},
                run_config=tune.RunConfig(
                    name=time.strftime("run-%Y%m%d-%H%M%S"),
                    storage_path=str((plan.log_dir / ".tune").resolve()), verbose=0,
                    callbacks=[OneLinePerTrial()], failure_config=tune.FailureConfig(max_failures=0)),
            )
            tuner.fit()
    wall = time.perf_counter() - started
    if todo:
        total, invocations = read_sweep_wall_time(plan.log_dir)
        _atomic_write_text(plan.log_dir / WALL_TIME_FILE, f"{total + wall:.1f} s over {invocations + 1} "
                           f"invocation{'s' if invocations else ''}\n")
    unfinished = [t.name for t in todo if trial_status(t, plan.n_timesteps) != "done" and t.name not in failed]
    report = sweep_report(plan, wall)
    _atomic_write_text(plan.log_dir / REPORT_FILE, report)
    print(report)
    print(f"wrote {plan.log_dir / REPORT_FILE}")
    if failed:
        print(f"train.py: {len(failed)} trial(s) failed: {', '.join(failed)}; python train.py --log-dir "
              f"{plan.log_dir} --resume runs them again", file=sys.stderr)
        return 1
    if unfinished:
        # Tune turns Ctrl-C into a stop of every trial and returns: not a success.
        print(f"train.py: sweep stopped with {len(unfinished)} trial(s) unfinished ({', '.join(unfinished)}); "
              f"continue with python train.py --log-dir {plan.log_dir} --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def read_sweep_wall_time(log_dir: Path) -> tuple[float, int]:
    """(seconds, invocations) recorded in the sweep folder's wall-time file; (0, 0) without one."""
    path = Path(log_dir) / WALL_TIME_FILE
    if not path.is_file():
        return 0.0, 0
    match = _WALL_TIME_LINE.fullmatch(path.read_text())
    if match is None:
        raise ConfigError(f"{path}: expected one line 'SECONDS s over N invocations', got {path.read_text()!r}")
    return float(match.group(1)), int(match.group(2))


def sweep_report(plan: SweepPlan, wall_seconds: float) -> str:
    """The Markdown report: per grid point, the seed tables of the final and ``best/`` models."""
    from agents.report import markdown, summarize

    lines = [f"# Sweep {plan.log_dir.name}: {plan.options['env']}, seeds {plan.options['seeds']}", "",
             f"Command: `{plan.command}`", ""]
    finished = [t for t in plan.trials if trial_status(t, plan.n_timesteps) == "done"]
    training = 0.0
    for point in grid_points(parse_grid(list(plan.options["sweep"] or []))):
        trials = [t for t in finished if t.point == point]
        title = ", ".join(f"{k} = {v}" for k, v in point) or "the recipe as configured"
        lines += [f"## {title}", ""]
        if not trials:
            lines += ["No trial of this point has finished.", ""]
            continue
        folders = [t.run_dir for t in trials]
        rows = summarize(folders)
        training += sum(row["seconds"] for row in rows)
        lines += ["Final models:", "", markdown(rows), ""]
        if all((folder / "best" / "evaluation.json").is_file() for folder in folders):
            lines += ["`best/` models:", "", markdown(summarize(folders, best=True)), ""]
    missing = len(plan.trials) - len(finished)
    total, invocations = read_sweep_wall_time(plan.log_dir)
    if invocations == 0:  # nothing recorded (every earlier invocation was killed)
        wall = f"This invocation's wall time: {wall_seconds:.0f} s"
    else:
        wall = f"The sweep's wall time: {total:.0f} s over {invocations} invocation{'s' if invocations > 1 else ''}"
        if invocations > 1 and wall_seconds >= 1.0:
            wall += f" (this one {wall_seconds:.0f} s)"
    lines.append(f"{len(finished)} of {len(plan.trials)} trials finished{f' ({missing} not)' if missing else ''}. "
                 f"{wall}; the finished runs' training times sum to {training:.0f} s (what running them one after "
                 f"another would take).")
    return "\n".join(lines) + "\n"
