"""The evaluation harness and the ``orbit-env evaluate`` command."""

import json
import math

import numpy as np
import pytest

from baselines.evaluate import evaluate, main, results_json
from baselines.methods import available_methods, load_method
from baselines.harness import run_episode
from baselines.impulsive import ImpulsiveLambert
from orbit_env import SCENARIOS, OrbitTransferEnv

#: Table 3 / Section VI impulsive ΔV. Example 1 within 1 %: our first-principles figure is 0.96 %
#: above the printed one (see the README: no two-burn transfer between the two circles reaches the
#: printed value). Example 2 within 0.1 %: the printed value has 4 digits.
IMPULSIVE_EXAMPLE1_TOLERANCE = 0.01
IMPULSIVE_EXAMPLE2_TOLERANCE = 0.001


def test_impulsive_delta_v_matches_the_printed_values():
    leo = ImpulsiveLambert("paper-leo").delta_v_analytic
    geo = ImpulsiveLambert("paper-geo").delta_v_analytic
    assert leo == pytest.approx(0.321066, rel=IMPULSIVE_EXAMPLE1_TOLERANCE)
    assert geo == pytest.approx(1.368, rel=IMPULSIVE_EXAMPLE2_TOLERANCE)


def test_every_builtin_method_loads():
    for name in ("impulsive", "min_energy", "sliding_mode", "sliding_mode_strict"):
        assert callable(load_method(name))
    with pytest.raises(ValueError, match="unknown method"):
        load_method("warp_drive")
    assert "ppo" in available_methods()  # contributed by agents through the entry point


def test_strict_protocol_success_claims_hold_and_the_bound_is_kept(paper_episode):
    for scenario_id in ("paper-leo", "paper-geo"):
        scenario = SCENARIOS[scenario_id]
        for method in ("min_energy", "sliding_mode", "sliding_mode_strict"):
            row = paper_episode(method, scenario_id, "strict")
            assert not row.error, row.error
            episode = row.episode
            assert np.all(np.hypot(*episode.thrusts.T) <= scenario.thrust_limit * (1 + 1e-12))
            # The strict protocol counts ΔV over [0, t_f] and success at t_f.
            assert episode.times[-1] == pytest.approx(scenario.t_f)
            if row.success:
                err = episode.scenario.terminal_error(episode.states[-1])
                assert err.position_km <= scenario.position_tolerance
                assert err.velocity_km_s <= scenario.velocity_tolerance
                assert row.delta_v_km_s == pytest.approx(
                    np.sum(np.hypot(*episode.thrusts.T) * np.diff(episode.times)), rel=1e-12
                )


def test_the_command_prints_writes_json_and_figures(tmp_path, capsys):
    path = tmp_path / "results.json"
    plots = tmp_path / "plots"
    assert main(["--scenario", "paper-geo", "--protocol", "paper", "--method", "impulsive",
                 "--method", "sliding_mode", "--json", str(path), "--plots", str(plots)]) == 0
    out = capsys.readouterr().out
    assert "paper-geo, paper protocol" in out and "sliding_mode" in out
    document = json.loads(path.read_text())
    entry = document["scenario"]["paper-geo"]
    assert entry["protocol"] == "paper"
    sliding = entry["methods"]["sliding_mode"]
    assert set(sliding) >= {"delta_v_km_s", "paper_delta_v_km_s", "terminal_error", "success"}
    assert sliding["paper_delta_v_km_s"] == 1.383 and sliding["success"] is True
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["paper-geo-paper-sliding.png", "paper-geo-paper-states.png", "paper-geo-paper-thrust.png"]


def test_both_protocols_nest_the_json_by_protocol():
    results = evaluate(["paper-geo"], ["paper", "strict"], ["impulsive"])
    document = results_json(results)
    assert set(document) == {"paper", "strict"}
    assert document["strict"]["scenario"]["paper-geo"]["protocol"] == "strict"


def test_a_reference_controller_is_scored_by_sb3_evaluate_policy():
    evaluation = pytest.importorskip("stable_baselines3.common.evaluation")
    controller = load_method("sliding_mode_strict")(SCENARIOS["paper-geo"])
    monitor = pytest.importorskip("stable_baselines3.common.monitor")
    mean_reward, _ = evaluation.evaluate_policy(controller, monitor.Monitor(OrbitTransferEnv("paper-geo")), n_eval_episodes=1)
    ours = run_episode(load_method("sliding_mode_strict")(SCENARIOS["paper-geo"]), SCENARIOS["paper-geo"])
    env = OrbitTransferEnv("paper-geo")
    env.reset()
    assert math.isfinite(mean_reward)
    # The episode return is minus ΔV in units of the impulsive ΔV, plus the (tiny) terminal term.
    assert mean_reward == pytest.approx(-ours.delta_v_km_s / env.reference.impulsive_delta_v, abs=1e-3)


def test_tables_widen_the_method_column_for_a_long_model_name():
    # A user's model is the method model:/abs/path/to/run, longer than the built-in names.
    from baselines.evaluate import MethodResult, format_table
    from baselines.monte_carlo import format_perturbed_table

    long_name = "model:/home/someone/experiments/runs/leo-residual/seed4"
    rows = [MethodResult(name, "strict", 0.34, None, {"position_km": 0.5, "velocity_km_s": 5e-4}, True, 1.0,
                         floor_km_s=0.34) for name in ("impulsive", long_name)]
    table = format_table("paper-leo", "strict", rows).splitlines()
    header, data = table[1], table[3:]
    assert all(len(line) == len(header) for line in data), table
    assert all(line.index("0.340000") == data[0].index("0.340000") for line in data)
    perturbed = format_perturbed_table("paper-leo", "realistic", ["not flown", "not flown"], ["ppo", long_name],
                                       draws=1, seed=0, floor=0.34).splitlines()
    assert perturbed[3].index("not run") == perturbed[4].index("not run") == len(long_name) + 1
