"""The long fuzz (scripts/fuzz.py) in miniature: every category, a few cases each, no violations.

The full run (20,000 cases, README "Reliability") is a script, not a test; this keeps its
categories working and guards the layers above the core (the evaluate command line, training
configs, model files) that tests/test_hostile_input.py does not reach.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

#: Cases per category: enough to reach each category's branches now and then, a few seconds in all.
CASES_PER_CATEGORY = 8


def _load_fuzz():
    path = Path(__file__).resolve().parents[1] / "scripts" / "fuzz.py"
    spec = importlib.util.spec_from_file_location("orbit_env_fuzz", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_fuzz_category_ends_in_a_clear_error_or_a_valid_output():
    fuzz = _load_fuzz()
    assert {"evaluate_cli", "train_config", "model_load"} <= set(fuzz.CATEGORIES)
    report = fuzz.run(CASES_PER_CATEGORY * len(fuzz.CATEGORIES), seed=1, timeout=60.0, progress_every=10**9)
    problems = {kind: {c: e for c, e in report["examples"][kind].items() if e}
                for kind in ("nan_inf", "outside_space", "non_family_exceptions", "hangs")}
    assert report["nan_inf"] == report["outside_space"] == 0, problems
    assert report["non_family_exceptions"] == 0, problems
    assert report["hangs"] == 0, problems
    assert report["family_errors"] > 0 and report["ok"] > 0
