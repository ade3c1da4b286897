"""train.py behaves: resume rules, Ctrl-C, wall time, progress, evaluations, the learning rate, report.

One tiny GEO run (200 steps asked, 2 envs x 64 steps a rollout, a checkpoint every 128 steps)
is trained in-process once and copied for the tests that change it.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents.errors import ScenarioMismatchError  # noqa: E402
from agents.ppo import MODELS_DIR, PPOPolicy  # noqa: E402
from agents.train import build_parser, main, plan_run, read_training_time  # noqa: E402
from orbit_env import G0, SCENARIOS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GEO_ID = "orbit_env/PaperGEO-v0"
# No dead zone: an untrained policy's outputs (~0.01-0.05) would all coast inside the recipe's, and two
# models would fly the same (empty) flight.
TINY = ["--n-envs", "2", "--checkpoint-freq", "128", "--hyperparams", "n_steps=64", "batch_size=64", "action_deadzone=0.0",
        "n_epochs=1"]


def _steps_evaluated(run: Path) -> list[int]:
    header, *rows = (run / "evaluations.csv").read_text().splitlines()
    assert header.startswith("num_timesteps,")
    return [int(row.split(",")[0]) for row in rows]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("train") / "geo"
    assert main(["--env", GEO_ID, "--log-dir", str(run), "--timesteps", "200", "--seed", "3",
                 "--no-progress-bar", *TINY]) == 0
    return run


@pytest.fixture
def run_copy(tiny_run, tmp_path):
    folder = tmp_path / "geo"
    shutil.copytree(tiny_run, folder)
    return folder


def test_each_step_count_is_evaluated_once(tiny_run):
    # The last checkpoint (256) is also the end of training: one row for it, not two.
    assert _steps_evaluated(tiny_run) == [128, 256]
    assert json.loads((tiny_run / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 256


def test_the_last_update_runs_at_the_schedules_end_value_not_below_it(tiny_run):
    from stable_baselines3 import PPO

    # 256 steps for 200 asked: the second update ran at progress remaining 1 - 256/200 < 0, where
    # the unclamped line gave 3e-4 * (-0.28) < 0. The optimizer keeps the rate it last used.
    model = PPO.load(tiny_run / "model.zip", device="cpu")
    assert model.num_timesteps == 256
    assert [group["lr"] for group in model.policy.optimizer.param_groups] == [0.0]
    assert model.lr_schedule(1.0) == pytest.approx(3e-4)


def test_the_run_records_what_it_was_trained_on(tiny_run):
    import yaml

    from agents.provenance import scenario_fingerprint

    config = yaml.safe_load((tiny_run / "config.yml").read_text())
    trained = config["trained_on"]
    assert trained["kind"] == "scenario" and trained["name"] == "paper-geo" and trained["control_step"] == 1.0
    assert trained["fingerprint"] == scenario_fingerprint(SCENARIOS["paper-geo"])
    assert config["seed"] == 3 and config["env_id"] == GEO_ID
    PPOPolicy.from_run_folder(tiny_run, "paper-geo")
    with pytest.raises(ScenarioMismatchError, match=r"differs in thrust_limit"):
        PPOPolicy.from_run_folder(tiny_run, SCENARIOS["paper-geo"].replace(control_step=1.0, thrust_limit=0.5 * G0))


def test_a_fresh_run_into_a_non_empty_folder_is_refused(run_copy, capsys):
    before = {p: p.stat().st_mtime_ns for p in run_copy.rglob("*")}
    with pytest.raises(SystemExit) as caught:
        main(["--env", GEO_ID, "--log-dir", str(run_copy), "--timesteps", "64", "--no-progress-bar"])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert f"the run folder {run_copy} is not empty" in err and "--resume continues the run" in err
    assert {p: p.stat().st_mtime_ns for p in run_copy.rglob("*")} == before


@pytest.mark.parametrize("argv, message", [
    (["--env", "orbit_env/PaperLEO-v0"], "is a run of orbit_env/PaperGEO-v0, not of orbit_env/PaperLEO-v0"),
    (["--seed", "0"], "was started with --seed 3, not 0; a resumed run keeps its seed"),
    (["--hyperparams", "n_steps=32"], "--resume cannot change n_steps 64 -> 32"),
    (["--hyperparams", "gamma=0.99", "ent_coef=0.01"], "--resume cannot change ent_coef 0.0 -> 0.01; gamma 1.0 -> 0.99"),
    (["--n-envs", "4"], "--resume cannot change n_envs 2 -> 4"),
    (["--config", str(ROOT / "agents" / "hyperparams" / "ppo.yml")], "--resume cannot change action_deadzone 0.0 -> 0.05; batch_size 64 -> 256"),
])
def test_resume_refuses_another_env_seed_or_a_change_that_is_not_safe(run_copy, capsys, argv, message):
    before = (run_copy / "config.yml").read_text()
    with pytest.raises(SystemExit) as caught:
        main(["--log-dir", str(run_copy), "--resume", "--no-progress-bar", *argv])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert message in err, err
    if "cannot change" in message:
        assert "--resume may change only n_timesteps, learning_rate, checkpoint_freq" in err
    assert (run_copy / "config.yml").read_text() == before


def test_resume_keeps_the_runs_seed_and_environment(run_copy):
    # No --seed and no --env: the run's own, not the defaults (seed 0).
    plan = plan_run(build_parser().parse_args(["--log-dir", str(run_copy), "--resume"]))
    assert plan.seed == 3 and plan.env_id == GEO_ID and plan.resume and plan.changes == []
    plan = plan_run(build_parser().parse_args(["--log-dir", str(run_copy), "--resume", "--seed", "3",
                                               "--env", GEO_ID, "--n-envs", "2"]))
    assert plan.seed == 3 and plan.changes == []


def test_resume_applies_safe_changes_counts_wall_time_and_shows_the_absolute_step(run_copy, tiny_run, capsys):
    steps_before, seconds_before = read_training_time(tiny_run)
    assert steps_before == 256 and seconds_before > 0.0
    assert main(["--log-dir", str(run_copy), "--resume", "--timesteps", "384",
                 "--hyperparams", "learning_rate=1e-4"]) == 0
    out, err = capsys.readouterr()
    assert f"resuming {run_copy} from step 256" in out
    assert "--resume: learning_rate 0.0003 -> 0.0001" in out and "--resume: n_timesteps 200 -> 384" in out
    # The bar starts at the run's step, out of the run's total (SB3's counted 0 of the remaining).
    assert "256/384" in err
    import yaml

    config = yaml.safe_load((run_copy / "config.yml").read_text())
    assert config["learning_rate"] == 1e-4 and config["n_timesteps"] == 384 and config["seed"] == 3
    steps, seconds = read_training_time(run_copy)
    assert steps == 384 and seconds > seconds_before
    assert _steps_evaluated(run_copy) == [128, 256, 384]
    assert len((run_copy / "command.txt").read_text().splitlines()) == 2
    # Resuming a finished run trains nothing and writes no second row.
    assert main(["--log-dir", str(run_copy), "--resume", "--no-progress-bar"]) == 0
    assert _steps_evaluated(run_copy) == [128, 256, 384]


def test_ctrl_c_saves_a_checkpoint_and_exits_with_one_line(tmp_path):
    run = tmp_path / "run"
    command = [sys.executable, str(ROOT / "train.py"), "--env", GEO_ID, "--log-dir", str(run),
               "--timesteps", "1000000", *TINY]  # with the progress bar: it used to hang on close
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(150, process.kill)
    watchdog.start()
    try:
        line = process.stdout.readline()
        assert line.startswith(f"training {GEO_ID} from step 0 to 1000000"), line
        time.sleep(2.0)  # into learn(): rollouts, updates, a checkpoint or two
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=90)
    finally:
        watchdog.cancel()
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    messages = [chunk for chunk in err.replace("\r", "\n").split("\n") if chunk.startswith("train.py:")]
    assert len(messages) == 1, err
    assert messages[0].startswith("train.py: interrupted at step ") and "continue with" in messages[0]
    step = int(messages[0].split("interrupted at step ")[1].split(":")[0])
    manifest = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert manifest["num_timesteps"] == step > 0 and (run / "checkpoints" / manifest["model"]).is_file()
    assert not (run / "model.zip").exists()  # not a finished run
    # The interrupted invocation's wall time counts, and the resumed one adds to it.
    steps, seconds = read_training_time(run)
    assert steps == step and seconds == pytest.approx(manifest["wall_time_s"], abs=0.1) and seconds > 0.0
    assert main(["--log-dir", str(run), "--resume", "--timesteps", str(step + 64), "--no-progress-bar"]) == 0
    assert read_training_time(run)[1] > seconds and read_training_time(run)[0] >= step + 64


def test_a_misspelled_env_id_fails_before_torch_and_sb3_load():
    code = (
        "import sys\n"
        "from agents.train import main\n"
        "try:\n"
        "    main(['--env', 'orbit_env/PaperGE0-v0', '--log-dir', 'unused', '--timesteps', '64'])\n"
        "except SystemExit as stop:\n"
        "    print(stop.code, 'torch' in sys.modules, 'stable_baselines3' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.stdout.split() == ["2", "False", "False"], result.stdout + result.stderr
    assert "unknown environment id 'orbit_env/PaperGE0-v0'; did you mean 'orbit_env/PaperGEO-v0'?" in result.stderr
    assert not (ROOT / "unused").exists()


def test_report_best_shows_the_best_checkpoints_step_count(run_copy):
    from agents.report import summarize

    # Make the best model the step-128 checkpoint, as a run whose later evaluations got worse has.
    best = run_copy / "best"
    shutil.copy(run_copy / "checkpoints" / "step_128.zip", best / "model.zip")
    shutil.copy(run_copy / "checkpoints" / "step_128_vecnormalize.npz", best / "vecnormalize.npz")
    evaluation = json.loads((best / "evaluation.json").read_text())
    (best / "evaluation.json").write_text(json.dumps(dict(evaluation, num_timesteps=128)))
    (final,) = summarize([run_copy])
    (best_row,) = summarize([run_copy], best=True)
    assert final["steps"] == 256 and best_row["steps"] == 128
    assert best_row["seconds"] == final["seconds"] == read_training_time(run_copy)[1]
    assert best_row["seed"] == 3


def test_training_time_reads_the_older_one_line_per_invocation_format(tmp_path):
    (tmp_path / "training_time.txt").write_text("100 steps, 1.5 s this invocation\n300 steps, 2.0 s this invocation\n")
    assert read_training_time(tmp_path) == (300, 3.5)
    (tmp_path / "training_time.txt").write_text("512 steps, 12.5 s in total\n")
    assert read_training_time(tmp_path) == (512, 12.5)


def test_the_first_signal_asks_to_stop_and_a_second_one_interrupts_at_once():
    from agents.train import StopRequest

    previous = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    request = StopRequest()
    with request.installed():
        assert signal.getsignal(signal.SIGTERM) != previous[signal.SIGTERM]  # ours now
        os.kill(os.getpid(), signal.SIGTERM)
        deadline = time.monotonic() + 5
        while request.signal is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert request.signal == signal.SIGTERM
        assert request.callback()._on_step() is False
        # The previous handlers are back: a second Ctrl-C is not deferred.
        assert {signum: signal.getsignal(signum) for signum in previous} == previous
    assert {signum: signal.getsignal(signum) for signum in previous} == previous


def test_evaluate_scores_a_users_run_folder_checkpoint_and_best_beside_the_methods(tiny_run, capsys):
    from baselines.evaluate import main as evaluate_main
    from baselines.harness import run_episode
    from orbit_env import get_scenario

    checkpoint = tiny_run / "checkpoints" / "step_128.zip"
    given = [tiny_run, checkpoint, tiny_run / "best", tiny_run / "best" / "model.zip"]
    assert evaluate_main(["--scenario", "paper-geo", "--protocol", "strict", "--method", "fbl_lq",
                          *(arg for path in given for arg in ("--model", str(path)))]) == 0
    table = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in table.splitlines() if line.startswith(("fbl_lq", "model:"))}
    assert set(rows) == {"fbl_lq", *(f"model:{path}" for path in given)}
    # The row is the run's own policy flown by the harness (a second path: PPOPolicy.from_path);
    # the strict protocol's delta-V is the one spent by t_f.
    scenario = get_scenario("paper-geo").replace(control_step=1.0)
    episode = run_episode(PPOPolicy.from_path(tiny_run, scenario), scenario)
    assert float(rows[f"model:{tiny_run}"][1]) == pytest.approx(episode.delta_v_t_f_km_s, abs=5e-7)
    # The two models differ (128 vs 256 steps of training), so do their rows; best/ is one model.
    assert rows[f"model:{tiny_run}"][1:] != rows[f"model:{checkpoint}"][1:]
    assert rows[f"model:{tiny_run / 'best'}"][1:-1] == rows[f"model:{tiny_run / 'best' / 'model.zip'}"][1:-1]


def test_evaluate_refuses_a_checkpoint_without_its_statistics(run_copy, capsys):
    from baselines.evaluate import main as evaluate_main

    (run_copy / "checkpoints" / "step_128_vecnormalize.npz").unlink()
    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(["--scenario", "paper-geo", "--model", str(run_copy / "checkpoints" / "step_128.zip")])
    assert exit_info.value.code == 2
    assert "step_128_vecnormalize.npz' (the statistics the model was trained with) is missing" in capsys.readouterr().err


@pytest.mark.parametrize("bad, message", [
    ("no/such/run", "is not a run folder"),
    ("README.md", "is not a run folder"),
    ("agents/models/orbit_env__PaperGEO-v0/best", "has no best/ model yet"),
])
def test_evaluate_refuses_a_model_path_that_is_not_a_run(bad, message, capsys):
    from baselines.evaluate import main as evaluate_main

    with pytest.raises(SystemExit) as exit_info:
        evaluate_main(["--scenario", "paper-geo", "--model", str(ROOT / bad)])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_a_new_run_starts_from_a_trained_agents_weights_and_statistics(tiny_run, tmp_path):
    import torch
    from stable_baselines3 import PPO

    from agents.archive import read_statistics

    run = tmp_path / "fine-tuned"
    # A learning rate of 1e-12: one update moves each weight by <= ~1e-11, so the weights stay the
    # trained agent's to 1e-8, where a fresh initialization differs by O(0.1); the environment
    # changes (perturbations), which a trained agent's run may.
    assert main(["--env", GEO_ID, "--log-dir", str(run), "--timesteps", "100", "--no-progress-bar",
                 "--trained-agent", str(tiny_run), *TINY[:-1], "n_epochs=1", "learning_rate=1e-12",
                 "env_kwargs={control_step: 1.0, terminal_weight: 0.1, perturbations: realistic}"]) == 0
    source, tuned = (PPO.load(path / "model.zip", device="cpu") for path in (tiny_run, run))
    for (name, a), b in zip(source.policy.state_dict().items(), tuned.policy.state_dict().values()):
        assert torch.allclose(a, b, rtol=0.0, atol=1e-8), name
    before, after = (read_statistics(path / "vecnormalize.npz").obs_rms for path in (tiny_run, run))
    # Continued from the agent's statistics: + 128 steps' and the 2 copies' first observations.
    assert after.count == pytest.approx(before.count + 128 + 2)
    recorded = json.loads((run / "trained_agent.json").read_text())
    assert recorded["num_timesteps"] == 256 and recorded["path"] == str(tiny_run)


@pytest.mark.parametrize("extra, message", [
    (["--hyperparams", "error_features=false"], "must share"),
    (["--resume"], "starts a new run"),
    (["--seeds", "0-1"], "sweeps do not take it"),
])
def test_trained_agent_refuses_a_policy_that_cannot_fit(tiny_run, tmp_path, extra, message, capsys):
    args = ["--env", GEO_ID, "--log-dir", str(tmp_path / "x"), "--trained-agent", str(tiny_run), *extra]
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
