"""Checkpoint selection on held-out starts (agents.heldout): the draws, the rule, the files."""

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.heldout import START_SPREAD, HeldOutError, _better, held_out_starts, main, select  # noqa: E402
from agents.ppo import MODELS_DIR  # noqa: E402
from orbit_env import SCENARIOS  # noqa: E402


def test_held_out_starts_are_seeded_draws_within_the_documented_spread():
    scenario = SCENARIOS["paper-leo"]
    starts = held_out_starts(scenario, 50, seed=7)
    np.testing.assert_array_equal(starts, held_out_starts(scenario, 50, seed=7))
    assert not np.array_equal(starts, held_out_starts(scenario, 50, seed=8))
    x0 = np.array(scenario.initial_state)
    assert np.all(np.abs(starts[:, :3] - x0[:3]) <= np.array(START_SPREAD[:3]))
    circumferential = starts[:, 0] * starts[:, 3] - x0[0] * x0[3]
    assert np.all(np.abs(circumferential) <= START_SPREAD[3] * (1 + 1e-9))
    assert not np.any(np.all(starts == x0, axis=1))  # none is the scored nominal start
    geo = held_out_starts(SCENARIOS["paper-geo"], 5)
    assert np.all(geo[:, 0] == SCENARIOS["paper-geo"].initial_state[0])  # the final-orbit reference's radius
    with pytest.raises(HeldOutError, match="episodes"):
        held_out_starts(scenario, 0)


def test_the_rule_prefers_success_then_less_delta_v_and_without_success_the_smaller_miss():
    a = {"success_rate": 0.9, "mean_delta_v_km_s": 0.40, "mean_miss": 1.0}
    assert _better(a, None)
    assert _better({"success_rate": 1.0, "mean_delta_v_km_s": 0.50, "mean_miss": 1.5}, a)
    assert _better({"success_rate": 0.9, "mean_delta_v_km_s": 0.35, "mean_miss": 1.9}, a)
    assert not _better({"success_rate": 0.8, "mean_delta_v_km_s": 0.30, "mean_miss": 0.5}, a)
    none = {"success_rate": 0.0, "mean_delta_v_km_s": 0.40, "mean_miss": 5.0}
    assert _better({"success_rate": 0.0, "mean_delta_v_km_s": 0.50, "mean_miss": 3.0}, none)
    assert not _better({"success_rate": 0.0, "mean_delta_v_km_s": 0.20, "mean_miss": 80.0}, none)


def test_select_scores_a_run_folder_and_writes_its_choice(tmp_path, capsys):
    run = tmp_path / "geo"
    shutil.copytree(MODELS_DIR / "orbit_env__PaperGEO-v0", run)
    chosen = select(run, episodes=3, progress=False)
    assert chosen["episodes"] == 3 and 0.0 <= chosen["success_rate"] <= 1.0
    assert chosen["nominal"]["success"] is True  # the shipped GEO model flies its nominal episode
    saved = json.loads((run / "heldout_selected.json").read_text())
    assert saved["num_timesteps"] == chosen["num_timesteps"] and saved["start_spread"] == list(START_SPREAD)
    assert (run / "heldout.csv").read_text().startswith("num_timesteps,model,episodes,success_rate")
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path / "nothing")])
    assert exc.value.code == 2 and "not a train.py run folder" in capsys.readouterr().err
