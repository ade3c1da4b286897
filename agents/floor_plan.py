"""The floor's plan in a training run: which hyperparameters read it, and its file in a run folder.

The plan itself (:class:`baselines.floor_plan.FloorPlan`) is the baselines'; a run that uses it
(:func:`uses_floor_plan`) saves it beside its model (:data:`PLAN_FILE`), so flying the model later
does not solve the floor again.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from baselines.floor_plan import _PLANS, FloorPlan, floor_plan
from orbit_env import Scenario

#: The plan a run trained on, saved in its folder (and so beside a shipped model): flying the
#: model later loads it instead of solving the floor again (~15 s for paper-leo).
PLAN_FILE = "floor_plan.npz"


def plan_key(scenario: Scenario) -> str:
    """What a saved plan must match: the scenario's fingerprint, control step and RK4 sub-step."""
    from agents.provenance import scenario_fingerprint

    return f"{scenario_fingerprint(scenario)}/{scenario.control_step!r}/{scenario.max_integration_step!r}"


def save_plan(folder: str | Path, scenario: Scenario) -> Path:
    """Write ``scenario``'s plan (:func:`floor_plan`) to ``folder/PLAN_FILE``, atomically."""
    plan = floor_plan(scenario)
    path = Path(folder) / PLAN_FILE
    tmp = path.with_suffix(".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, key=np.array(plan_key(scenario)), times=plan.times, states=plan.states,
                            thrust=plan.thrust, delta_v=np.array(plan.delta_v), step_jacobian=plan.step_jacobian,
                            step_control_jacobian=plan.step_control_jacobian)
    os.replace(tmp, path)
    return path


def preload_plan(folder: str | Path, scenario: Scenario) -> bool:
    """Take ``scenario``'s plan from ``folder/PLAN_FILE`` when the file is there and was made for
    exactly this scenario (:func:`plan_key`); returns whether it was. Anything else is left to
    :func:`floor_plan`, which solves."""
    path = Path(folder) / PLAN_FILE
    if scenario in _PLANS or not path.is_file():
        return scenario in _PLANS
    try:
        with np.load(path) as data:
            if str(data["key"]) != plan_key(scenario):
                return False  # another scenario's plan (e.g. a variant flown): solve this one
            plan = FloorPlan.build(scenario, data["times"], data["states"], data["thrust"], float(data["delta_v"]),
                                   data["step_jacobian"], data["step_control_jacobian"])
    except (OSError, KeyError, ValueError, TypeError, IndexError, EOFError, zipfile.BadZipFile):
        return False  # unreadable or malformed: solve instead
    _PLANS[scenario] = plan
    return True


