"""The command line: `orbit-env` and its commands found through entry points, --version,
`python -m orbit_env`, `orbit-env train` the same as train.py, results stamped with what made them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_version_and_module_entry():
    from orbit_env.cli import package_version

    result = _run("-m", "orbit_env", "--version")
    assert result.returncode == 0 and result.stdout.strip() == f"orbit-env {package_version()}"
    assert package_version() != "unknown"
    assert _run("-m", "orbit_env", "--help").stdout.count("evaluate") >= 1


def test_every_command_is_an_entry_point_and_train_is_one():
    from orbit_env.cli import commands

    assert set(commands()) >= {"evaluate", "benchmark", "scenarios", "train"}
    result = _run("-m", "orbit_env", "train", "--help")
    assert result.returncode == 0 and "--log-dir" in result.stdout
    assert "--log-dir" in _run("-m", "agents.train", "--help").stdout  # no longer silent


def test_the_core_names_no_upper_module():
    source = (ROOT / "orbit_env" / "cli.py").read_text()
    assert "baselines." not in source and "agents." not in source and "benchmarks." not in source


def test_the_wheel_carries_the_recipes():
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["agents"]
    assert {"hyperparams/*.yml", "hyperparams/zoo/*.yml", "models/**/*"} <= set(data)


def test_a_results_file_says_what_made_it(tmp_path):
    from baselines.evaluate import main

    out = tmp_path / "r.json"
    assert main(["--scenario", "paper-geo", "--method", "impulsive", "--json", str(out)]) == 0
    stamp = json.loads(out.read_text())["generated_by"]
    assert stamp["package"] == "orbit-env" and stamp["version"]
    assert stamp["commit"] is None or len(stamp["commit"].split("+")[0]) == 40


def test_a_command_or_method_that_needs_a_missing_extra_exits_2_naming_it(monkeypatch, capsys):
    import pytest

    import orbit_env.cli as cli
    from baselines.evaluate import main as evaluate_main

    monkeypatch.setattr(cli, "_installed", lambda project: project not in ("pyyaml", "torch"))
    assert cli.main(["train", "--help"]) == 2
    assert "pip install 'orbit-env[rl]'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        evaluate_main(["--scenario", "paper-geo", "--method", "ppo"])
    assert info.value.code == 2 and "--method ppo: needs the 'rl' extra" in capsys.readouterr().err
    # The default list leaves such methods out, says so, and runs the rest.
    assert evaluate_main(["--scenario", "paper-geo", "--protocol", "strict"]) == 0
    captured = capsys.readouterr()
    assert "leaving out ppo (needs pip install 'orbit-env[rl]')" in captured.err
    assert "\nppo " not in captured.out and "impulsive" in captured.out


def test_a_core_only_install_passes_check_env():
    """Without matplotlib (the plots extra) the env lists only what it can draw."""
    probe = ("import sys; sys.modules['matplotlib'] = None\n"
             "import gymnasium as gym, orbit_env\n"
             "from gymnasium.utils.env_checker import check_env\n"
             "env = gym.make('orbit_env/PaperLEO-v0').unwrapped\n"
             "assert env.metadata['render_modes'] == ['rgb_array'], env.metadata\n"
             "check_env(env)\nprint('ok')")
    result = _run("-c", probe)
    assert result.returncode == 0 and result.stdout.strip().endswith("ok"), result.stderr[-2000:]


def test_plots_without_matplotlib_exit_2_naming_the_extra():
    probe = ("import sys; sys.modules['matplotlib'] = None\n"
             "from baselines.evaluate import main\n"
             "main(['--scenario', 'paper-geo', '--method', 'impulsive', '--plots', 'figs'])")
    result = _run("-c", probe)
    assert result.returncode == 2 and "pip install 'orbit-env[plots]'" in result.stderr
    assert "Traceback" not in result.stderr
