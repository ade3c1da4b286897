"""How long the minimum-fuel floor takes from scratch on the transfers issue #10 names.

Cases (all on 1 s grids, the cache bypassed):

* ``paper-leo``: Example 1, 6778 -> 7378 km, 2,783 steps;
* ``inward-mirror``: Example 1 reversed, 7378 -> 6778 km, same time and angle rate;
* ``raise-6900-7400``: 6900 -> 7400 km over 3.03 rad in 2,900 s at 0.1 g;
* ``leo-geo-5h``: 6778 -> 42164 km in 5 h at 1 g, polar angle free (18,000 steps).

Usage: ``python -m benchmarks.floor_speed [--case NAME ...] [--independent] [--json PATH]``.
Prints one line per case (wall time, delta-V, the grids it was solved on) and, with ``--json``,
writes them with the machine's description. ``--independent`` also solves each case by the
independent N-burn shooting of ``tests/independent_min_fuel.py`` (SciPy only) and reports the
relative difference. The README quotes the figures with the machine that made them.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

from orbit_env import SCENARIOS, Scenario, circular_state
from orbit_env.constants import G0, MU_EARTH
from orbit_env.cli import check_output_argument, write_results_json


def cases() -> dict[str, Scenario]:
    """The transfers of the speed targets, by name."""
    leo = SCENARIOS["paper-leo"]
    mean_rate = math.sqrt(MU_EARTH / 7078.0**3)
    return {
        "paper-leo": leo,
        "inward-mirror": leo.replace(name="inward-mirror", initial_state=circular_state(7378.0),
                                     target_state=circular_state(6778.0, mean_rate * leo.t_f)),
        # The README's scenario file (its rounded angular rates), on a 1 s grid.
        "raise-6900-7400": Scenario(
            name="raise-6900-7400", initial_state=(6900.0, 0.0, 0.0, 0.00110153),
            target_state=(7400.0, 3.02836, 0.0, 0.00099179), t_f=2900.0, thrust_limit=0.1 * G0,
            control_step=1.0, max_integration_step=1.0),
        "leo-geo-5h": Scenario(
            name="leo-geo-5h", initial_state=circular_state(6778.0),
            target_state=circular_state(42164.0, 3.0), t_f=5 * 3600.0, thrust_limit=1.0 * G0,
            control_step=1.0, max_integration_step=1.0, enforced=(True, False, True, True)),
    }


def _grids(stages: dict, n_steps: int) -> list[int]:
    """The grids a solve went through, coarsest first."""
    coarse = stages.get("coarse")
    return ([] if coarse is None else _grids(coarse["stages"], coarse["n_steps"])) + [n_steps]


def run_case(name: str, scenario: Scenario, progress: bool, independent: bool) -> dict:
    from baselines.fuel_optimal import solve_fuel_optimal

    started = time.perf_counter()
    solution = solve_fuel_optimal(scenario, progress=progress)
    seconds = time.perf_counter() - started
    row = {"case": name, "steps": solution.stats["n_steps"], "seconds": round(seconds, 2),
           "delta_v_km_s": solution.delta_v, "burns": len(solution.burns),
           "grids": _grids(solution.stats["stages"], solution.stats["n_steps"]),
           "primer_violation": solution.stats["primer_violation"]}
    if independent:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        import independent_min_fuel

        started = time.perf_counter()
        other = independent_min_fuel.solve_independent(scenario)
        row["independent_delta_v_km_s"] = other.delta_v
        row["independent_seconds"] = round(time.perf_counter() - started, 2)
        row["relative_difference"] = (solution.delta_v - other.delta_v) / other.delta_v
    return row


def main(argv: list[str] | None = None) -> int:
    table = cases()
    parser = argparse.ArgumentParser(prog="python -m benchmarks.floor_speed", description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", action="append", choices=sorted(table), help="a case to run (repeatable; default all)")
    parser.add_argument("--json", metavar="PATH", help="write the results as JSON")
    parser.add_argument("--progress", action="store_true", help="print the solver's progress lines")
    parser.add_argument("--independent", action="store_true",
                        help="also solve each case by the independent N-burn shooting (tests/independent_min_fuel.py)")
    args = parser.parse_args(argv)
    check_output_argument(parser, "--json", args.json)  # before the solves
    results = []
    for name in args.case or list(table):
        row = run_case(name, table[name], args.progress, args.independent)
        results.append(row)
        line = (f"{name:16s} {row['steps']:6d} steps  {row['seconds']:8.2f} s  delta-V {row['delta_v_km_s']:.9f} km/s  "
                f"{row['burns']} burns  grids {' -> '.join(map(str, row['grids']))}")
        if args.independent:
            line += f"  independent {row['independent_delta_v_km_s']:.9f} km/s ({row['relative_difference']:+.2e})"
        print(line, flush=True)
    if args.json:
        report = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                              "python": platform.python_version(), "load_average": os.getloadavg()},
                  "results": results}
        write_results_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
