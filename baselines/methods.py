"""The method registry: every reference method by name, and how a name becomes its factory.

Shared by ``orbit-env evaluate`` (:mod:`baselines.evaluate`) and the Monte-Carlo tables
(:mod:`baselines.monte_carlo`), which both build methods by name and print them in one column.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

#: Built-in methods, in report order: name -> "module:attribute".
METHODS: dict[str, str] = {
    "impulsive": "baselines.impulsive:ImpulsiveLambert",
    "min_energy": "baselines.min_energy:MinimumEnergyController",
    "fbl_lq": "baselines.fbl_lq:FeedbackLinearizationLQ",
    "sliding_mode": "baselines.sliding_mode:SlidingModeController",
    "sliding_mode_strict": "baselines.sliding_mode:StrictSlidingModeController",
    "fuel_optimal": "baselines.fuel_optimal:FuelOptimalController",
    "floor_tracking": "baselines.floor_plan:FloorTrackingController",
    "floor_tracking_kf": "baselines.floor_kalman:FloorKalmanController",
    "q_law": "baselines.q_law:QLawController",
}
ENTRY_POINT_GROUP = "orbit_env.methods"
#: Methods named ``model:PATH`` (``--model PATH``) fly a trained model's file: this factory, imported
#: only when one is asked for (the learning stack stays out of the baselines).
MODEL_METHOD_PREFIX = "model:"
MODEL_METHOD = "agents.ppo:RunPolicies"


def missing_extras(name: str) -> dict[str, list[str]]:
    """For the method ``name``: each extra its entry point names (``ppo = "agents.ppo:... [rl]"``)
    whose requirements are not all installed, with the missing ones (:func:`orbit_env.cli.missing_extras`)."""
    from orbit_env.cli import missing_extras as of_entry

    entry = next((e for e in entry_points(group=ENTRY_POINT_GROUP) if e.name == name), None)
    return of_entry(entry) if entry is not None else {}


def available_methods() -> dict[str, str]:
    """Built-in methods plus those other installed packages register as entry points."""
    methods = dict(METHODS)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        methods.setdefault(entry.name, f"{entry.module}:{entry.attr}")  # (the value without its [extras])
    return methods


def load_method(name: str):
    """The class or factory registered as ``name`` (``model:PATH``: the model file's, see MODEL_METHOD)."""
    if isinstance(name, str) and name.startswith(MODEL_METHOD_PREFIX):
        module_name, attribute = MODEL_METHOD.split(":")
        return getattr(importlib.import_module(module_name), attribute)(name[len(MODEL_METHOD_PREFIX):])
    methods = available_methods()
    if name not in methods:
        raise ValueError(f"unknown method {name!r}; known: {list(methods)}")
    module_name, attribute = methods[name].split(":")
    return getattr(importlib.import_module(module_name), attribute)


def method_column_width(names, minimum: int = 20) -> int:
    """Width of a table's method column: the longest name, at least ``minimum`` (a user's
    ``model:/path/to/run`` is often longer than any built-in method's)."""
    return max([minimum, *(len(str(name)) for name in names)])
