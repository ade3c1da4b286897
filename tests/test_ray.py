"""Ray: a seed sweep as Tune trials (killed and resumed), and parallel evaluation equal to the serial one.

Everything runs on a local Ray instance of 2 CPUs, as ``train.py`` and ``orbit-env evaluate`` start
one without ``--ray-address``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.sweep import read_sweep_wall_time
from baselines.evaluate import evaluate_family, main as evaluate_main
from baselines.monte_carlo import evaluate_perturbed
from baselines.parallel import SERIAL, ParallelError, Workers

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--env", "orbit_env/PaperGEO-v0", "--timesteps", "2048", "--n-envs", "2", "--hyperparams",
        "n_steps=256", "batch_size=256", "n_epochs=1", "checkpoint_freq=512"]


def _without_timings(document):
    """``document`` with every wall-time entry removed (the one thing a parallel run may change)."""
    if isinstance(document, dict):
        return {k: _without_timings(v) for k, v in document.items()
                if "wall_time" not in k and "seconds" not in k}
    if isinstance(document, list):
        return [_without_timings(v) for v in document]
    return document


def _train(args: list[str], **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300, **kwargs)


def test_a_killed_sweep_resumes_to_two_complete_runs_and_the_table(tmp_path):
    sweep = tmp_path / "sweep"
    # 2 CPUs a trial: on this 2-core machine the trials run one after the other, so the kill
    # lands with seed 0 finished and seed 1 part-trained.
    command = [sys.executable, str(ROOT / "train.py"), *TINY, "--seeds", "0-1", "--cpus-per-trial", "2",
               "--log-dir", str(sweep)]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    manifest = sweep / "seed1" / "checkpoints" / "latest.json"
    deadline = time.monotonic() + 240
    while not manifest.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert manifest.exists(), "the sweep never wrote seed 1's first checkpoint"
    assert (sweep / "seed0" / "model.zip").exists() and not (sweep / "seed1" / "model.zip").exists()
    seed0_model = (sweep / "seed0" / "model.zip").read_bytes()

    resumed = _train(["--log-dir", str(sweep), "--resume"])
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "seed0: finished before, kept" in resumed.stdout
    assert (sweep / "seed0" / "model.zip").read_bytes() == seed0_model
    for seed in (0, 1):
        run = sweep / f"seed{seed}"
        for name in ("model.zip", "vecnormalize.npz", "config.yml", "training_time.txt", "best/evaluation.json"):
            assert (run / name).is_file(), f"{run / name} missing"
        steps = [int(line.split(",")[0]) for line in (run / "evaluations.csv").read_text().splitlines()[1:]]
        assert steps == [512, 1024, 1536, 2048], (seed, steps)
    assert "resume" in (sweep / "logs" / "seed1.log").read_text()
    report = (sweep / "report.md").read_text()
    final_table = report.split("Final models:")[1].split("ΔV over")[0]
    assert [line.split("|")[1].strip() for line in final_table.splitlines() if line.startswith("| ") and
            line.split("|")[1].strip().isdigit()] == ["0", "1"]
    assert "2 of 2 trials finished" in report
    # The killed invocation left no wall time; the resumed one did, and the report quotes it.
    seconds, invocations = read_sweep_wall_time(sweep)
    assert invocations == 1 and seconds > 0
    assert f"The sweep's wall time: {seconds:.0f} s over 1 invocation;" in report
    again = _train(["--log-dir", str(sweep), "--resume"])  # nothing left to run: the record stands
    assert again.returncode == 0 and read_sweep_wall_time(sweep) == (seconds, invocations)
    assert f"The sweep's wall time: {seconds:.0f} s over 1 invocation;" in (sweep / "report.md").read_text()

    # A trial is the plain run of its seed: seed 0 (never interrupted) equals train.py --seed 0.
    single = tmp_path / "single0"
    plain = _train([*TINY, "--seed", "0", "--log-dir", str(single), "--no-progress-bar"])
    assert plain.returncode == 0, plain.stderr
    assert (single / "evaluations.csv").read_text() == (sweep / "seed0" / "evaluations.csv").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "4-0"], "runs backwards"),
    (["--seeds", "0,x"], "not a list of seeds"),
    (["--seeds", "0-1", "--seed", "3"], "--seed trains one run"),
    (["--seeds", "0", "--sweep", "learning_rate"], "key=value1,value2"),
    (["--seeds", "0", "--sweep", "learning_rate=-1,1e-4"], "learning_rate"),
    (["--cpus-per-trial", "2"], "go with a sweep"),
    (["--seeds", ""], "not a list of seeds"),
    (["--seeds", "0-5000"], "more than 1000 seeds"),
    (["--seeds", "0", "--sweep", "learning_rat=1e-4,3e-4"], "unknown hyperparameter 'learning_rat'"),
    (["--seeds", "0", "--sweep", "learning_rate=1e-4,1e-4"], "names a value twice"),
])
def test_sweep_command_line_errors_exit_2_naming_the_problem(tmp_path, argv, message):
    result = _train([*TINY, "--log-dir", str(tmp_path / "x"), *argv])
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stderr
    assert not (tmp_path / "x").exists()


def test_grid_values_may_hold_commas_inside_brackets():
    from agents.sweep import grid_points, parse_grid, point_folder

    grid = parse_grid(["net_arch=[64,64],[128,128]", "learning_rate=1e-4,3e-4"])
    assert grid == [("net_arch", ["[64,64]", "[128,128]"]), ("learning_rate", ["1e-4", "3e-4"])]
    assert [point_folder(p) for p in grid_points(grid)][:2] == ["net_arch-6464_learning_rate-1e-4",
                                                                 "net_arch-6464_learning_rate-3e-4"]


@pytest.mark.parametrize("record, message", [
    ("env: [unclosed", "cannot be read"),
    ("", "must be a mapping of exactly"),
    ("env: orbit_env/PaperGEO-v0\n", "must be a mapping of exactly"),
])
def test_a_broken_sweep_record_makes_resume_exit_2(tmp_path, record, message):
    (tmp_path / "sweep.yml").write_text(record)
    result = _train(["--log-dir", str(tmp_path), "--resume"])
    assert result.returncode == 2 and message in result.stderr, result.stderr


def test_resume_refuses_hyperparameters_a_resumed_run_cannot_change(tmp_path):
    import yaml

    record = {"env": "orbit_env/PaperGEO-v0", "seeds": "0-1", "sweep": ["learning_rate=1e-4,3e-4"],
              "hyperparams": [], "config": None, "timesteps": 2048, "n_envs": 2, "checkpoint_freq": None,
              "torch_threads": 1, "cpus_per_trial": 1}
    (tmp_path / "sweep.yml").write_text(yaml.safe_dump(record))
    for item, message in (("n_steps=64", "may change only"), ("learning_rate=5e-4", "it is swept")):
        result = _train(["--log-dir", str(tmp_path), "--resume", "--hyperparams", item])
        assert result.returncode == 2 and message in result.stderr, result.stderr


def test_a_sweep_hands_its_trials_an_absolute_config_path(tmp_path, monkeypatch):
    # Ray runs each trial in a working directory of its own: a relative --config must not reach it.
    from agents.sweep import plan_sweep, trial_arguments
    from agents.train import build_parser

    monkeypatch.chdir(ROOT)
    args = build_parser().parse_args(["--env", "orbit_env/PaperLEO-v0", "--config", "agents/hyperparams/ppo_residual.yml",
                                      "--seeds", "0-1", "--log-dir", str(tmp_path / "sweep")])
    plan = plan_sweep(args)
    expected = str(ROOT / "agents" / "hyperparams" / "ppo_residual.yml")
    assert plan.options["config"] == expected
    assert all(trial_arguments(plan, trial).config == expected for trial in plan.trials)
    # A sweep recorded with the relative path (before this was fixed) resumes with the absolute one,
    # and the same relative --config given again is accepted.
    import yaml

    record = {**plan.options, "config": "agents/hyperparams/ppo_residual.yml"}
    folder = tmp_path / "old-sweep"
    folder.mkdir()
    (folder / "sweep.yml").write_text(yaml.safe_dump(record))
    resumed = plan_sweep(build_parser().parse_args(["--log-dir", str(folder), "--resume", "--config",
                                                    "agents/hyperparams/ppo_residual.yml"]))
    assert resumed.options["config"] == expected


@pytest.fixture(scope="module")
def two_workers():
    with Workers(2) as workers:
        yield workers


def test_parallel_family_evaluation_equals_the_serial_one(two_workers):
    kwargs = {"split": "test", "episodes": 4, "seed": 3, "methods": ["sliding_mode_strict", "impulsive"],
              "progress": False}
    serial = evaluate_family("random-leo", **kwargs, workers=SERIAL).as_json()
    parallel = evaluate_family("random-leo", **kwargs, workers=two_workers).as_json()
    assert _without_timings(parallel) == _without_timings(serial)
    assert [r["scenario"] for r in parallel["episode_records"]] == [r["scenario"] for r in serial["episode_records"]]


def test_parallel_monte_carlo_equals_the_serial_one(two_workers):
    kwargs = {"draws": 3, "seed": 11, "progress": False}
    serial = evaluate_perturbed(["paper-geo"], ["sliding_mode_strict"], "realistic", **kwargs, workers=SERIAL)
    parallel = evaluate_perturbed(["paper-geo"], ["sliding_mode_strict"], "realistic", **kwargs, workers=two_workers)
    (s,), (p,) = serial["paper-geo"], parallel["paper-geo"]
    assert {k: v for k, v in vars(p).items() if k != "wall_time_s"} == \
        {k: v for k, v in vars(s).items() if k != "wall_time_s"}
    assert len(p.seeds) == 3


def test_parallel_evaluate_command_writes_the_serial_json(tmp_path, two_workers):
    # Ray is already up (the fixture): the command attaches to it instead of starting another.
    args = ["--family", "random-leo", "--episodes", "2", "--method", "impulsive", "--method", "fuel_optimal"]
    assert evaluate_main([*args, "--json", str(tmp_path / "serial.json")]) == 0
    assert evaluate_main([*args, "--workers", "2", "--json", str(tmp_path / "parallel.json")]) == 0
    serial, parallel = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("serial", "parallel"))
    assert _without_timings(parallel) == _without_timings(serial)


def test_worker_counts_are_checked():
    with pytest.raises(ParallelError, match="workers must be a whole number >= 1, got 0"):
        Workers(0)
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(["--workers", "0"])
    assert exit_info.value.code == 2
