"""``orbit-env evaluate``: the main job.

For now (before the reference controllers land) it prints, per scenario, the Lambert / reference
solution with its impulsive delta-V beside the paper's printed value, and a zero-thrust rollout
through the environment. The controllers join this harness in the next issue.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from baselines.paper import PRINTED_DELTA_V, TABLE1_LAMBERT
from orbit_env import SCENARIOS, OrbitTransferEnv, Scenario, lambert, polar_to_cartesian

PAPER_SCENARIOS = [name for name, s in SCENARIOS.items() if isinstance(s, Scenario)]


def zero_thrust_rollout(scenario: Scenario) -> dict:
    """Coast through the environment to t_f; the final info (terminal error, success, delta-V)."""
    env = OrbitTransferEnv(scenario)
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(2))
    return info


def _relative(ours: float, printed: float) -> str:
    return f"{100.0 * (ours - printed) / printed:+.3f} %"


def report_scenario(name: str) -> None:
    scenario = SCENARIOS[name]
    print(f"== {name}: {scenario.description}")
    print(f"   t_f = {scenario.t_f:.4f} s, |u| <= {scenario.thrust_limit * 1e3:.5f} m/s^2, "
          f"enforced {[n for n, k in zip(('r', 'theta', 'r_dot', 'theta_dot'), scenario.enforced) if k]}")
    if scenario.reference == "lambert":
        r1, _ = polar_to_cartesian(np.array(scenario.initial_state))
        r2, _ = polar_to_cartesian(np.array(scenario.target_state))
        sol = lambert(r1, r2, scenario.t_f, scenario.mu, prograde=scenario.initial_state[3] > 0)
        print(f"   Lambert orbit: a = {sol.a:.4f} km, e = {sol.e:.6f}, nu1 = {math.degrees(sol.nu1):.4f} deg, "
              f"nu2 = {math.degrees(sol.nu2):.4f} deg ({sol.branch} branch, {sol.iterations} Newton iterations)")
        if name == "paper-leo":
            t1 = TABLE1_LAMBERT
            print(f"   paper Table 1: a = {t1['a_km']} km, e = {t1['e']}, nu1 = {t1['nu1_deg']} deg, nu2 = {t1['nu2_deg']} deg")
    else:
        print("   reference: the final orbit through the initial point (one impulsive burn)")
    dv = scenario.reference_trajectory.impulsive_delta_v
    printed = PRINTED_DELTA_V.get(name, {}).get("impulsive")
    line = f"   impulsive delta-V: {dv:.6f} km/s"
    if printed is not None:
        line += f"   (paper {printed} km/s, {_relative(dv, printed)})"
    print(line)
    info = zero_thrust_rollout(scenario)
    err = info["terminal_error"]
    print(f"   zero-thrust rollout to t_f: position error {err['position_km']:.1f} km, "
          f"velocity error {err['velocity_km_s'] * 1e3:.1f} m/s, success {info['success']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="orbit-env evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", action="append", choices=PAPER_SCENARIOS,
                        help="scenario id (repeatable); default: all of the paper's")
    args = parser.parse_args(argv)
    for name in args.scenario or PAPER_SCENARIOS:
        report_scenario(name)
    return 0
