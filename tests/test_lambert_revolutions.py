"""Lambert arcs of many revolutions and the planar half revolution (orbit_env.lambert, Izzo's variable).

Checked by a second method each: the paper's Lagrange solver on single revolutions, independent
Cartesian propagation (SciPy's DOP853, no orbit_env dynamics) for every arc with its swept angle
counted, a scan of Lagrange's time equation for the least time of M revolutions, and Hohmann's
closed form at theta = pi. Units: km, s, rad, km/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from orbit_env.constants import MU_EARTH
from orbit_env.lambert import REVOLUTION_BRANCHES, LambertError, _solve_izzo, lambert
from orbit_env.scenarios import hohmann_delta_v

# Independent propagation: 1e-12 relative over a few revolutions keeps the arrival within
# metres of r2; the tolerances below are the integrator's, not the solver's.
ARRIVAL_TOLERANCE_KM = 1e-3
ARRIVAL_VELOCITY_TOLERANCE_KM_S = 1e-6


def _fly(r1, v1, tof):
    """(position, velocity at tof, angle swept, rad, counter-clockwise positive) by DOP853 in
    Cartesian, the swept angle integrated alongside (d angle/dt = (x v_y - y v_x) / r^2), so
    that a close periapsis pass is counted exactly."""
    def two_body(_, y):
        r_squared = y[0] ** 2 + y[1] ** 2
        return [y[2], y[3], *(-MU_EARTH * y[:2] / r_squared**1.5), (y[0] * y[3] - y[1] * y[2]) / r_squared]

    result = solve_ivp(two_body, (0.0, tof), [*r1, *v1, 0.0], method="DOP853", rtol=1e-12, atol=1e-10)
    return result.y[:2, -1], result.y[2:4, -1], result.y[4, -1]


def _position(radius, angle):
    return radius * np.array([math.cos(angle), math.sin(angle)])


def _circular_period(radius):
    return 2.0 * math.pi * math.sqrt(radius**3 / MU_EARTH)


def _lagrange_least_time(radius1, radius2, transfer_angle, revolutions):
    """The least time of flight of ``revolutions`` whole turns plus ``transfer_angle``, s: Lagrange's
    equation sqrt(mu) t = a^(3/2) [2 pi M + (alpha - sin alpha) - (beta - sin beta)] scanned over the
    semimajor axis a > s/2 on both alpha branches (the solver's own minimum is found otherwise)."""
    chord = math.sqrt(radius1**2 + radius2**2 - 2.0 * radius1 * radius2 * math.cos(transfer_angle))
    s = 0.5 * (radius1 + radius2 + chord)
    a = 0.5 * s * (1.0 + np.geomspace(1e-9, 50.0, 400_001))
    alpha0 = 2.0 * np.arcsin(np.sqrt(s / (2.0 * a)))
    beta = 2.0 * np.arcsin(np.sqrt((s - chord) / (2.0 * a)))
    if transfer_angle > math.pi:
        beta = -beta
    times = [np.sqrt(a**3 / MU_EARTH) * (2.0 * math.pi * revolutions + (alpha - np.sin(alpha)) - (beta - np.sin(beta)))
             for alpha in (alpha0, 2.0 * math.pi - alpha0)]
    return float(min(t.min() for t in times))


def test_izzo_path_equals_the_papers_lagrange_solver_on_single_revolutions():
    # Two methods, one answer: 300 random problems over every branch and both directions.
    rng = np.random.default_rng(20261223)
    worst = 0.0
    for _ in range(300):
        radius1, radius2 = rng.uniform(6600.0, 42000.0, 2)
        r1, r2 = _position(radius1, rng.uniform(0, 2 * math.pi)), _position(radius2, rng.uniform(0, 2 * math.pi))
        prograde = bool(rng.integers(2))
        tof = rng.uniform(0.05, 3.0) * _circular_period(0.5 * (radius1 + radius2))
        paper = lambert(r1, r2, tof, prograde=prograde)
        izzo = _solve_izzo(*r1, *r2, tof, MU_EARTH, prograde, 0, None, 100)
        scale = np.linalg.norm(paper.v1)
        worst = max(worst, np.abs(paper.v1 - izzo.v1).max() / scale, np.abs(paper.v2 - izzo.v2).max() / scale)
        assert izzo.branch == paper.branch or abs(paper.a / izzo.a - 1.0) < 1e-9
        assert izzo.p == pytest.approx(paper.p, rel=1e-9) and izzo.e == pytest.approx(paper.e, rel=1e-7, abs=1e-9)
    assert worst < 1e-10


@pytest.mark.parametrize("revolutions", [1, 2, 3])
@pytest.mark.parametrize("prograde", [True, False])
def test_multi_revolution_arcs_reach_r2_after_sweeping_their_turns(revolutions, prograde):
    rng = np.random.default_rng([revolutions, prograde])
    for _ in range(4):
        radius1, radius2 = rng.uniform(6600.0, 12000.0, 2)
        r1, r2 = _position(radius1, rng.uniform(0, 2 * math.pi)), _position(radius2, rng.uniform(0, 2 * math.pi))
        tof = (revolutions + rng.uniform(0.4, 1.5)) * _circular_period(0.5 * (radius1 + radius2))
        arcs = [lambert(r1, r2, tof, prograde=prograde, revolutions=revolutions, branch=b) for b in REVOLUTION_BRANCHES]
        assert not np.allclose(arcs[0].v1, arcs[1].v1)  # two distinct arcs
        for arc in arcs:
            position, velocity, swept = _fly(r1, arc.v1, tof)
            assert np.linalg.norm(position - r2) < ARRIVAL_TOLERANCE_KM
            assert np.linalg.norm(velocity - arc.v2) < ARRIVAL_VELOCITY_TOLERANCE_KM_S
            expected = (arc.transfer_angle + 2.0 * math.pi * revolutions) * (1.0 if prograde else -1.0)
            assert swept == pytest.approx(expected, abs=1e-6)
            assert arc.revolutions == revolutions and 0.0 < arc.e < 1.0


@pytest.mark.parametrize(("radius2", "angle", "revolutions"), [(7400.0, 2.99, 2), (7000.0, 0.3, 1), (9000.0, 4.0, 3)])
def test_the_least_time_of_m_revolutions_matches_a_scan_of_lagranges_equation(radius2, angle, revolutions):
    radius1 = 7000.0
    least = _lagrange_least_time(radius1, radius2, angle, revolutions)
    r1, r2 = _position(radius1, 0.0), _position(radius2, angle)
    for branch in REVOLUTION_BRANCHES:
        # The scan's grid is fine to ~1e-7 relative near the minimum; 1e-5 either side decides.
        lambert(r1, r2, least * (1.0 + 1e-5), revolutions=revolutions, branch=branch)
        with pytest.raises(LambertError, match=f"shortest {revolutions}-revolution arc"):
            lambert(r1, r2, least * (1.0 - 1e-5), revolutions=revolutions, branch=branch)


@pytest.mark.parametrize("prograde", [True, False])
def test_half_revolution_in_the_plane_is_hohmanns_transfer(prograde):
    # theta = pi exactly: the 3-D f-g formulas are singular, the planar arc is not. At the Hohmann
    # time the arc is the Hohmann ellipse: its two impulses are Hohmann's closed form.
    radius1, radius2 = 6600.0, 6800.0
    tof = math.pi * math.sqrt((0.5 * (radius1 + radius2)) ** 3 / MU_EARTH)
    r1, r2 = np.array([radius1, 0.0]), np.array([-radius2, 0.0])
    arc = lambert(r1, r2, tof, prograde=prograde)
    turn = 1.0 if prograde else -1.0
    v_start = np.array([0.0, turn * math.sqrt(MU_EARTH / radius1)])
    v_end = np.array([0.0, -turn * math.sqrt(MU_EARTH / radius2)])
    cost = np.linalg.norm(arc.v1 - v_start) + np.linalg.norm(v_end - arc.v2)
    assert cost == pytest.approx(hohmann_delta_v(radius1, radius2), rel=1e-12)
    assert arc.transfer_angle == pytest.approx(math.pi, abs=1e-15)
    position, velocity, swept = _fly(r1, arc.v1, tof)
    assert np.linalg.norm(position - r2) < ARRIVAL_TOLERANCE_KM
    assert swept == pytest.approx(turn * math.pi, abs=1e-6)
    # Off the Hohmann time the half revolution is still one arc, on either side of a_m.
    for factor in (0.7, 1.4):
        other = lambert(r1, r2, factor * tof, prograde=prograde)
        position, _, _ = _fly(r1, other.v1, factor * tof)
        assert np.linalg.norm(position - r2) < ARRIVAL_TOLERANCE_KM


def test_whole_turns_with_two_radii_are_refused_clearly():
    # theta = 0 (mod 2 pi) with r1 != r2: no conic joins the points, only a rectilinear arc.
    with pytest.raises(LambertError, match="collinear with the focus on one ray"):
        lambert(np.array([7000.0, 0.0]), np.array([7400.0, 0.0]), 20000.0, revolutions=2, branch="left")


@pytest.mark.parametrize(("keywords", "message"), [
    (dict(revolutions=-1), "revolutions"),
    (dict(revolutions=1.5, branch="left"), "revolutions"),
    (dict(revolutions=True, branch="left"), "revolutions"),
    (dict(revolutions=10**6, branch="left"), "revolutions"),
    (dict(revolutions=1), "branch"),
    (dict(revolutions=1, branch="upper"), "branch"),
    (dict(branch="left"), "branch must be None"),
])
def test_bad_revolutions_or_branch_get_a_clear_error(keywords, message):
    with pytest.raises(LambertError, match=message):
        lambert(np.array([7000.0, 0.0]), np.array([0.0, 7400.0]), 20000.0, **keywords)


@pytest.mark.parametrize("tof", [1e9, 1e13, 1e16])
def test_regression_very_long_half_revolutions_answer_or_refuse_in_the_family(tof):
    # The fuzzer's cases 5263 and 7495 (2026-12-23): near theta = pi with a long time of flight the
    # search for Izzo's x ran to x = -1 exactly and divided by zero.
    r1, r2 = np.array([7000.0, 0.0]), 7e6 * np.array([math.cos(math.pi - 1e-12), math.sin(math.pi - 1e-12)])
    try:
        arc = lambert(r1, r2, tof)
    except LambertError:
        return
    assert np.isfinite(arc.v1).all() and np.isfinite(arc.v2).all()
