"""Learning curves over seeds (agents/curves.py): the statistics on known samples, and the figures
from run folders' held-out scores (agents.report --plots)."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.curves import CurvesError, aggregate, bootstrap_interval, interquartile_mean, read_run_curve
from agents.report import learning_curves, main

SHIPPED_GEO = Path(__file__).resolve().parents[1] / "agents" / "models" / "orbit_env__PaperGEO-v0"


def test_the_interquartile_mean_is_the_mean_of_the_middle_half():
    assert interquartile_mean(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # 3, 4, 5, 6
    # Five values: the middle half spans 1.25..3.75 of the order statistics (fractional weights).
    assert interquartile_mean([1.0, 2.0, 3.0, 4.0, 100.0]) == pytest.approx(3.0)
    assert interquartile_mean([7.0]) == 7.0


def test_the_bootstrap_interval_covers_the_mean_as_the_normal_theory_says():
    rng = np.random.default_rng(0)
    sample = rng.normal(10.0, 2.0, size=400)
    low, high = bootstrap_interval(sample, rng=np.random.default_rng(1))
    half = 1.96 * sample.std(ddof=1) / np.sqrt(sample.size)
    assert low < sample.mean() < high
    assert (high - low) / 2 == pytest.approx(half, rel=0.15)
    # Identical runs: no spread between runs, so no interval (values) ...
    assert bootstrap_interval(np.full(5, 0.3), rng=np.random.default_rng(2)) == (0.3, 0.3)
    # ... but success rates over 20 episodes each still carry their binomial noise (stratified).
    low, high = bootstrap_interval(np.full(5, 0.5), np.full(5, 20), rng=np.random.default_rng(3))
    assert low < 0.5 < high and 0.1 < high - low < 0.35


def _run_folder(tmp_path: Path, name: str, success: list[float], seed: int) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    shutil.copy(SHIPPED_GEO / "config.yml", folder / "config.yml")
    (folder / "training_time.txt").write_text(f"{100000 * len(success)} steps, {60.0 * len(success)} s in total\n")
    with open(folder / "heldout.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["num_timesteps", "model", "episodes", "success_rate", "mean_delta_v_km_s",
                         "median_delta_v_km_s", "mean_miss"])
        for k, rate in enumerate(success, start=1):
            writer.writerow([100000 * k, f"checkpoints/step_{100000 * k}.zip", 20, rate, 1.40 - 0.01 * k + 0.001 * seed,
                             1.40, 1.0])
    return folder


def test_the_curves_of_three_runs_are_written_with_their_statistics(tmp_path):
    folders = [_run_folder(tmp_path, f"seed{s}", [0.0, 0.2 * s, 0.5, 1.0], s) for s in range(3)]
    curves = [read_run_curve(folder) for folder in folders]
    stats = aggregate(curves, floor_km_s=1.368089)
    np.testing.assert_array_equal(stats["steps"], [100000, 200000, 300000, 400000])
    assert stats["success_mean"][1] == pytest.approx(0.2)
    assert stats["seconds"][-1] == pytest.approx(240.0)  # training time shared out by steps
    assert np.all(stats["success_low"] <= stats["success_mean"]) and np.all(stats["success_mean"] <= stats["success_high"])
    paths = learning_curves(folders, tmp_path / "plots")
    assert [p.name for p in paths] == ["paper-geo-curves-steps.png", "paper-geo-curves-wall.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_a_run_without_held_out_scores_is_refused_with_the_command_that_makes_them(tmp_path):
    folder = _run_folder(tmp_path, "seed0", [0.5], 0)
    (folder / "heldout.csv").unlink()
    with pytest.raises(CurvesError, match="python -m agents.heldout"):
        read_run_curve(folder)


def test_the_report_command_draws_the_shipped_run_s_curve(tmp_path, capsys):
    # The shipped paper-geo model folder is a run folder with its held-out scores.
    assert main([str(SHIPPED_GEO), "--plots", str(tmp_path)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "paper-geo-curves-steps.png").is_file()


def test_the_curves_command_needs_only_the_score_files(tmp_path, capsys):
    from agents.curves import main as curves_main

    folders = [_run_folder(tmp_path, f"seed{s}", [0.0, 0.5, 1.0], s) for s in range(2)]
    assert curves_main([*map(str, folders), "--plots", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "paper-geo-curves-wall.png").is_file()
    with pytest.raises(SystemExit) as caught:
        curves_main([str(tmp_path / "missing"), "--plots", str(tmp_path / "out")])
    assert caught.value.code == 2
