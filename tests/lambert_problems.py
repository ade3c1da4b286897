"""Random planar Lambert problems over every branch, for the Lambert tests (one generator for both).

Independent of the solver: the branch boundaries come straight from Lagrange's form of Lambert's
theorem (the paper's Eqs. 5-7), not from orbit_env.lambert's helpers. Units: km, s, rad.
"""

from __future__ import annotations

import math

import numpy as np

from orbit_env.constants import MU_EARTH

BRANCH_CYCLE = ("hyperbolic", "lower", "upper")


def boundary_times(radius1: float, radius2: float, transfer_angle: float, mu: float = MU_EARTH) -> tuple[float, float]:
    """(parabolic time t_p, minimum-energy time t_m), s, of the arc r1 -> r2 sweeping ``transfer_angle``."""
    chord = math.sqrt(radius1**2 + radius2**2 - 2.0 * radius1 * radius2 * math.cos(transfer_angle))
    s = 0.5 * (radius1 + radius2 + chord)
    sign = 1.0 if transfer_angle < math.pi else -1.0
    t_parabolic = math.sqrt(2.0) / 3.0 * (s**1.5 - sign * (s - chord) ** 1.5) / math.sqrt(mu)
    beta = 2.0 * math.asin(math.sqrt((s - chord) / s))
    t_minimum = (0.5 * s) ** 1.5 * (math.pi - sign * (beta - math.sin(beta))) / math.sqrt(mu)
    return t_parabolic, t_minimum


def random_problems(n: int, seed: int, radius_range: tuple[float, float], angle_margin: float) -> list[dict]:
    """``n`` problems; problem i is beyond pi when i is odd and on branch ``BRANCH_CYCLE[(i // 2) % 3]``.

    Each is ``{r1, r2, tof, prograde, expected_branch, transfer_angle}``: radii uniform in
    ``radius_range``, the transfer angle uniform within ``angle_margin`` of neither 0 nor pi (on
    its side of pi), either direction, a random start angle, and a time of flight inside its
    branch, kept off the boundaries by a few percent.
    """
    rng = np.random.default_rng(seed)
    problems = []
    for index in range(n):
        radius1, radius2 = rng.uniform(*radius_range, size=2)
        transfer_angle = rng.uniform(angle_margin, math.pi - angle_margin) + (math.pi if index % 2 else 0.0)
        prograde = bool(rng.integers(2))
        start = rng.uniform(0.0, 2.0 * math.pi)
        end = start + (transfer_angle if prograde else -transfer_angle)
        t_parabolic, t_minimum = boundary_times(radius1, radius2, transfer_angle)
        branch = BRANCH_CYCLE[(index // 2) % 3]
        u = rng.uniform()
        if branch == "hyperbolic":
            tof = t_parabolic * (0.05 + 0.93 * u)
        elif branch == "lower":
            tof = t_parabolic + (t_minimum - t_parabolic) * (0.02 + 0.96 * u)
        else:
            tof = t_minimum * (1.01 + 3.0 * u)
        problems.append({"r1": radius1 * np.array([math.cos(start), math.sin(start)]),
                         "r2": radius2 * np.array([math.cos(end), math.sin(end)]), "tof": tof,
                         "prograde": prograde, "expected_branch": branch, "transfer_angle": transfer_angle})
    return problems
