"""Learning curves over seeds, with intervals: held-out success and delta-V against steps and wall clock.

Each run folder's ``heldout.csv`` (``python -m agents.heldout RUN``: every checkpoint flown from the
same 20 held-out starts, none of them the scored nominal episode) gives, per checkpoint, the
held-out success rate and mean delta-V. Over the runs (seeds), at each checkpoint step they share:
the mean and the interquartile mean (IQM: the mean of the middle half, Agarwal et al., "Deep RL at
the edge of the statistical precipice", NeurIPS 2021), with a 95 % bootstrap interval of the mean
(resampling runs, and within each run its episodes' successes: a stratified bootstrap). delta-V
is shown divided by the nominal scenario's floor. Wall clock per checkpoint is the run's training
time (``training_time.txt``) shared out in proportion to steps, the runs' own clocks.

    python -m agents.report RUN... --plots DIR     (the seed table, then DIR/<task>-curves-{steps,wall}.png)
    python -m agents.curves RUN... --plots DIR     (the figures alone, from the score files)
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Bootstrap resamples and the interval's coverage.
RESAMPLES = 2000
COVERAGE = 0.95


class CurvesError(ValueError):
    """A run folder the curves cannot use; the message names it and what to run."""


@dataclass(frozen=True)
class RunCurve:
    """One run's held-out curve: checkpoint steps, success rates, mean delta-V (km/s), episodes
    per checkpoint, and the wall time (s) at each checkpoint."""

    name: str
    steps: np.ndarray
    success: np.ndarray
    delta_v: np.ndarray
    episodes: np.ndarray
    seconds: np.ndarray


def read_run_curve(folder: Path) -> RunCurve:
    """The held-out curve of ``folder`` from its heldout.csv and training_time.txt."""
    from agents.train import read_training_time

    path = Path(folder) / "heldout.csv"
    if not path.is_file():
        raise CurvesError(f"{folder}: no heldout.csv; score its checkpoints first: python -m agents.heldout {folder}")
    with open(path, newline="") as fh:
        rows = sorted(csv.DictReader(fh), key=lambda row: int(row["num_timesteps"]))
    if not rows:
        raise CurvesError(f"{path}: no checkpoint rows")
    steps = np.array([int(row["num_timesteps"]) for row in rows])
    total_steps, seconds = read_training_time(Path(folder))
    scale = seconds / total_steps if total_steps else 0.0
    return RunCurve(name=Path(folder).name, steps=steps,
                    success=np.array([float(row["success_rate"]) for row in rows]),
                    delta_v=np.array([float(row["mean_delta_v_km_s"]) for row in rows]),
                    episodes=np.array([int(row["episodes"]) for row in rows]), seconds=steps * scale)


def interquartile_mean(values) -> float:
    """The mean of the middle half of ``values`` (25 % trimmed each side, fractional weights at the
    cut, as scipy.stats.trim_mean would not: rliable's IQM)."""
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    if n == 0:
        return float("nan")
    low, high = 0.25 * n, 0.75 * n
    weights = np.clip(np.minimum(np.arange(1, n + 1), high) - np.maximum(np.arange(n), low), 0.0, None)
    return float(np.sum(weights * x) / np.sum(weights))


def bootstrap_interval(per_run: np.ndarray, episodes: np.ndarray | None = None, *, rng: np.random.Generator,
                       resamples: int = RESAMPLES, coverage: float = COVERAGE) -> tuple[float, float]:
    """A ``coverage`` percentile-bootstrap interval of the mean of ``per_run`` (one value per run),
    resampling the runs; where ``episodes`` is given the values are success rates, and each
    resampled run's rate is itself redrawn from its ``episodes`` Bernoulli trials (stratified)."""
    values = np.asarray(per_run, dtype=float)
    n = values.size
    picks = rng.integers(n, size=(resamples, n))
    drawn = values[picks]
    if episodes is not None:
        trials = np.asarray(episodes)[picks]
        drawn = rng.binomial(trials, np.clip(drawn, 0.0, 1.0)) / trials
    means = drawn.mean(axis=1)
    tail = 0.5 * (1.0 - coverage)
    return float(np.quantile(means, tail)), float(np.quantile(means, 1.0 - tail))


def aggregate(curves: list[RunCurve], floor_km_s: float, seed: int = 0) -> dict[str, np.ndarray]:
    """At every checkpoint step all runs share: mean, IQM and interval of the held-out success
    rate and of delta-V / floor, and the mean wall time (s)."""
    common = sorted(set.intersection(*(set(c.steps.tolist()) for c in curves)))
    if not common:
        raise CurvesError("the runs share no checkpoint step: " + ", ".join(c.name for c in curves))
    rng = np.random.default_rng(seed)
    out = {key: [] for key in ("steps", "seconds", "success_mean", "success_iqm", "success_low", "success_high",
                               "ratio_mean", "ratio_iqm", "ratio_low", "ratio_high")}
    for step in common:
        index = [int(np.flatnonzero(c.steps == step)[0]) for c in curves]
        success = np.array([c.success[i] for c, i in zip(curves, index)])
        episodes = np.array([c.episodes[i] for c, i in zip(curves, index)])
        ratio = np.array([c.delta_v[i] for c, i in zip(curves, index)]) / floor_km_s
        out["steps"].append(step)
        out["seconds"].append(float(np.mean([c.seconds[i] for c, i in zip(curves, index)])))
        for key, values, trials in (("success", success, episodes), ("ratio", ratio, None)):
            low, high = bootstrap_interval(values, trials, rng=rng)
            out[f"{key}_mean"].append(float(values.mean()))
            out[f"{key}_iqm"].append(interquartile_mean(values))
            out[f"{key}_low"].append(low)
            out[f"{key}_high"].append(high)
    return {key: np.array(value) for key, value in out.items()}


def plot(curves: list[RunCurve], floor_km_s: float, task: str, folder: Path) -> list[Path]:
    """Write ``folder/<task>-curves-steps.png`` and ``-wall.png``: success and delta-V / floor, each
    run thin, the mean bold with its 95 % interval shaded, the IQM dashed. Returns the paths."""
    from baselines.plots import pyplot, save_figure

    plt = pyplot()

    stats = aggregate(curves, floor_km_s)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for axis_name, label, scale in (("steps", "environment steps (millions)", 1e-6), ("wall", "wall clock (min)", 1 / 60)):
        figure, (top, bottom) = plt.subplots(2, 1, figsize=(7.0, 6.5), sharex=True)
        for curve in curves:
            x = (curve.steps if axis_name == "steps" else curve.seconds) * scale
            top.plot(x, 100 * curve.success, color="0.75", lw=0.8)
            bottom.plot(x, curve.delta_v / floor_km_s, color="0.75", lw=0.8)
        x = (stats["steps"] if axis_name == "steps" else stats["seconds"]) * scale
        for ax, key, factor in ((top, "success", 100.0), (bottom, "ratio", 1.0)):
            ax.fill_between(x, factor * stats[f"{key}_low"], factor * stats[f"{key}_high"], color="C0", alpha=0.25,
                            label="95 % bootstrap interval of the mean")
            ax.plot(x, factor * stats[f"{key}_mean"], color="C0", lw=2.0, label=f"mean of {len(curves)} runs")
            ax.plot(x, factor * stats[f"{key}_iqm"], color="C1", lw=1.2, ls="--", label="IQM")
        top.set_ylabel("held-out success (%)")
        bottom.set_ylabel("mean ΔV ÷ nominal floor\n(every held-out episode, misses too)")
        bottom.axhline(1.0, color="k", lw=0.6)
        bottom.set_xlabel(label)
        top.set_title(f"{task}: {len(curves)} runs, each checkpoint on {int(curves[0].episodes[0])} held-out starts")
        top.legend(loc="lower right", fontsize=8)
        written.append(save_figure(plt, figure, folder / f"{task}-curves-{axis_name}.png"))
    return written


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.curves RUN... --plots DIR``: the curves alone, from the runs' score files
    (config.yml, heldout.csv, training_time.txt; no model is flown, so archived score files do)."""
    import argparse
    import importlib.util

    parser = argparse.ArgumentParser(prog="python -m agents.curves", description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", type=Path, help="run folders of one task, each with its heldout.csv")
    parser.add_argument("--plots", type=Path, metavar="DIR", required=True, help="where to write the PNG figures")
    args = parser.parse_args(argv)
    if importlib.util.find_spec("matplotlib") is None:
        parser.error("--plots needs matplotlib (pip install 'orbit-env[plots]')")
    from agents.config import ConfigError
    from agents.report import learning_curves

    try:
        for path in learning_curves(args.folders, args.plots):
            print(f"wrote {path}")
    except (ConfigError, CurvesError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
