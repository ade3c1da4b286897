"""Every input bounded and checked first: the hostile inputs the trust issue found, each a clear
``ValueError`` subclass (argparse's exit 2 on the command line), never a crash, hang or silent answer."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from orbit_env import SCENARIOS, ObservationScale, decode_observation
from orbit_env.env import OrbitTransferEnv, encode_observation
from orbit_env.errors import MAX_NUM_ENVS, OrbitEnvInputError, ResetNeeded
from orbit_env.perturbations import PerturbationConfig
from orbit_env.scenarios import ScenarioFileError, load_scenario_file

ROOT = Path(__file__).resolve().parents[1]
LEO = SCENARIOS["paper-leo"]
ENTRY = {"name": "x", "initial_state": [6678.0, 0.0, 0.0, 0.0011559], "target_state": [7078.0, 3.0, 0.0, 0.001059],
         "t_f": 2782.0, "thrust_limit_g": 0.1}


def _file(tmp_path, text: str, suffix: str) -> Path:
    path = tmp_path / f"scenarios{suffix}"
    path.write_text(text)
    return path


@pytest.mark.parametrize("digits", [400, 5000])
@pytest.mark.parametrize("suffix", [".json", ".yml"])
def test_huge_integers_in_a_scenario_file(tmp_path, digits, suffix):
    text = json.dumps({"scenarios": [ENTRY]}).replace("2782.0", "9" * digits)
    with pytest.raises(ScenarioFileError, match="t_f|cannot read") as info:
        load_scenario_file(_file(tmp_path, text, suffix))
    assert len(str(info.value)) < 400


@pytest.mark.parametrize("value", [10**400, 10**5000], ids=["400-digits", "5000-digits"])
def test_huge_integers_in_a_scenario(value):
    with pytest.raises(OrbitEnvInputError, match=r"t_f must be a real number; got an integer of about \d+ digits"):
        LEO.replace(t_f=value)


def test_a_long_name_in_a_scenario_file_is_refused(tmp_path):
    text = json.dumps({"scenarios": [dict(ENTRY, name="n" * 300)]})
    with pytest.raises(ScenarioFileError, match="at most 100 characters"):
        load_scenario_file(_file(tmp_path, text, ".json"))


def test_a_long_name_gets_a_short_cache_file_name():
    from baselines.fuel_optimal import cache_path, load_solution

    path = cache_path(LEO.replace(name="n" * 300))
    assert len(path.name) < 60 and path.parent == cache_path(LEO).parent
    assert cache_path(LEO).name == "fuel_optimal_paper-leo.npz"  # a plain name stays readable
    assert cache_path(LEO.replace(name="../../etc/x")).parent == cache_path(LEO).parent
    assert load_solution(LEO.replace(name="n" * 300)) is None


def test_a_transfer_shorter_than_a_second_is_refused():
    with pytest.raises(OrbitEnvInputError, match=r"t_f must be >= 1.0 s; got 1e-06"):
        LEO.replace(t_f=1e-6, control_step=1e-6, max_integration_step=1e-6)


def test_specific_impulse_and_propellant_are_bounded():
    with pytest.raises(OrbitEnvInputError, match=r"specific_impulse_s must be in \[1.0, 1000000.0\] s"):
        PerturbationConfig(specific_impulse_s=1e-3)
    from orbit_env.perturbations import PerturbedOrbitTransferEnv

    env = PerturbedOrbitTransferEnv(LEO, perturbations=PerturbationConfig(specific_impulse_s=1.0, propellant_budget=1000.0))
    with pytest.raises(OrbitEnvInputError, match="exhaust velocities"):
        env.reset(seed=0)


def test_family_ranges_must_be_numbers():
    import dataclasses

    with pytest.raises(OrbitEnvInputError, match="radius_range must be two real numbers"):
        dataclasses.replace(SCENARIOS["random-leo"], radius_range=("6700", "7000"))


@pytest.mark.parametrize("count", [-5, 10**9, 2.5, True])
def test_member_counts_are_bounded(count):
    with pytest.raises(OrbitEnvInputError, match="count must be"):
        SCENARIOS["random-leo"].members("test", count)


def test_a_failed_reset_leaves_no_episode():
    env = OrbitTransferEnv(LEO)
    env.reset(seed=0)
    with pytest.raises(OrbitEnvInputError):
        env.reset(options={"initial_state": [math.nan] * 4})
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(2, dtype=np.float32))


def test_solve_options_are_checked_even_when_the_cache_answers():
    from baselines.fuel_optimal import FuelOptimalError, fuel_optimal_solution

    with pytest.raises(FuelOptimalError, match="tol must be a number in"):
        fuel_optimal_solution("paper-leo", tol="abc")
    with pytest.raises(FuelOptimalError, match="unknown option"):
        fuel_optimal_solution("paper-leo", tolerance=1e-6)


def test_observations_with_nan_are_refused():
    scale = ObservationScale.for_scenario(LEO)
    with pytest.raises(OrbitEnvInputError, match="must be finite"):
        encode_observation([math.nan] * 4, LEO.target_state, 0.0, LEO.t_f, scale)
    with pytest.raises(OrbitEnvInputError, match="must be finite"):
        decode_observation(np.full(12, np.nan, dtype=np.float32), scale)


def test_vector_copies_are_bounded():
    import gymnasium as gym

    with pytest.raises(OrbitEnvInputError, match="num_envs must be in"):
        gym.make_vec("orbit_env/RandomLEO-v0", num_envs=MAX_NUM_ENVS + 1)


@pytest.mark.parametrize("arguments", [["--family", "random-leo", "--episodes", "1000000000"],
                                       ["--scenario", "paper-leo", "--perturb", "realistic", "--episodes", "1000000000"],
                                       ["--family", "random-leo", "--seed", "9" * 400]])
def test_evaluate_bounds_its_counts(arguments, capsys):
    from baselines.evaluate import main

    with pytest.raises(SystemExit) as info:
        main([*arguments, "--method", "impulsive"])
    assert info.value.code == 2 and "expected a whole number in" in capsys.readouterr().err


def test_evaluate_refuses_a_truncated_model_before_flying(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from baselines.evaluate import main

    folder = tmp_path / "run"
    shutil.copytree(ROOT / "agents" / "models" / "orbit_env__PaperGEO-v0", folder)
    data = (folder / "model.zip").read_bytes()
    (folder / "model.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(SystemExit) as info:
        main(["--scenario", "paper-geo", "--model", str(folder)])
    assert info.value.code == 2 and "truncated" in capsys.readouterr().err


def test_a_family_floor_from_the_cache_has_no_primer_rather_than_nan():
    from baselines.fuel_optimal import fuel_optimal_solution

    member = SCENARIOS["random-leo"].member("test", 0)
    solution = fuel_optimal_solution(member)
    assert solution.from_cache and solution.primer is None
