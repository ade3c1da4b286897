"""Single-environment stepping speed through ``gym.make``: median env-steps/s over repeats.

Usage: ``python -m benchmarks.step_speed [--seconds S] [--repeats N] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import gymnasium as gym
import numpy as np

import orbit_env


def machine() -> dict:
    """A short description of the machine the figures come from."""
    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "orbit_env": orbit_env.__version__,
    }


def steps_per_second(env_id: str, seconds: float) -> float:
    """Env-steps/s of ``gym.make(env_id)`` under a constant action, resets included."""
    env = gym.make(env_id)
    env.reset(seed=0)
    action = np.array([0.3, 0.5], dtype=np.float32)
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(1000):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += 1000
    return steps / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="duration of one repeat, s (default 1)")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per environment; the median is reported (default 5)")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    results = {}
    for env_id in orbit_env.ENV_IDS.values():
        runs = [steps_per_second(env_id, args.seconds) for _ in range(args.repeats)]
        results[env_id] = statistics.median(runs)
        print(f"{env_id:26s} {results[env_id]:>10,.0f} env-steps/s (median of {args.repeats})")
    out = {"machine": machine(), "single_env_steps_per_s": results}
    print(json.dumps(out["machine"]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
