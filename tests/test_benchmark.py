"""``orbit-env benchmark --quick`` runs end to end and writes a valid JSON report (no timing checks)."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_benchmark_writes_a_complete_report(tmp_path):
    path = tmp_path / "bench.json"
    command = [sys.executable, "-m", "orbit_env.cli", "benchmark", "--quick", "--json", str(path)]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(path.read_text())
    assert {"machine", "settings", "baseline", "single_env", "batched", "sb3_vec_env", "lambert", "controllers",
            "fuel_optimal", "ppo"} <= set(report)
    assert report["fuel_optimal"]["seconds"] > 0 and report["fuel_optimal"]["delta_v_km_s"] > 0
    machine = report["machine"]
    assert machine["cores"] >= 1 and machine["cpu_model"] and machine["python"] and machine["numpy"]
    assert report["settings"]["quick"] is True
    baseline = report["baseline"]["env_steps_per_s"]
    assert baseline > 0
    measured = [*report["single_env"], *report["batched"], report["lambert"]["scalar"], report["lambert"]["batched"]]
    measured += [row for row in report["sb3_vec_env"] + report["controllers"] + report["ppo"] if "skipped" not in row]
    for row in measured:
        rate = row.get("env_steps_per_s", row.get("solves_per_s"))
        assert rate > 0 and row["x_baseline"] == rate / baseline
    assert {row["num_envs"] for row in report["batched"]} >= {1, 16}
    assert {row["perturbations"] for row in report["batched"]} == {"none", "realistic"}
    # Methods that fail to load are reported as skipped with a note, not dropped.
    assert all(("skipped" in row) or row["env_steps"] > 0 for row in report["controllers"])
    if "torch" in machine and machine["torch"]:
        assert {row["torch_threads"] for row in report["ppo"] if "skipped" not in row} == {1, 2}
