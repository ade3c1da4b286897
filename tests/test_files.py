"""Files read and written by the commands (orbit_env.files): bounded reads that cannot hang,
writes that cannot replace a device, a FIFO or a link."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orbit_env.files import MAX_INPUT_BYTES, check_output_file, parse_yaml, read_text_file, write_text_atomically
from orbit_env.scenarios import ScenarioFileError, load_scenario_file

ROOT = Path(__file__).resolve().parents[1]
ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, "
    f"*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n" for i in range(8))


def _quickly(function, *args, seconds: float = 5.0):
    start = time.monotonic()
    try:
        return function(*args)
    finally:
        assert time.monotonic() - start < seconds


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "scenarios.yml"
    os.mkfifo(fifo)
    with pytest.raises(ScenarioFileError, match="it is a FIFO; give a regular file"):
        _quickly(load_scenario_file, fifo)


def test_a_link_to_an_endless_device_is_refused(tmp_path):
    link = tmp_path / "scenarios.json"
    link.symlink_to("/dev/zero")
    with pytest.raises(ScenarioFileError, match="character device"):
        _quickly(load_scenario_file, link)


def test_an_oversized_file_is_refused(tmp_path):
    big = tmp_path / "scenarios.json"
    big.write_text(" " * (MAX_INPUT_BYTES + 1))
    with pytest.raises(ScenarioFileError, match="more than the"):
        load_scenario_file(big)


def test_a_yaml_alias_bomb_is_refused_at_once_with_a_short_message(tmp_path):
    bomb = tmp_path / "scenarios.yml"
    bomb.write_text(ALIAS_BOMB)
    with pytest.raises(ScenarioFileError, match="aliases") as info:
        _quickly(load_scenario_file, bomb)
    assert len(str(info.value)) < 300


def test_a_yaml_alias_bomb_in_a_config_is_refused(tmp_path):
    from agents.config import ConfigError, load_config

    config = tmp_path / "ppo.yml"
    config.write_text("orbit_env/PaperLEO-v0:\n  net_arch: [64, 64]\n" + "x" + ALIAS_BOMB.replace("\n", "\n", 1))
    with pytest.raises(ConfigError, match="aliases"):
        _quickly(load_config, "orbit_env/PaperLEO-v0", config)


def test_an_alias_in_an_override_is_refused():
    from agents.config import ConfigError, apply_overrides

    with pytest.raises(ConfigError, match="aliases"):
        apply_overrides({}, ["net_arch=[&a 64, *a]"])


@pytest.mark.parametrize("suffix, text", [(".json", "[" * 50000 + "]" * 50000), (".yml", "[" * 200 + "]" * 200)])
def test_deep_nesting_is_refused(tmp_path, suffix, text):
    path = tmp_path / f"deep{suffix}"
    path.write_text(text)
    with pytest.raises(ScenarioFileError, match="nested"):
        load_scenario_file(path)


def test_a_non_utf8_config_is_a_config_error(tmp_path):
    from agents.config import ConfigError, load_config

    config = tmp_path / "ppo.yml"
    config.write_bytes(b"orbit_env/PaperLEO-v0:\n  n_envs: \xff\xfe\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config("orbit_env/PaperLEO-v0", config)


def test_yaml_without_aliases_reads_as_safe_load_does():
    import yaml

    text = "a: [1, 2.5, {b: c}]\nd: null\n"
    assert parse_yaml(text, "x") == yaml.safe_load(text)


def test_a_device_is_refused_as_an_output(tmp_path):
    with pytest.raises(ValueError, match="character device"):
        check_output_file("/dev/null", "--json")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_a_symlink_is_written_through(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_text_atomically(link, "new", "--json")
    assert link.is_symlink() and target.read_text() == "new"


def test_a_link_to_a_device_is_refused(tmp_path):
    link = tmp_path / "out.json"
    link.symlink_to("/dev/null")
    with pytest.raises(ValueError, match="character device"):
        write_text_atomically(link, "x", "--json")
    assert link.is_symlink() and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_evaluate_refuses_a_device_before_any_work(capsys):
    from baselines.evaluate import main

    with pytest.raises(SystemExit) as info:
        main(["--scenario", "paper-geo", "--method", "impulsive", "--json", "/dev/null"])
    assert info.value.code == 2 and "character device" in capsys.readouterr().err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_evaluate_writes_its_json_through_a_link(tmp_path):
    from baselines.evaluate import main

    target, link = tmp_path / "results.json", tmp_path / "link.json"
    target.write_text("{}")
    link.symlink_to(target)
    assert main(["--scenario", "paper-geo", "--method", "impulsive", "--json", str(link)]) == 0
    assert link.is_symlink() and set(json.loads(target.read_text())) == {"paper", "strict", "generated_by"}


def test_benchmark_refuses_an_unwritable_json_before_timing():
    start = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "benchmarks.run", "--quick", "--json", "/nonexistent/x.json"],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "does not exist" in result.stderr
    assert time.monotonic() - start < 30


@pytest.mark.parametrize("arguments, message", [
    (["--seed", "4294967296"], "--seed: expected an integer in [0, 4294967295]"),
    (["--n-envs", "1000000"], "--n-envs: expected an integer in [1, 4096]"),
    (["--timesteps", "9" * 400], "--timesteps: expected an integer in"),
    (["--hyperparams", "learning_rate=1e300"], "learning_rate must be a number in (0, 1]"),
    (["--hyperparams", "clip_range=1e300"], "clip_range must be a number in (0, 10]"),
    (["--hyperparams", "log_std_init=1000"], "log_std_init must be a number in [-20, 5]"),
    (["--hyperparams", "log_std_init=-1000"], "log_std_init must be a number in [-20, 5]"),
    (["--hyperparams", "net_arch=[1000000000]"], "net_arch must be a list of 1 to 16 integers in [1, 4096]"),
    (["--hyperparams", "n_steps=1000000000"], "n_steps must be an integer in [1, 4194304]"),
    (["--hyperparams", "n_steps=100000", "n_envs=100"], "n_steps * n_envs (the rollout buffer) must be at most"),
])
def test_train_refuses_out_of_range_options_before_torch_loads(tmp_path, arguments, message):
    command = [sys.executable, str(ROOT / "train.py"), "--env", "orbit_env/PaperGEO-v0", "--log-dir",
               str(tmp_path / "run"), *arguments]
    probe = ("import runpy, sys; sys.argv = " + repr(command[1:]) + "\ntry:\n    runpy.run_path(sys.argv[0], "
             "run_name='__main__')\nfinally:\n    print('TORCH LOADED' if 'torch' in sys.modules else 'no torch', "
             "file=sys.stderr)")
    result = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-1500:]
    assert message in result.stderr and "no torch" in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("log_dir, message", [("FILE/run", "is a file"), ("/proc/run", "is not writable")])
def test_train_refuses_a_log_dir_that_cannot_be_made(tmp_path, log_dir, message, capsys):
    from agents.train import main

    (tmp_path / "FILE").write_text("x")
    path = log_dir.replace("FILE", str(tmp_path / "FILE"))
    with pytest.raises(SystemExit) as info:
        main(["--env", "orbit_env/PaperGEO-v0", "--log-dir", path])
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_loading_zero_copies_is_a_clear_error():
    import agents
    from agents.errors import ModelLoadError

    with pytest.raises(ModelLoadError, match=r"n_envs must be an integer in \[1, 1024\], got 0"):
        agents.load("paper-geo", n_envs=0)


def test_a_json_path_ending_in_a_separator_is_refused(tmp_path):
    with pytest.raises(ValueError, match="ends in a separator"):
        check_output_file(str(tmp_path / "newdir") + "/", "--json")
    assert not (tmp_path / "newdir").exists()


@pytest.mark.parametrize("text", ["1_0", "\u0663", " 3"])
def test_train_integer_options_take_ascii_digits_only(tmp_path, text, capsys):
    from agents.train import main

    with pytest.raises(SystemExit) as info:
        main(["--env", "orbit_env/PaperGEO-v0", "--log-dir", str(tmp_path / "r"), "--seed", text])
    assert info.value.code == 2 and "expected an integer in [0, 4294967295]" in capsys.readouterr().err
