"""Every shipped model loads and flies; the from-scratch ``ppo`` models need nothing of the floor;
a residual row's "network zeroed" twin flies exactly its base on the policy's own grid."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.config import read_run_config  # noqa: E402
from agents.ppo import MODELS_DIR, PPOPolicy, read_run, shipped_residual_zeroed_policy, shipped_robust_zeroed_policy  # noqa: E402
from baselines.harness import run_episode  # noqa: E402
from orbit_env import SCENARIOS, ScenarioFamily  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV_ID_TO_SCENARIO = {"orbit_env/PaperLEO-v0": "paper-leo", "orbit_env/PaperGEO-v0": "paper-geo",
                      "orbit_env/RandomLEO-v0": "random-leo"}
#: Shipped folders whose nominal flight is documented to miss (docs/ppo.md): trained under
#: `realistic`, it learned the propellant model every training draw has.
EXPECTED_NOMINAL_MISSES = {"orbit_env__PaperGEO-v0__realistic"}


def _shipped_folders():
    return sorted(p for p in MODELS_DIR.iterdir() if (p / "model.zip").is_file())


def test_the_models_folder_holds_the_eight_shipped_models():
    assert len(_shipped_folders()) == 8


@pytest.mark.parametrize("folder", _shipped_folders(), ids=lambda p: p.name)
def test_every_shipped_model_loads_and_flies(folder):
    scenario = SCENARIOS[ENV_ID_TO_SCENARIO[read_run_config(folder)["env_id"]]]
    if isinstance(scenario, ScenarioFamily):
        scenario = scenario.member("test", 0)  # its floor is cached: the residual base needs it
    flown = scenario.replace(control_step=read_run(folder)[1].control_step)  # the trained grid
    result = run_episode(PPOPolicy.from_path(folder, flown), flown)
    assert np.isfinite(result.delta_v_km_s) and result.delta_v_km_s > 0
    assert np.all(np.linalg.norm(result.thrusts, axis=-1) <= flown.thrust_limit * (1 + 1e-12))
    assert result.success is (folder.name not in EXPECTED_NOMINAL_MISSES), result.terminal_error


_WITHOUT_FLOOR = """
import sys
# The floor's solver and its plans made unavailable: importing either module fails.
sys.modules["baselines.fuel_optimal"] = None
sys.modules["baselines.floor_plan"] = None
sys.modules["baselines.floor_kalman"] = None
from agents.ppo import shipped_policy
from baselines.harness import run_episode
from orbit_env import SCENARIOS
for name in ("paper-leo", "paper-geo"):
    scenario = shipped_policy.scenario_for_protocol(SCENARIOS[name], "strict")
    result = run_episode(shipped_policy(scenario), scenario)
    print(name, result.success, result.delta_v_km_s)
"""


def test_the_shipped_ppo_models_fly_with_the_floor_solver_unavailable():
    # The method `ppo` is learned from scratch: its inputs are the observation and features
    # computed from it, so it must fly with no floor solver, no plan and no tracking importable.
    result = subprocess.run([sys.executable, "-c", _WITHOUT_FLOOR], capture_output=True, text=True, cwd=ROOT,
                            timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = dict(line.split(" ", 1) for line in result.stdout.strip().splitlines())
    assert set(lines) == {"paper-leo", "paper-geo"}
    assert all(value.startswith("True ") for value in lines.values()), lines


@pytest.mark.parametrize("factory, base, name", [
    (shipped_residual_zeroed_policy, "floor_tracking", "paper-leo"),
    (shipped_residual_zeroed_policy, "floor_tracking", "paper-geo"),
    (shipped_robust_zeroed_policy, "floor_tracking_kf", "paper-leo"),
])
def test_a_zeroed_network_flies_its_base_on_the_policys_grid(factory, base, name):
    # The "network zeroed" row: the same features, normalization and action mapping, the model's
    # output replaced by zeros, which must be the base method flown on the policy's grid to the bit.
    from baselines.methods import load_method

    scenario = factory.scenario_for_protocol(SCENARIOS[name], "strict")
    assert scenario.control_step != SCENARIOS[name].control_step  # the policies' grids are coarser
    policy = factory(scenario)
    assert policy.name.endswith("_zeroed") and policy.network_zeroed
    zeroed = run_episode(policy, scenario)
    alone = run_episode(load_method(base)(scenario), scenario)
    # The Kalman filter reads the observation as the policy does (float32) and the classical
    # method reads float64: there they agree to 1e-5 of the delta-V and 1e-4 of the bound on each
    # thrust (measured: 3e-8 and 1.1e-5), and to the bit on the tracking.
    kalman = base == "floor_tracking_kf"
    assert zeroed.delta_v_km_s == pytest.approx(alone.delta_v_km_s, rel=1e-5 if kalman else 0.0, abs=0.0)
    np.testing.assert_allclose(zeroed.thrusts, alone.thrusts, rtol=0.0,
                               atol=(1e-4 if kalman else 0.0) * alone.scenario.thrust_limit)
    assert zeroed.success and alone.success
