"""Both starts of the minimum-fuel solver on every tenth member of each family's test split.

The solver's first start (throttle x direction) is what produced the cached floors; this flies
the second start (the smoothing continuation) on the same members and reports how far the two
optima are apart, as evidence that the cached floors are not a poor local optimum of one start.

    .venv/bin/python scripts/floor_starts.py --json docs/floor_starts.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import baselines.fuel_optimal as fo  # noqa: E402
from orbit_env import SCENARIOS, ScenarioFamily  # noqa: E402


def second_start_delta_v(scenario) -> float:
    """Delta-V (km/s) of the smoothing-continuation start, polished and checked like the first."""
    tx = fo._Transcription(scenario)
    options = fo._ipopt_options(1e-10, 3000, False)
    stages: dict = {}
    states, a = fo._energy_stage(tx, options, stages)
    states, a, lam = fo._smoothing_stage(tx, options, stages, states, a)
    states, throttle, angle, lam, _ = fo._polish_stage(tx, options, stages, states, a, lam)
    fo._check_necessary_conditions(tx, states, throttle, angle, lam)
    return float(np.sum(np.clip(throttle, 0.0, 1.0) * np.diff(tx.times))) * scenario.thrust_limit

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=10, help="every N-th test member (default 10)")
    parser.add_argument("--json", default="floor_starts.json", help="where to write the records")
    args = parser.parse_args(argv)
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    records = []
    for name, family in SCENARIOS.items():
        if not isinstance(family, ScenarioFamily):
            continue
        for index in range(0, fo.TEST_SPLIT_SIZE, args.every):
            scenario = family.member("test", index)
            cached = fo.load_family_solution(scenario)
            started = time.perf_counter()
            try:
                second = second_start_delta_v(scenario)
            except fo.FuelOptimalError as exc:
                second, note = None, str(exc)
            else:
                note = ""
            relative = None if second is None or cached is None else (second - cached.delta_v) / cached.delta_v
            records.append({"member": scenario.name, "cached_km_s": None if cached is None else cached.delta_v,
                            "second_start_km_s": second, "relative": relative,
                            "seconds": time.perf_counter() - started, "note": note})
            print(records[-1], file=sys.stderr, flush=True)
    Path(args.json).write_text(json.dumps(records, indent=1))
    worst = max((abs(r["relative"]) for r in records if r["relative"] is not None), default=None)
    print(f"{len(records)} members, largest |relative difference| {worst}; wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
