"""The ``orbit-env`` command line.

The core package owns the entry point but not every command: ``evaluate`` lives in ``baselines``
and is named here by module path, resolved only when that command runs (the way Gymnasium names
environment entry points), so importing ``orbit_env`` never imports ``baselines`` or ``agents``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: command -> ("module:function", one-line help). Each function takes the remaining argv.
COMMANDS: dict[str, tuple[str, str]] = {
    "benchmark": ("benchmarks.run:main", "measure the speed of stepping, batched stepping, Lambert, controllers and PPO"),
    "evaluate": ("baselines.evaluate:main", "run the reference methods on the paper's scenarios and print the table"),
    "scenarios": ("orbit_env.cli:list_scenarios", "list the registered scenarios and Gymnasium ids"),
}


def list_scenarios(argv: list[str]) -> int:
    """Print each registered scenario with its Gymnasium id, reference and impulsive delta-V."""
    argparse.ArgumentParser(prog="orbit-env scenarios", description=COMMANDS["scenarios"][1]).parse_args(argv)
    import math

    from orbit_env import ENV_IDS, SCENARIOS, Scenario

    for name, scenario in SCENARIOS.items():
        print(f"{name:12s} {ENV_IDS[name]:26s} {scenario.description}")
        if not isinstance(scenario, Scenario):
            continue
        print(f"{'':12s} t_f = {scenario.t_f:.4f} s, |u| <= {scenario.thrust_limit * 1e3:.5f} m/s^2, "
              f"control step {scenario.control_step} s, reference: {scenario.reference}")
        sol = scenario.reference_trajectory.lambert_solution
        if sol is not None:
            print(f"{'':12s} Lambert orbit: a = {sol.a:.4f} km, e = {sol.e:.6f}, "
                  f"nu1 = {math.degrees(sol.nu1):.4f} deg, nu2 = {math.degrees(sol.nu2):.4f} deg "
                  f"({sol.branch} branch, {sol.iterations} Newton iterations)")
        print(f"{'':12s} impulsive delta-V: {scenario.reference_trajectory.impulsive_delta_v:.6f} km/s")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="orbit-env",
        description="orbit-env: thrust-bounded orbital maneuvers after Lee & Cochran (1997).",
        epilog="Run 'orbit-env COMMAND --help' for a command's options.",
    )
    parser.add_argument("command", choices=sorted(COMMANDS), help="; ".join(f"{k}: {v[1]}" for k, v in sorted(COMMANDS.items())))
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    args = parser.parse_args(argv[:1])
    module_name, function_name = COMMANDS[args.command][0].split(":")
    function = getattr(importlib.import_module(module_name), function_name)
    return int(function(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
