"""Tests of orbit_env.lambert: the paper's Table 1 arc, independent propagation, input errors.

Units: km, s, rad, km/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from orbit_env.constants import MU_EARTH
from baselines.paper import PRINTED_DELTA_V, TABLE1_LAMBERT
from lambert_problems import boundary_times, random_problems
from orbit_env.lambert import LambertError, LambertSolution, lambert

# --------------------------------------------------------------------------------------------
# Lee & Cochran (1997), Table 1: example 1, LEO circular 6778 km -> circular 7378 km.
# --------------------------------------------------------------------------------------------

TABLE1_R1 = 6778.0  # km, polar angle 0
TABLE1_R2 = 7378.0  # km
TABLE1_THETA_F_PRINTED = 2.9496  # rad, as printed
TABLE1_TOF_PRINTED = TABLE1_LAMBERT["t_f_s"]  # s, as printed
# The printed 2.9496 rad is 169 deg rounded (169 deg = 2.949606 rad), and the paper defines t_f as
# the coasting time to that polar angle on the intermediate circular orbit of radius
# (6778 + 7378)/2 = 7078 km. With these exact inputs every Table 1 number is reproduced (and the
# arc no longer depends on mu: t_f and Lambert's equation both scale as 1/sqrt(mu)); with the
# rounded 2.9496 rad the initial true anomaly comes out 5.6686 deg, with 2782.0 s 5.6611 deg.
TABLE1_THETA_F_EXACT = math.radians(169.0)
TABLE1_INTERMEDIATE_RADIUS = 0.5 * (TABLE1_R1 + TABLE1_R2)
TABLE1_TOF_EXACT = TABLE1_THETA_F_EXACT / math.sqrt(MU_EARTH / TABLE1_INTERMEDIATE_RADIUS**3)

# The printed values, from their one home (baselines/paper.py).
PAPER_SEMIMAJOR_AXIS = TABLE1_LAMBERT["a_km"]
PAPER_ECCENTRICITY = TABLE1_LAMBERT["e"]
PAPER_NU1_DEG = TABLE1_LAMBERT["nu1_deg"]
PAPER_NU2_DEG = TABLE1_LAMBERT["nu2_deg"]
PAPER_LAMBERT_DELTA_V = PRINTED_DELTA_V["paper-leo"]["impulsive"]  # km/s, Table 3, LO

# Tolerances: half a unit in the last printed digit of each paper value.
SEMIMAJOR_AXIS_TOL = 0.05  # km; printed to 0.1 km
ECCENTRICITY_TOL = 5e-7  # printed to 6 decimals
NU1_TOL_DEG = 5e-5  # printed to 4 decimals
NU2_TOL_DEG = 5e-3  # printed to 2 decimals
# Table 3's impulsive delta-V is compared within 1 %: it is not reproduced to its printed digits
# (0.324135 km/s here; see test_table1_two_burn_delta_v).
DELTA_V_RELATIVE_TOL = 0.01


def _table1_positions(final_polar_angle: float) -> tuple[np.ndarray, np.ndarray]:
    r1 = np.array([TABLE1_R1, 0.0])
    r2 = TABLE1_R2 * np.array([math.cos(final_polar_angle), math.sin(final_polar_angle)])
    return r1, r2


def _two_burn_delta_v(solution: LambertSolution, final_polar_angle: float) -> float:
    """|v1 - v_circ(r1)| + |v_circ(r2) - v2|, circular velocities along +theta, km/s."""
    v_circular1 = math.sqrt(MU_EARTH / TABLE1_R1) * np.array([0.0, 1.0])
    v_circular2 = math.sqrt(MU_EARTH / TABLE1_R2) * np.array(
        [-math.sin(final_polar_angle), math.cos(final_polar_angle)]
    )
    return float(
        np.linalg.norm(solution.v1 - v_circular1) + np.linalg.norm(v_circular2 - solution.v2)
    )


def test_table1_printed_inputs_reproduce_axis_and_eccentricity() -> None:
    r1, r2 = _table1_positions(TABLE1_THETA_F_PRINTED)
    solution = lambert(r1, r2, TABLE1_TOF_PRINTED, MU_EARTH, prograde=True)
    assert solution.branch == "lower"
    assert abs(solution.a - PAPER_SEMIMAJOR_AXIS) <= SEMIMAJOR_AXIS_TOL
    assert abs(solution.e - PAPER_ECCENTRICITY) <= ECCENTRICITY_TOL
    # The true anomalies are not compared here: they move ~0.4 deg per second of tof, so the
    # printed (rounded) 2782.0 s shifts nu1 to 5.6611 deg. The exact-input test checks them.
    assert math.isclose(solution.transfer_angle, TABLE1_THETA_F_PRINTED, rel_tol=0, abs_tol=1e-12)


def test_table1_exact_intermediate_orbit_time_reproduces_table() -> None:
    r1, r2 = _table1_positions(TABLE1_THETA_F_EXACT)
    solution = lambert(r1, r2, TABLE1_TOF_EXACT, MU_EARTH, prograde=True)
    assert solution.branch == "lower"
    assert abs(solution.a - PAPER_SEMIMAJOR_AXIS) <= SEMIMAJOR_AXIS_TOL
    assert abs(solution.e - PAPER_ECCENTRICITY) <= ECCENTRICITY_TOL
    assert abs(math.degrees(solution.nu1) - PAPER_NU1_DEG) <= NU1_TOL_DEG
    # nu2 = nu1 + theta_f: with the table's own nu1 and the 169 deg polar angle that is
    # 174.6684 deg, which this solution meets to the printed digits of nu1.
    assert abs(math.degrees(solution.nu2) - (PAPER_NU1_DEG + 169.0)) <= NU1_TOL_DEG


@pytest.mark.xfail(
    strict=True,
    reason=(
        "Table 1 prints nu2 = 174.64 deg, but its own nu1 = 5.6684 deg plus the 169 deg transfer "
        "angle is 174.6684 deg (we get 174.66844); 174.64 looks like a misprint of 174.67, or "
        "an acos(Eq. 10) evaluation, which near 180 deg moves 0.02 deg per 0.01 km of p"
    ),
)
def test_table1_final_true_anomaly_as_printed() -> None:
    r1, r2 = _table1_positions(TABLE1_THETA_F_EXACT)
    solution = lambert(r1, r2, TABLE1_TOF_EXACT, MU_EARTH, prograde=True)
    assert abs(math.degrees(solution.nu2) - PAPER_NU2_DEG) <= NU2_TOL_DEG


@pytest.mark.parametrize(
    ("final_polar_angle", "tof"),
    [(TABLE1_THETA_F_EXACT, TABLE1_TOF_EXACT), (TABLE1_THETA_F_PRINTED, TABLE1_TOF_PRINTED)],
    ids=["exact-intermediate-orbit", "printed"],
)
def test_table1_two_burn_delta_v(final_polar_angle: float, tof: float) -> None:
    # We get 0.324135 km/s for both input sets, 0.96 % above Table 3's 0.321066 km/s. The
    # minimum of this two-burn delta-V over every tof for this geometry is 0.324135 km/s (near
    # tof = 2781.9 s), so no Lambert arc between these circular orbits reaches the printed
    # value; the paper must have counted the burns differently.
    r1, r2 = _table1_positions(final_polar_angle)
    solution = lambert(r1, r2, tof, MU_EARTH, prograde=True)
    delta_v = _two_burn_delta_v(solution, final_polar_angle)
    assert abs(delta_v - PAPER_LAMBERT_DELTA_V) <= DELTA_V_RELATIVE_TOL * PAPER_LAMBERT_DELTA_V


# --------------------------------------------------------------------------------------------
# Random geometries: round trip by independent numerical propagation.
# --------------------------------------------------------------------------------------------

SAMPLE_SEED = 19970101
SAMPLE_SIZE = 1200  # split evenly over 3 tof categories x 2 sides of pi
RADIUS_RANGE = (6600.0, 50000.0)  # km
ANGLE_MARGIN = 1e-3  # rad, kept from 0, pi and 2 pi where the f-g solution degenerates

# Propagation: DOP853 on the Cartesian two-body equations.
PROPAGATION_RTOL = 1e-12
PROPAGATION_ATOL = 1e-12  # km and km/s: far below the 1 m miss we require
# Arcs whose closest approach is tiny compared with tof (sweeping nearly 2 pi forces a periapsis
# pass of ~1 m to ~100 km at ~1000 km/s) are integrated one by one with tighter tolerances:
# in a stacked system the RMS error norm would dilute their error among the easy cases.
DEEP_PERIAPSIS_RATIO = 1e4  # tof / sqrt(r_min^3 / mu) above which a case runs alone
DEEP_PERIAPSIS_RTOL = 1e-13
DEEP_PERIAPSIS_ATOL = 1e-15
BATCH_SIZE = 200

POSITION_MISS_TOL = 1e-3  # km: 1 m
VELOCITY_MISS_TOL = 1e-6  # km/s: 1 mm/s


@pytest.fixture(scope="module")
def random_sample() -> list[dict]:
    cases = random_problems(SAMPLE_SIZE, SAMPLE_SEED, RADIUS_RANGE, ANGLE_MARGIN)
    for case in cases:
        case["solution"] = lambert(case["r1"], case["r2"], case["tof"], prograde=case["prograde"])
    return cases


def _propagate(r0: np.ndarray, v0: np.ndarray, tofs: np.ndarray, rtol: float, atol: float):
    """Propagate n two-body states (rows of r0, v0) each for its own tof; returns (r, v) at tof.

    The n problems are one stacked ODE in normalized time tau = t / tof in [0, 1] (each case's
    derivative scaled by its tof), so a single solve_ivp call handles them all.
    """
    y0 = np.hstack([r0, v0]).ravel()

    def derivative(_tau: float, y: np.ndarray) -> np.ndarray:
        state = y.reshape(-1, 4)
        radius = np.hypot(state[:, 0], state[:, 1])
        gravity = -MU_EARTH / radius**3
        rate = np.empty_like(state)
        rate[:, 0:2] = state[:, 2:4]
        rate[:, 2] = gravity * state[:, 0]
        rate[:, 3] = gravity * state[:, 1]
        return (rate * tofs[:, None]).ravel()

    result = solve_ivp(derivative, (0.0, 1.0), y0, method="DOP853", rtol=rtol, atol=atol)
    assert result.success, result.message
    final = result.y[:, -1].reshape(-1, 4)
    return final[:, 0:2], final[:, 2:4]


def _closest_approach(solution: LambertSolution, r1: np.ndarray, r2: np.ndarray) -> float:
    """Smallest radius along the arc, km: periapsis if the arc passes it, else an end point."""
    passes_periapsis = solution.nu1 < 0.0 < solution.nu2 or solution.nu2 > 2.0 * math.pi
    if passes_periapsis:
        return solution.p / (1.0 + solution.e)
    return float(min(np.linalg.norm(r1), np.linalg.norm(r2)))


def test_random_sample_covers_all_branches_sides_and_directions(random_sample: list[dict]) -> None:
    branches = {case["solution"].branch for case in random_sample}
    assert branches == {"lower", "upper", "hyperbolic"}
    for case in random_sample:
        # The solver's branch agrees with t_p and t_m computed here from the paper's formulas.
        assert case["solution"].branch == case["expected_branch"]
    sides = {case["solution"].transfer_angle > math.pi for case in random_sample}
    assert sides == {True, False}
    directions = {case["solution"].prograde for case in random_sample}
    assert directions == {True, False}
    for branch in ("lower", "upper", "hyperbolic"):
        for beyond_pi in (False, True):
            assert any(
                case["solution"].branch == branch
                and (case["solution"].transfer_angle > math.pi) == beyond_pi
                for case in random_sample
            )


def test_random_round_trip_by_propagation(random_sample: list[dict]) -> None:
    assert len(random_sample) >= 1000
    r1 = np.array([case["r1"] for case in random_sample])
    r2 = np.array([case["r2"] for case in random_sample])
    v1 = np.array([case["solution"].v1 for case in random_sample])
    v2 = np.array([case["solution"].v2 for case in random_sample])
    tofs = np.array([case["tof"] for case in random_sample])
    closest = np.array(
        [_closest_approach(case["solution"], case["r1"], case["r2"]) for case in random_sample]
    )
    stiffness = tofs / np.sqrt(closest**3 / MU_EARTH)

    r_final = np.empty_like(r1)
    v_final = np.empty_like(v1)
    easy = np.flatnonzero(stiffness < DEEP_PERIAPSIS_RATIO)
    easy = easy[np.argsort(stiffness[easy])]  # similar step sizes share a batch
    for start in range(0, easy.size, BATCH_SIZE):
        batch = easy[start : start + BATCH_SIZE]
        r_final[batch], v_final[batch] = _propagate(
            r1[batch], v1[batch], tofs[batch], PROPAGATION_RTOL, PROPAGATION_ATOL
        )
    for index in np.flatnonzero(stiffness >= DEEP_PERIAPSIS_RATIO):
        batch = np.array([index])
        r_final[batch], v_final[batch] = _propagate(
            r1[batch], v1[batch], tofs[batch], DEEP_PERIAPSIS_RTOL, DEEP_PERIAPSIS_ATOL
        )

    position_miss = np.linalg.norm(r_final - r2, axis=1)
    velocity_miss = np.linalg.norm(v_final - v2, axis=1)
    worst = int(np.argmax(position_miss))
    assert position_miss.max() < POSITION_MISS_TOL, (
        f"worst miss {position_miss[worst]:.3e} km for case {worst}: {random_sample[worst]}"
    )
    assert velocity_miss.max() < VELOCITY_MISS_TOL, (
        f"worst velocity miss {velocity_miss.max():.3e} km/s"
    )


# Near-parabolic and near-minimum-energy times of flight: either side of the branch boundary
# must give a finite arc that still reaches r2.
NEAR_BOUNDARY_OFFSETS = (-1e-9, -1e-14, 0.0, 1e-14, 1e-9)


@pytest.mark.parametrize("beyond_pi", [False, True], ids=["angle<pi", "angle>pi"])
@pytest.mark.parametrize("boundary", ["parabolic", "minimum-energy"])
def test_branch_boundaries_are_finite_and_reach_r2(beyond_pi: bool, boundary: str) -> None:
    transfer_angle = 4.0 if beyond_pi else 1.2
    r1 = np.array([7000.0, 0.0])
    r2 = 12000.0 * np.array([math.cos(transfer_angle), math.sin(transfer_angle)])
    t_parabolic, t_minimum = boundary_times(7000.0, 12000.0, transfer_angle)
    t_boundary = t_parabolic if boundary == "parabolic" else t_minimum
    tofs = np.array([t_boundary * (1.0 + offset) for offset in NEAR_BOUNDARY_OFFSETS])
    solutions = [lambert(r1, r2, tof) for tof in tofs]
    for solution in solutions:
        assert np.all(np.isfinite(solution.v1)) and np.all(np.isfinite(solution.v2))
        elements = (solution.a, solution.e, solution.p, solution.nu1, solution.nu2)
        assert all(math.isfinite(value) for value in elements)
        if boundary == "parabolic":
            assert solution.e == pytest.approx(1.0, abs=1e-6)
    # The velocities are continuous across the boundary.
    spread = max(np.linalg.norm(s.v1 - solutions[0].v1) for s in solutions)
    assert spread < 1e-5
    r_final, v_final = _propagate(
        np.tile(r1, (tofs.size, 1)),
        np.array([s.v1 for s in solutions]),
        tofs,
        PROPAGATION_RTOL,
        PROPAGATION_ATOL,
    )
    assert np.linalg.norm(r_final - r2, axis=1).max() < POSITION_MISS_TOL
    v2 = np.array([s.v2 for s in solutions])
    assert np.linalg.norm(v_final - v2, axis=1).max() < VELOCITY_MISS_TOL


def test_retrograde_mirrors_prograde() -> None:
    # Mirroring y -> -y turns a counter-clockwise transfer into a clockwise one.
    r1 = np.array([7000.0, 500.0])
    r2 = np.array([-3000.0, 9000.0])
    mirror = np.array([1.0, -1.0])
    for tof in (900.0, 2500.0, 9000.0):
        forward = lambert(r1, r2, tof, prograde=True)
        mirrored = lambert(r1 * mirror, r2 * mirror, tof, prograde=False)
        np.testing.assert_allclose(mirrored.v1, forward.v1 * mirror, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(mirrored.v2, forward.v2 * mirror, rtol=1e-12, atol=1e-12)
        assert mirrored.transfer_angle == pytest.approx(forward.transfer_angle, abs=1e-12)
        assert mirrored.branch == forward.branch


# --------------------------------------------------------------------------------------------
# Consistency of the returned elements with the returned velocities.
# --------------------------------------------------------------------------------------------


def test_solutions_are_finite_and_consistent(random_sample: list[dict]) -> None:
    for case in random_sample:
        solution = case["solution"]
        r1, r2 = case["r1"], case["r2"]
        radius1, radius2 = np.linalg.norm(r1), np.linalg.norm(r2)
        assert np.all(np.isfinite(solution.v1)) and np.all(np.isfinite(solution.v2))
        assert solution.v1.shape == (2,) and solution.v2.shape == (2,)
        assert solution.e >= 0.0 and solution.p > 0.0
        assert -math.pi < solution.nu1 <= math.pi
        assert 0.0 < solution.transfer_angle < 2.0 * math.pi
        assert solution.nu2 == pytest.approx(solution.nu1 + solution.transfer_angle, abs=1e-12)
        assert solution.tof == case["tof"] and solution.iterations >= 0
        assert (solution.a < 0.0) == (solution.branch == "hyperbolic")

        # Specific energy from a and from the velocity (vis-viva).
        energy_from_velocity = 0.5 * solution.v1 @ solution.v1 - MU_EARTH / radius1
        energy_at_r2 = 0.5 * solution.v2 @ solution.v2 - MU_EARTH / radius2
        energy_scale = MU_EARTH / radius1
        assert abs(energy_from_velocity + MU_EARTH / (2.0 * solution.a)) <= 1e-9 * energy_scale
        assert abs(energy_at_r2 - energy_from_velocity) <= 1e-9 * energy_scale

        # Angular momentum: sign from the direction of motion, magnitude sqrt(mu p).
        h1 = r1[0] * solution.v1[1] - r1[1] * solution.v1[0]
        h2 = r2[0] * solution.v2[1] - r2[1] * solution.v2[0]
        assert (h1 > 0.0) == solution.prograde
        assert h1 == pytest.approx(h2, rel=1e-9)
        assert abs(h1) == pytest.approx(math.sqrt(MU_EARTH * solution.p), rel=1e-9)

        # Eccentricity vector from (r1, v1) against e and the true anomaly.
        v1 = solution.v1
        e_vector = ((v1 @ v1 - MU_EARTH / radius1) * r1 - (r1 @ v1) * v1) / MU_EARTH
        assert np.linalg.norm(e_vector) == pytest.approx(solution.e, rel=1e-8, abs=1e-10)
        for position, nu in ((r1, solution.nu1), (r2, solution.nu2)):
            radius = np.linalg.norm(position)
            # e_vec . r = e r cos(nu); (e_vec x r)_z = +/- e r sin(nu) (minus when clockwise).
            along = e_vector @ position / radius
            across = (e_vector[0] * position[1] - e_vector[1] * position[0]) / radius
            if not solution.prograde:
                across = -across
            scale = max(solution.e, 1.0)
            assert along == pytest.approx(solution.e * math.cos(nu), abs=1e-8 * scale)
            assert across == pytest.approx(solution.e * math.sin(nu), abs=1e-8 * scale)


def test_table1_iterations_are_few() -> None:
    r1, r2 = _table1_positions(TABLE1_THETA_F_EXACT)
    solution = lambert(r1, r2, TABLE1_TOF_EXACT)
    assert 1 < solution.iterations <= 10


def test_random_sample_iterations_stay_low(random_sample: list[dict]) -> None:
    # The asymptotic seeds plus the safeguarded Newton keep every case well below the default cap.
    assert max(case["solution"].iterations for case in random_sample) <= 20


# --------------------------------------------------------------------------------------------
# Bad inputs.
# --------------------------------------------------------------------------------------------

GOOD_R1 = np.array([7000.0, 0.0])
GOOD_R2 = np.array([0.0, 8000.0])
GOOD_TOF = 1500.0


def test_lambert_error_is_value_error() -> None:
    assert issubclass(LambertError, ValueError)


@pytest.mark.parametrize(
    "tof", [0.0, -1.0, -1e-300, math.nan, math.inf, -math.inf, "soon", None], ids=repr
)
def test_bad_time_of_flight_raises(tof: object) -> None:
    with pytest.raises(LambertError, match="tof"):
        lambert(GOOD_R1, GOOD_R2, tof)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "bad_position",
    [
        np.zeros(2),
        np.array([1e-9, 0.0]),
        np.array([math.nan, 7000.0]),
        np.array([math.inf, 7000.0]),
        np.array([7000.0, 0.0, 0.0]),
        np.array([7000.0]),
        np.array([[7000.0, 0.0]]),
        7000.0,
        "origin",
    ],
    ids=["zero", "tiny", "nan", "inf", "3-vector", "1-vector", "2-d", "scalar", "string"],
)
@pytest.mark.parametrize("which", ["r1", "r2"])
def test_bad_position_raises(bad_position: object, which: str) -> None:
    r1, r2 = (bad_position, GOOD_R2) if which == "r1" else (GOOD_R1, bad_position)
    with pytest.raises(LambertError, match=which):
        lambert(r1, r2, GOOD_TOF)


@pytest.mark.parametrize(
    ("r2", "prograde"),
    [
        (np.array([9000.0, 0.0]), True),  # angle 0
        (np.array([9000.0, 0.0]), False),
        (9000.0 * np.array([math.cos(1e-11), math.sin(1e-11)]), True),  # within tolerance of 0
        (9000.0 * np.array([math.cos(1e-11), -math.sin(1e-11)]), True),  # 2 pi - 1e-11
    ],
    ids=["0-pro", "0-retro", "near-0", "near-2pi"],
)
def test_collinear_positions_on_one_ray_raise(r2: np.ndarray, prograde: bool) -> None:
    with pytest.raises(LambertError, match="collinear"):
        lambert(GOOD_R1, r2, GOOD_TOF, prograde=prograde)


@pytest.mark.parametrize(
    ("r2", "prograde"),
    [
        (np.array([-9000.0, 0.0]), True),  # angle pi
        (np.array([-9000.0, 0.0]), False),
        (9000.0 * np.array([math.cos(math.pi - 1e-11), math.sin(math.pi - 1e-11)]), True),
    ],
    ids=["pi-pro", "pi-retro", "near-pi"],
)
def test_half_revolution_is_solved_in_the_plane(r2: np.ndarray, prograde: bool) -> None:
    # Collinear on opposite rays: the 3-D transfer plane is undefined, the planar arc is not
    # (Izzo's variable, tests/test_lambert_revolutions.py); it must reach r2 when propagated.
    solution = lambert(GOOD_R1, r2, GOOD_TOF, prograde=prograde)
    position, velocity = _propagate(GOOD_R1, solution.v1, np.array([GOOD_TOF]), 1e-12, 1e-9)
    assert np.linalg.norm(position[0] - r2) < 1e-3
    assert np.linalg.norm(velocity[0] - solution.v2) < 1e-6


def test_just_outside_collinear_tolerance_is_finite() -> None:
    for angle in (1e-9, math.pi - 1e-9, math.pi + 1e-9, 2.0 * math.pi - 1e-9):
        r2 = 9000.0 * np.array([math.cos(angle), math.sin(angle)])
        solution = lambert(GOOD_R1, r2, GOOD_TOF)
        assert np.all(np.isfinite(solution.v1)) and np.all(np.isfinite(solution.v2))


@pytest.mark.parametrize("mu", [0.0, -MU_EARTH, math.nan, math.inf], ids=repr)
def test_bad_mu_raises(mu: float) -> None:
    with pytest.raises(LambertError, match="mu"):
        lambert(GOOD_R1, GOOD_R2, GOOD_TOF, mu)


@pytest.mark.parametrize("rtol", [0.0, -1e-13, 1.0, math.nan])
def test_bad_rtol_raises(rtol: float) -> None:
    with pytest.raises(LambertError, match="rtol"):
        lambert(GOOD_R1, GOOD_R2, GOOD_TOF, rtol=rtol)


@pytest.mark.parametrize("max_iterations", [0, -3, 2.5], ids=repr)
def test_bad_max_iterations_raises(max_iterations: object) -> None:
    with pytest.raises(LambertError, match="max_iterations"):
        lambert(GOOD_R1, GOOD_R2, GOOD_TOF, max_iterations=max_iterations)  # type: ignore[arg-type]


def test_no_convergence_raises() -> None:
    # Table 1 needs 3 Newton steps from its seeds: fewer allowed must fail loudly, not return
    # an unconverged arc; exactly that many must succeed.
    r1, r2 = _table1_positions(TABLE1_THETA_F_EXACT)
    needed = lambert(r1, r2, TABLE1_TOF_EXACT).iterations
    assert needed > 1
    for max_iterations in range(1, needed):
        with pytest.raises(LambertError, match="converge"):
            lambert(r1, r2, TABLE1_TOF_EXACT, max_iterations=max_iterations)
    assert lambert(r1, r2, TABLE1_TOF_EXACT, max_iterations=needed).iterations == needed
