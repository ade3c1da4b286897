"""`orbit-env evaluate` beyond the paper's scenarios: scenario files, families, output checks."""

from __future__ import annotations

import json
import statistics

import pytest

from baselines.evaluate import main
from orbit_env import G0
from orbit_env.scenarios import ScenarioFileError, load_scenario_file, scenarios_from_document

#: The scenario file of the README (a transfer nobody tuned for).
README_FILE = """\
scenarios:
  - name: raise-6900-7400
    initial_state: [6900.0, 0.0, 0.0, 0.00110153]  # r km, θ rad, ṙ km/s, θ̇ rad/s
    target_state: [7400.0, 3.02836, 0.0, 0.00099179]
    t_f: 2900.0                                     # s
    thrust_limit_g: 0.1                            # or thrust_limit, km/s²
    control_step: 10.0                             # s, optional
    enforced: [r, theta, r_dot, theta_dot]         # optional, default all four
"""


def _entry(**changes):
    entry = {"name": "s", "initial_state": [6900.0, 0.0, 0.0, 0.00110153],
             "target_state": [7400.0, 3.02836, 0.0, 0.00099179], "t_f": 2900.0, "thrust_limit_g": 0.1}
    entry.update(changes)
    return {k: v for k, v in entry.items() if v is not None}


def test_the_readme_scenario_file_loads(tmp_path):
    path = tmp_path / "mine.yml"
    path.write_text(README_FILE)
    (scenario,) = load_scenario_file(path)
    assert scenario.name == "raise-6900-7400"
    assert scenario.thrust_limit == pytest.approx(0.1 * G0)
    assert scenario.control_step == 10.0 and scenario.max_integration_step == 10.0
    assert scenario.enforced == (True, True, True, True)
    json_path = tmp_path / "mine.json"
    json_path.write_text(json.dumps({"scenarios": [_entry(enforced=["r", "r_dot", "theta_dot"])]}))
    (free,) = load_scenario_file(json_path)
    assert free.enforced == (True, False, True, True)


@pytest.mark.parametrize("entry,message", [
    (_entry(t_f=None), "missing key 't_f'"),
    (_entry(tf=10.0), "unknown key 'tf'"),
    (_entry(thrust_limit=1e-3), "exactly one of 'thrust_limit_g'"),
    (_entry(thrust_limit_g=None), "exactly one of 'thrust_limit_g'"),
    (_entry(t_f="2900"), "key 't_f' must be a finite number > 0"),
    (_entry(t_f=-1.0), "key 't_f' must be a finite number > 0"),
    (_entry(control_step=float("nan")), "key 'control_step'"),
    (_entry(initial_state=[6900.0, 0.0, 0.0]), "key 'initial_state' must be a list of 4 numbers"),
    (_entry(initial_state=[6000.0, 0.0, 0.0, 0.001]), "Earth's surface"),
    (_entry(enforced=["r", "phi"]), "key 'enforced'"),
    (_entry(reference="spline"), "reference must be one of"),
    (_entry(name="a/b"), "key 'name'"),
])
def test_a_bad_entry_names_the_scenario_and_the_key(entry, message):
    with pytest.raises(ScenarioFileError, match=message) as info:
        scenarios_from_document({"scenarios": [entry]}, "f.yml")
    assert str(info.value).startswith("f.yml: scenario")
    assert isinstance(info.value, ValueError)


def test_bad_documents_are_clear_errors(tmp_path):
    with pytest.raises(ScenarioFileError, match="one key 'scenarios'"):
        scenarios_from_document([1, 2])
    with pytest.raises(ScenarioFileError, match="non-empty list"):
        scenarios_from_document({"scenarios": []})
    with pytest.raises(ScenarioFileError, match="used twice"):
        scenarios_from_document({"scenarios": [_entry(), _entry()]})
    bad = tmp_path / "bad.yml"
    bad.write_text("scenarios: [ {name: x")
    with pytest.raises(ScenarioFileError, match="not valid YAML"):
        load_scenario_file(bad)
    with pytest.raises(ScenarioFileError, match="must end in"):
        load_scenario_file(tmp_path / "x.txt")
    with pytest.raises(ScenarioFileError, match="cannot read"):
        load_scenario_file(tmp_path / "missing.yml")


def test_cli_flies_a_scenario_file(tmp_path, capsys):
    path = tmp_path / "mine.yml"
    path.write_text(README_FILE)
    out = tmp_path / "r.json"
    assert main(["--scenario-file", str(path), "--protocol", "strict", "--method", "sliding_mode_strict",
                 "--method", "fuel_optimal", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    methods = doc["scenario"]["raise-6900-7400"]["methods"]
    assert methods["fuel_optimal"]["success"] is True
    assert methods["fuel_optimal"]["ratio_to_fuel_optimal"] == pytest.approx(1.0, rel=1e-6)
    assert methods["sliding_mode_strict"]["success"] is True
    assert methods["sliding_mode_strict"]["ratio_to_fuel_optimal"] >= 1.0
    assert "raise-6900-7400, strict protocol" in capsys.readouterr().out


def test_cli_family_summary_json_and_histogram(tmp_path, capsys):
    out = tmp_path / "family.json"
    plots = tmp_path / "figs"
    assert main(["--family", "random-leo", "--episodes", "2", "--method", "impulsive", "--method",
                 "sliding_mode_strict", "--method", "fuel_optimal", "--json", str(out), "--plots", str(plots)]) == 0
    doc = json.loads(out.read_text())["family"]["random-leo"]
    assert doc["split"] == "test" and doc["episodes"] == 2 and doc["protocol"] == "strict"
    assert [r["scenario"] for r in doc["episode_records"]] == ["random-leo/test/0", "random-leo/test/1"]
    summary = doc["summary"]
    assert summary["fuel_optimal"]["success_rate"] == 1.0
    assert summary["fuel_optimal"]["ratio_to_floor_max"] == pytest.approx(1.0, rel=1e-6)
    assert summary["impulsive"]["success_rate"] is None  # impulses are not flown to succeed
    assert summary["impulsive"]["ratio_to_floor_max"] < 1.0  # the impulsive figure lies below any floor
    assert (plots / "random-leo-test-ratio.png").is_file()
    assert "family random-leo, test split" in capsys.readouterr().out


def _perturbed(tmp_path, preset, name, methods=("fuel_optimal",), episodes=2, seed=3):
    out = tmp_path / f"{name}.json"
    argv = ["--perturb", preset, "--scenario", "paper-geo", "--episodes", str(episodes), "--seed", str(seed),
            "--json", str(out)]
    for method in methods:
        argv += ["--method", method]
    assert main(argv) == 0
    return json.loads(out.read_text())["scenario"]["paper-geo"]


def test_cli_perturbed_monte_carlo_table_json_and_plot(tmp_path, capsys):
    plots = tmp_path / "figs"
    assert main(["--perturb", "harsh", "--scenario", "paper-geo", "--episodes", "2", "--method", "fbl_lq",
                 "--json", str(tmp_path / "p.json"), "--plots", str(plots)]) == 0
    doc = json.loads((tmp_path / "p.json").read_text())["scenario"]["paper-geo"]
    assert doc["perturbation"]["preset"] == "harsh" and doc["perturbation"]["j2"] is True
    assert doc["draws"] == 2 and len(doc["draw_seeds"]) == 2
    entry = doc["methods"]["fbl_lq"]
    for key in ("success_rate", "delta_v_km_s_median", "delta_v_km_s_p90", "position_error_km_p90",
                "velocity_error_km_s_p90", "wall_time_s"):
        assert key in entry
    assert entry["delta_v_km_s_median"] == pytest.approx(statistics.median(entry["delta_v_km_s"]))
    assert (plots / "paper-geo-perturbed-harsh.png").is_file()
    assert "paper-geo under 'harsh': 2 draws" in capsys.readouterr().out


def test_cli_perturbed_runs_are_seeded_and_none_is_the_nominal_flight(tmp_path):
    first = _perturbed(tmp_path, "realistic", "a")
    again = _perturbed(tmp_path, "realistic", "b")
    assert first["methods"] == {k: {**v, "wall_time_s": first["methods"][k]["wall_time_s"]}
                                for k, v in again["methods"].items()}
    other = _perturbed(tmp_path, "realistic", "c", seed=4)
    assert other["methods"]["fuel_optimal"]["delta_v_km_s"] != first["methods"]["fuel_optimal"]["delta_v_km_s"]
    # "none" changes nothing: every draw is the unperturbed episode, bit for bit.
    nominal = _perturbed(tmp_path, "none", "d", methods=("fbl_lq", "fuel_optimal"))
    plain = tmp_path / "plain.json"
    assert main(["--scenario", "paper-geo", "--protocol", "strict", "--method", "fbl_lq", "--method",
                 "fuel_optimal", "--json", str(plain)]) == 0
    plain_methods = json.loads(plain.read_text())["scenario"]["paper-geo"]["methods"]
    for method in ("fbl_lq", "fuel_optimal"):
        flown = nominal["methods"][method]
        assert flown["success_rate"] == 1.0
        assert flown["delta_v_km_s"] == [flown["delta_v_km_s"][0]] * 2
        assert flown["position_error_km"][0] == plain_methods[method]["terminal_error"]["position_km"]


def test_cli_family_under_perturbation_one_draw_per_member(tmp_path):
    out = tmp_path / "family.json"
    assert main(["--family", "random-leo", "--episodes", "2", "--perturb", "realistic", "--method",
                 "sliding_mode_strict", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())["family"]["random-leo"]
    assert doc["perturbation"]["preset"] == "realistic" and doc["episodes"] == 2
    assert doc["summary"]["sliding_mode_strict"]["episodes"] == 2


@pytest.mark.parametrize("argv,message", [
    (["--json", "/no/such/folder/x.json"], "does not exist"),
    (["--json", ""], "empty"),
    (["--family", "random-leo", "--scenario", "paper-leo"], "without --scenario"),
    (["--episodes", "3"], "go with --family or --perturb"),
    (["--split", "train"], "--split goes with --family"),
    (["--perturb", "realistic", "--protocol", "both"], "one protocol"),
    (["--perturb", "gentle"], "invalid choice"),
    (["--family", "random-leo", "--episodes", "0"], "whole number in [1, 10000]"),
    (["--family", "paper-leo"], "invalid choice"),
    (["--method", "warp"], "unknown method"),
])
def test_cli_refuses_bad_arguments_before_any_work(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_refuses_a_directory_as_json_and_a_file_as_plots(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--json", str(tmp_path)])
    assert "is a directory" in capsys.readouterr().err
    existing = tmp_path / "f.png"
    existing.write_text("")
    with pytest.raises(SystemExit):
        main(["--plots", str(existing)])
    assert "not a folder" in capsys.readouterr().err


def test_cli_scenario_file_error_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"scenarios": [_entry(t_f=None)]}))
    with pytest.raises(SystemExit) as info:
        main(["--scenario-file", str(path)])
    assert info.value.code == 2
    assert "missing key 't_f'" in capsys.readouterr().err


# -- the baselines' Python entry points answer bad input with the error family -----------------
def test_baselines_entry_points_reject_bad_input_clearly():
    from baselines.evaluate import evaluate_family
    from baselines.fuel_optimal import FuelOptimalError, fuel_optimal_solution, solve_fuel_optimal
    from baselines.harness import run_episode
    from orbit_env import OrbitEnvInputError

    with pytest.raises(OrbitEnvInputError, match="unknown scenario"):
        solve_fuel_optimal(5)
    with pytest.raises(FuelOptimalError, match="one Scenario at a time"):
        fuel_optimal_solution("random-leo")
    with pytest.raises(FuelOptimalError, match="tol must be"):
        solve_fuel_optimal("paper-geo", tol=float("nan"))
    with pytest.raises(FuelOptimalError, match="max_iter must be"):
        solve_fuel_optimal("paper-geo", max_iter=0)
    with pytest.raises(OrbitEnvInputError, match="predict"):
        run_episode(None, "paper-geo")
    with pytest.raises(ValueError, match="family_id must be one of"):
        evaluate_family("paper-leo", methods=["impulsive"], episodes=1)


def test_the_floor_refuses_a_grid_too_large_to_solve():
    from baselines.fuel_optimal import MAX_STEPS, FuelOptimalError, solve_fuel_optimal
    from orbit_env import SCENARIOS

    fine = SCENARIOS["paper-leo"].replace(control_step=0.1, max_integration_step=0.1)
    assert fine.t_f / fine.control_step > MAX_STEPS
    with pytest.raises(FuelOptimalError, match="longer control step"):
        solve_fuel_optimal(fine)


def test_a_full_disk_is_one_line_and_exit_1_not_a_traceback(tmp_path, monkeypatch, capsys):
    import errno
    import os

    real_fdopen = os.fdopen
    out = tmp_path / "r.json"

    class FullDisk:
        def __init__(self, handle):
            self.file = real_fdopen(handle, "w")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.file.close()

        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fdopen", lambda handle, mode="r", *a, **k: FullDisk(handle) if "w" in mode
                        else real_fdopen(handle, mode, *a, **k))
    code = main(["--scenario", "paper-geo", "--protocol", "strict", "--method", "impulsive", "--json", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "nothing was written" in err
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary one
