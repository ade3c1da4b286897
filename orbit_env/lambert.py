"""Planar, single-revolution Lambert solver (Lagrange's form, Newton on the semimajor axis).

Given two planar positions r1, r2 (km, Cartesian, shape (2,)), a time of flight tof (s) and the
direction of motion, :func:`lambert` finds the two-body (Kepler) coasting arc that leaves r1 and
reaches r2 exactly tof seconds later, sweeping less than one revolution: its velocities at both
ends (km/s), semimajor axis, eccentricity, semi-latus rectum and true anomalies.

Method: S. Lee and J. E. Cochran Jr., "Orbital Maneuvers via Feedback Linearization and
Bang-Bang Control", Journal of Guidance, Control, and Dynamics, 1997, Section III,
Eqs. (5)-(10). Lambert's theorem in Lagrange's form,

    sqrt(mu) t = a^(3/2) [(alpha - sin alpha) - (beta - sin beta)],
    sin(alpha/2) = sqrt(s / 2a),  sin(beta/2) = sqrt((s - c) / 2a),

with c the chord |r2 - r1| and s = (r1 + r2 + c)/2 the semiperimeter (the paper's gamma), is
solved for the semimajor axis a by Newton-Raphson, Eq. (8). The eccentricity follows from Eq. (9),
the velocities from the Lagrange f and g coefficients, the true anomalies from the orbit equation,
Eq. (10), with the sign of the radial velocity.

Branches. Let theta in (0, 2 pi) be the transfer angle swept in the direction of motion and
a_m = s/2 the minimum-energy semimajor axis (alpha = pi there, time t_m).
  * theta > pi: beta -> -beta (the arc goes around the focus).
  * "lower": t_p < tof <= t_m, alpha in (0, pi]. t(a) falls monotonically from t_m at a_m to the
    parabolic time t_p as a -> inf, where
    sqrt(mu) t_p = (sqrt(2)/3) (s^(3/2) -/+ (s - c)^(3/2))   (minus for theta < pi).
  * "upper": tof > t_m, alpha -> 2 pi - alpha; t(a) rises monotonically from t_m to infinity.
  * "hyperbolic": tof <= t_p. With A = -a > 0,
    sqrt(mu) t = A^(3/2) [(sinh alpha - alpha) -/+ (sinh beta - beta)],
    sinh(alpha/2) = sqrt(s / 2A), sinh(beta/2) = sqrt((s - c) / 2A);
    t(A) rises monotonically from 0 (A -> 0) to t_p (A -> inf). Newton runs on A.
Newton starts from the better of two asymptotic seeds, one for each end of the branch
(sqrt(mu) t ~ sqrt(mu) t_m +/- 2 s sqrt(a - a_m) near a_m; t ~ t_p + K/a near the parabola;
sqrt(mu) t ~ 2 pi a^(3/2) far up the upper branch; a straight line at the excess speed for fast
hyperbolas), which typically leaves 3 to 6 iterations. dt/da is infinite at a_m, so each Newton
iteration is kept inside a bracket that holds the root, falling back to bisection when a step
would leave it; the solve therefore always converges on these monotone branches. A tof within
rounding of t_p gives a very large |a| and e within rounding of 1 (the arc is numerically
parabolic), never a NaN.

Numerics. On the elliptic branches the unknown is stored as d = a - a_m (Newton on d is Newton on
a, shifted), so alpha = 2 atan2(sqrt(s), sqrt(2 d)) stays accurate near the minimum-energy
point, where asin(sqrt(s / 2a)) loses half the digits. The triangle identities
(s - r1)(s - r2) = r1 r2 sin^2(theta/2) and s (s - c) = r1 r2 cos^2(theta/2) avoid cancellation in
s - c near theta = pi, and x - sin x, sinh x - x use series for small x. The f-g velocities
divide by g ~ sin(theta), so their relative error grows like eps / |sin(theta)| as r1 and r2
approach collinearity; within 1e-10 rad of 0 or pi the problem is rejected.

Units: km, s, rad, km/s; mu in km^3/s^2. Motion is counter-clockwise (angular momentum +z) when
prograde, clockwise otherwise. Every failure raises :class:`LambertError`.
"""

from __future__ import annotations

import math
import operator
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from orbit_env.constants import MU_EARTH

__all__ = ["LambertError", "LambertSolution", "lambert"]

#: Transfer angles closer than this to 0, pi or 2 pi are rejected, rad: r1 and r2 are then
#: collinear with the focus, the transfer plane is undefined and g = r1 r2 sin(theta)/sqrt(mu p)
#: vanishes, so the f-g velocities do not exist.
COLLINEAR_ANGLE_TOLERANCE = 1e-10

#: Smallest accepted position norm, km. Below it the position is the focus itself for any
#: practical purpose and the transfer angle is meaningless.
MIN_POSITION_NORM = 1e-6

_EPS = np.finfo(float).eps
_TWO_PI = 2.0 * math.pi

# Below this argument x - sin x and sinh x - x are summed as series: the direct differences lose
# about -log10(x^2/6) digits to cancellation, the series loses none.
_SERIES_ARGUMENT_LIMIT = 0.5
_SERIES_TERMS = 10  # x^(2k+1)/(2k+1)! at x = 0.5, k = 10 is ~1e-26, far below eps

# The elliptic lower branch and the hyperbolic branch tend to the parabola as the (shifted)
# semimajor axis goes to infinity; beyond s * this factor t(a) differs from t_p by ~1/factor
# relative, far below rounding, so the solve stops there and calls the arc parabolic.
_PARABOLIC_AXIS_FACTOR = 1e20

# Bisection fallback: when the bracket spans more than this ratio the mean is taken
# geometrically, so that brackets over many decades (near-parabolic, near-minimum-energy) shrink
# in a few steps instead of hundreds.
_GEOMETRIC_BISECTION_RATIO = 4.0


class LambertError(ValueError):
    """Lambert's problem has no solution for the inputs, or the solver failed on them."""


@dataclass(frozen=True)
class LambertSolution:
    """A single-revolution Lambert arc.

    Attributes:
        v1: Cartesian velocity at r1, km/s, shape (2,).
        v2: Cartesian velocity at r2, km/s, shape (2,).
        a: semimajor axis, km (negative for a hyperbolic transfer).
        e: eccentricity.
        p: semi-latus rectum, km.
        nu1: true anomaly at r1, rad, in (-pi, pi].
        nu2: true anomaly at r2, rad; nu2 = nu1 + transfer_angle (may exceed pi).
        transfer_angle: angle swept from r1 to r2 in the direction of motion, rad, in (0, 2 pi).
        tof: time of flight, s.
        iterations: Newton-Raphson iterations used: steps (Newton, or bisection where a
            Newton step would leave the bracket) after the seeds; 0 when a seed already meets
            rtol.
        branch: "lower" (tof at or below the minimum-energy time), "upper" (above it) or
            "hyperbolic".
        prograde: True for counter-clockwise motion (angular momentum along +z).
    """

    v1: np.ndarray
    v2: np.ndarray
    a: float
    e: float
    p: float
    nu1: float
    nu2: float
    transfer_angle: float
    tof: float
    iterations: int
    branch: str
    prograde: bool


# --------------------------------------------------------------------------------------------
# Scalar math helpers (floats only, so a batched version can mirror them term by term).
# --------------------------------------------------------------------------------------------


def _x_minus_sin(x: float) -> float:
    """x - sin(x) without cancellation for small |x|."""
    if abs(x) >= _SERIES_ARGUMENT_LIMIT:
        return x - math.sin(x)
    # x - sin x = x^3/3! - x^5/5! + x^7/7! - ...
    x_squared = x * x
    term = x * x_squared / 6.0
    total = term
    for k in range(2, _SERIES_TERMS + 2):
        term *= -x_squared / ((2 * k) * (2 * k + 1))
        total += term
    return total


def _sinh_minus_x(x: float) -> float:
    """sinh(x) - x without cancellation for small |x|."""
    if abs(x) >= _SERIES_ARGUMENT_LIMIT:
        return math.sinh(x) - x
    # sinh x - x = x^3/3! + x^5/5! + x^7/7! + ...
    x_squared = x * x
    term = x * x_squared / 6.0
    total = term
    for k in range(2, _SERIES_TERMS + 2):
        term *= x_squared / ((2 * k) * (2 * k + 1))
        total += term
    return total


def _parabolic_time_scaled(s: float, c: float, s_minus_c: float, sigma: float) -> float:
    """sqrt(mu) * t_p, km^(3/2): the parabolic time of flight (sigma = +1 for theta < pi)."""
    if sigma > 0.0:
        # s^(3/2) - (s-c)^(3/2) cancels when c << s; rewrite via a^3 - b^3 = (a - b)(...).
        sum_of_cubes_roots = s**1.5 + s_minus_c**1.5
        difference = c * (s * s + s * s_minus_c + s_minus_c * s_minus_c) / sum_of_cubes_roots
        return math.sqrt(2.0) / 3.0 * difference
    return math.sqrt(2.0) / 3.0 * (s**1.5 + s_minus_c**1.5)


def _parabolic_time_slope_scaled(s: float, s_minus_c: float, sigma: float) -> float:
    """K in sqrt(mu) t ~ sqrt(mu) t_p + K / a for |a| -> inf, km^(5/2) (a < 0: hyperbolic).

    From the series x - sin x = x^3/6 - x^5/120 and asin: it seeds Newton for near-parabolic
    arcs, where t(a) is nearly flat.
    """
    return 0.4 * ((0.5 * s) ** 2.5 - sigma * (0.5 * s_minus_c) ** 2.5)


def _elliptic_time_scaled(
    d: float, s: float, c: float, s_minus_c: float, sigma: float, upper: bool
) -> tuple[float, float]:
    """sqrt(mu) t (km^(3/2)) and its derivative with respect to a (km^(1/2)), elliptic arc.

    Args:
        d: a - a_m, km (>= 0), with a_m = s/2.
        s: semiperimeter, km.
        c: chord, km.
        s_minus_c: s - c, km (computed without cancellation by the caller).
        sigma: +1 for a transfer angle below pi, -1 above (beta -> -beta).
        upper: True on the upper branch (alpha -> 2 pi - alpha).
    """
    a = 0.5 * s + d
    # sin(alpha0/2) = sqrt(s/2a), cos(alpha0/2) = sqrt(2d/2a): atan2 keeps alpha0 exact near pi.
    alpha0 = 2.0 * math.atan2(math.sqrt(s), math.sqrt(2.0 * d))
    beta0 = 2.0 * math.atan2(math.sqrt(s_minus_c), math.sqrt(c + 2.0 * d))
    alpha_term = _x_minus_sin(alpha0)
    if upper:
        # (2 pi - alpha0) - sin(2 pi - alpha0) = 2 pi - (alpha0 - sin alpha0)
        alpha_term = _TWO_PI - alpha_term
    phi = alpha_term - sigma * _x_minus_sin(beta0)
    scaled_time = a**1.5 * phi

    # d alpha/da = -tan(alpha/2)/a on both alpha branches, d(x - sin x)/dx = 2 sin^2(x/2):
    # d(phi)/da = -(s tan(alpha/2) - (s - c) tan(beta/2)) / a^2.
    if d > 0.0:
        tan_half_alpha = math.sqrt(s / (2.0 * d))
    else:
        tan_half_alpha = math.inf  # vertical tangent at a_m; the solver then bisects
    if upper:
        tan_half_alpha = -tan_half_alpha
    tan_half_beta = sigma * math.sqrt(s_minus_c / (c + 2.0 * d))
    derivative = (
        1.5 * math.sqrt(a) * phi - (s * tan_half_alpha - s_minus_c * tan_half_beta) / math.sqrt(a)
    )
    return scaled_time, derivative


def _hyperbolic_time_scaled(
    big_a: float, s: float, s_minus_c: float, sigma: float
) -> tuple[float, float]:
    """sqrt(mu) t (km^(3/2)) and its derivative with respect to A = -a (km^(1/2)), hyperbolic arc.

    Args:
        big_a: A = -a > 0, km.
        s: semiperimeter, km.
        s_minus_c: s - c, km.
        sigma: +1 for a transfer angle below pi, -1 above (beta -> -beta).
    """
    alpha = 2.0 * math.asinh(math.sqrt(s / (2.0 * big_a)))
    beta0 = 2.0 * math.asinh(math.sqrt(s_minus_c / (2.0 * big_a)))
    psi = _sinh_minus_x(alpha) - sigma * _sinh_minus_x(beta0)
    scaled_time = big_a**1.5 * psi
    # d alpha/dA = -tanh(alpha/2)/A, d(sinh x - x)/dx = 2 sinh^2(x/2),
    # tanh(alpha/2) = sqrt(s/(2A + s)).
    tanh_half_alpha = math.sqrt(s / (2.0 * big_a + s))
    tanh_half_beta = sigma * math.sqrt(s_minus_c / (2.0 * big_a + s_minus_c))
    derivative = 1.5 * math.sqrt(big_a) * psi - (
        s * tanh_half_alpha - s_minus_c * tanh_half_beta
    ) / math.sqrt(big_a)
    return scaled_time, derivative


def _safe_ratio(numerator: float, denominator: float) -> float:
    """numerator / denominator for a positive numerator, inf where the denominator is <= 0."""
    if denominator <= 0.0:
        return math.inf
    try:
        return numerator / denominator
    except OverflowError:
        return math.inf


def _bisection_point(lower: float, upper: float) -> float:
    """A point strictly inside the bracket (lower, upper), 0 <= lower < upper <= inf."""
    if math.isinf(upper):
        return _GEOMETRIC_BISECTION_RATIO * lower
    if lower == 0.0:
        return upper / _GEOMETRIC_BISECTION_RATIO
    if upper > _GEOMETRIC_BISECTION_RATIO * lower:
        return math.sqrt(lower * upper)
    return 0.5 * (lower + upper)


def _safeguarded_newton(
    scaled_time_and_derivative: Callable[[float], tuple[float, float]],
    seeds: tuple[float, ...],
    target_scaled_time: float,
    increasing: bool,
    rtol: float,
    max_iterations: int,
    parabolic_limit: float,
) -> tuple[float, int]:
    """Root x > 0 of T(x) = target for a monotone T, by Newton kept inside a bracket.

    Args:
        scaled_time_and_derivative: x -> (T(x), dT/dx).
        seeds: candidate first values of x (>= 0), each from an asymptotic model of T; all
            are evaluated, they narrow the bracket, and Newton starts from the best one.
        target_scaled_time: sqrt(mu) * tof.
        increasing: whether T rises with x.
        rtol: converged when |T - target| <= rtol * target.
        max_iterations: most Newton (or bisection) steps after the seeds.
        parabolic_limit: x beyond which T is t_p within rounding (inf where T is unbounded); a
            root beyond it is accepted at the limit.

    Returns:
        (x, number of Newton/bisection steps taken).
    """
    lower, upper = 0.0, math.inf
    tolerance = rtol * target_scaled_time

    def evaluate(x: float) -> tuple[float, float, bool]:
        nonlocal lower, upper
        scaled_time, derivative = scaled_time_and_derivative(x)
        residual = scaled_time - target_scaled_time
        if not math.isfinite(residual):
            raise LambertError(
                f"sqrt(mu) * time of flight evaluated to {scaled_time!r} km^(3/2) at the "
                f"semimajor-axis variable x = {x!r} km"
            )
        root_above = (residual < 0.0) == increasing
        if root_above:
            lower = max(lower, x)
        else:
            upper = min(upper, x)
        return residual, derivative, root_above

    best: tuple[float, float, float, bool] | None = None
    for seed in seeds:
        x = min(seed, parabolic_limit)
        residual, derivative, root_above = evaluate(x)
        if best is None or abs(residual) < abs(best[1]):
            best = (x, residual, derivative, root_above)
    assert best is not None, "at least one seed is required"
    x, residual, derivative, root_above = best

    step = 0
    while True:
        if abs(residual) <= tolerance:
            return x, step
        if root_above and x >= parabolic_limit:
            return x, step  # tof within rounding of t_p: the arc is numerically parabolic
        if step == max_iterations:
            break
        x_next = math.nan
        if math.isfinite(derivative) and derivative != 0.0:
            x_next = x - residual / derivative
        if not lower < x_next < upper:  # also catches NaN
            x_next = _bisection_point(lower, upper)
        x_next = min(x_next, parabolic_limit)
        if abs(x_next - x) <= 2.0 * _EPS * x:
            return x, step  # at machine resolution: no representable x does better
        x = x_next
        step += 1
        residual, derivative, root_above = evaluate(x)
    raise LambertError(
        f"Lambert solve did not converge in {max_iterations} iterations "
        f"(last x = {x!r} km, |residual| = {abs(residual) / target_scaled_time:.3e} relative "
        f"to the time of flight, rtol = {rtol!r})"
    )


# --------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------


def _as_position(value: object, name: str) -> np.ndarray:
    try:
        position = np.array(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise LambertError(
            f"{name} must be a planar position of 2 floats, km; got {value!r}"
        ) from error
    if position.shape != (2,):
        raise LambertError(
            f"{name} must have shape (2,), km; got shape {position.shape}: {value!r}"
        )
    if not np.all(np.isfinite(position)):
        raise LambertError(f"{name} must be finite, km; got {position.tolist()}")
    norm = math.hypot(position[0], position[1])
    if norm < MIN_POSITION_NORM:
        raise LambertError(
            f"{name} = {position.tolist()} km is at the focus (|{name}| = {norm!r} km "
            f"< {MIN_POSITION_NORM} km)"
        )
    return position


def _as_positive_finite(value: object, name: str, unit: str) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as error:
        raise LambertError(
            f"{name} must be a positive finite number, {unit}; got {value!r}"
        ) from error
    if not math.isfinite(number) or number <= 0.0:
        raise LambertError(f"{name} must be positive and finite, {unit}; got {number!r}")
    return number


# --------------------------------------------------------------------------------------------
# Public solver
# --------------------------------------------------------------------------------------------


def lambert(
    r1: object,
    r2: object,
    tof: float,
    mu: float = MU_EARTH,
    *,
    prograde: bool = True,
    rtol: float = 1e-13,
    max_iterations: int = 100,
) -> LambertSolution:
    """Solve the planar single-revolution Lambert problem.

    Args:
        r1: initial position, km, Cartesian, shape (2,).
        r2: final position, km, Cartesian, shape (2,).
        tof: time of flight, s, > 0.
        mu: gravitational parameter, km^3/s^2, > 0.
        prograde: True for counter-clockwise motion (angular momentum +z); False for clockwise,
            in which case the transfer angle is measured clockwise.
        rtol: relative tolerance on the time of flight at which Newton stops (0 < rtol < 1).
        max_iterations: most Newton-Raphson steps (>= 1).

    Returns:
        The :class:`LambertSolution`.

    Raises:
        LambertError: bad inputs (tof, mu, rtol not positive finite; a position not a finite,
            nonzero (2,) vector; r1, r2 collinear with the focus), no convergence within
            max_iterations, or a non-finite result.
    """
    position1 = _as_position(r1, "r1")
    position2 = _as_position(r2, "r2")
    tof = _as_positive_finite(tof, "tof", "s")
    mu = _as_positive_finite(mu, "mu", "km^3/s^2")
    rtol = _as_positive_finite(rtol, "rtol", "dimensionless")
    if rtol >= 1.0:
        raise LambertError(f"rtol must be below 1; got {rtol!r}")
    try:
        max_iterations = operator.index(max_iterations)
    except TypeError as error:
        raise LambertError(f"max_iterations must be an integer; got {max_iterations!r}") from error
    if max_iterations < 1:
        raise LambertError(f"max_iterations must be >= 1; got {max_iterations!r}")
    prograde = bool(prograde)

    try:
        return _solve(position1, position2, tof, mu, prograde, rtol, max_iterations)
    except (OverflowError, ZeroDivisionError) as error:
        # Only reachable for absurd magnitudes (e.g. tof ~ 1e300 s, where a^(3/2) overflows).
        raise LambertError(
            f"floating-point range exceeded ({error}) for r1 = {position1.tolist()} km, "
            f"r2 = {position2.tolist()} km, tof = {tof!r} s, mu = {mu!r} km^3/s^2"
        ) from error


def _solve(
    position1: np.ndarray,
    position2: np.ndarray,
    tof: float,
    mu: float,
    prograde: bool,
    rtol: float,
    max_iterations: int,
) -> LambertSolution:
    """The solve proper, on validated inputs (see :func:`lambert`)."""
    # Scalar geometry in Python floats: they overflow to inf quietly where numpy would warn, and
    # every result is checked for finiteness below.
    x1, y1 = float(position1[0]), float(position1[1])
    x2, y2 = float(position2[0]), float(position2[1])
    radius1 = math.hypot(x1, y1)
    radius2 = math.hypot(x2, y2)
    cross = x1 * y2 - y1 * x2
    dot = x1 * x2 + y1 * y2
    counter_clockwise_angle = math.atan2(cross, dot) % _TWO_PI
    if prograde:
        transfer_angle = counter_clockwise_angle
    else:
        transfer_angle = (_TWO_PI - counter_clockwise_angle) % _TWO_PI
    distance_to_collinear = min(
        transfer_angle, abs(transfer_angle - math.pi), _TWO_PI - transfer_angle
    )
    if distance_to_collinear < COLLINEAR_ANGLE_TOLERANCE:
        raise LambertError(
            f"r1 = {position1.tolist()} km and r2 = {position2.tolist()} km are collinear with the "
            f"focus (transfer angle {transfer_angle!r} rad is within "
            f"{COLLINEAR_ANGLE_TOLERANCE} rad of 0 or pi): the transfer plane and the f-g "
            "velocities are undefined"
        )

    # Half-angle functions from unit vectors, |u1 - u2| = 2 sin(theta/2) and
    # |u1 + u2| = 2 |cos(theta/2)|: accurate near theta = 0 and pi, where 1 -/+ cos(theta) cancel.
    ux1, uy1 = x1 / radius1, y1 / radius1
    ux2, uy2 = x2 / radius2, y2 / radius2
    sin_half_squared = 0.25 * ((ux1 - ux2) ** 2 + (uy1 - uy2) ** 2)
    cos_half_squared = 0.25 * ((ux1 + ux2) ** 2 + (uy1 + uy2) ** 2)
    sin_transfer = cross / (radius1 * radius2) if prograde else -cross / (radius1 * radius2)

    chord = math.hypot(x2 - x1, y2 - y1)
    semiperimeter = 0.5 * (radius1 + radius2 + chord)
    # s (s - c) = r1 r2 cos^2(theta/2): s - c without the cancellation of s - c near theta = pi.
    s_minus_c = radius1 * radius2 * cos_half_squared / semiperimeter
    sigma = 1.0 if transfer_angle < math.pi else -1.0
    sqrt_mu = math.sqrt(mu)
    target = sqrt_mu * tof

    parabolic_scaled = _parabolic_time_scaled(semiperimeter, chord, s_minus_c, sigma)
    slope_scaled = _parabolic_time_slope_scaled(semiperimeter, s_minus_c, sigma)
    parabolic_limit = _PARABOLIC_AXIS_FACTOR * semiperimeter
    half_s = 0.5 * semiperimeter

    if target > parabolic_scaled:
        minimum_energy_scaled, _ = _elliptic_time_scaled(
            0.0, semiperimeter, chord, s_minus_c, sigma, upper=False
        )
        upper_branch = target > minimum_energy_scaled
        branch = "upper" if upper_branch else "lower"
        # Seeds from the two ends of each branch; the solver evaluates both and starts from the
        # better. Near a_m, sqrt(mu) t ~ sqrt(mu) t_m +/- 2 s sqrt(a - a_m).
        near_minimum_energy = (abs(target - minimum_energy_scaled) / (2.0 * semiperimeter)) ** 2
        if upper_branch:
            # Far above t_m, alpha -> 2 pi: sqrt(mu) t ~ 2 pi a^(3/2) - sqrt(mu) t_p.
            far = ((target + parabolic_scaled) / _TWO_PI) ** (2.0 / 3.0) - half_s
            limit = math.inf  # t(a) grows without bound: no parabolic limit on this branch
        else:
            # Near the parabola, sqrt(mu) t ~ sqrt(mu) t_p + K/a.
            far = _safe_ratio(slope_scaled, target - parabolic_scaled) - half_s
            limit = parabolic_limit
        # d = 0 (tof = t_m exactly) is a valid seed: T is finite there, only dT/da is infinite.
        seeds = (near_minimum_energy, far) if far > 0.0 else (near_minimum_energy,)

        def scaled_time_and_derivative(d: float) -> tuple[float, float]:
            return _elliptic_time_scaled(d, semiperimeter, chord, s_minus_c, sigma, upper_branch)

        # t(a) rises with a on the upper branch and falls on the lower one.
        d, iterations = _safeguarded_newton(
            scaled_time_and_derivative, seeds, target, upper_branch, rtol, max_iterations, limit
        )
        semimajor_axis = half_s + d
        alpha0 = 2.0 * math.atan2(math.sqrt(semiperimeter), math.sqrt(2.0 * d))
        beta = sigma * 2.0 * math.atan2(math.sqrt(s_minus_c), math.sqrt(chord + 2.0 * d))
        # Eq. (9): p = 4 a (s - r1)(s - r2) sin^2((alpha + beta)/2) / c^2, and e^2 = 1 - p/a,
        # rewritten as c^2 e^2 = (r1 - r2)^2 + 4 r1 r2 sin^2(theta/2) cos^2((alpha + beta)/2) so
        # that small eccentricities do not cancel. On the upper branch alpha = 2 pi - alpha0 and
        # sin^2, cos^2 of (alpha + beta)/2 equal those of (alpha0 - beta)/2: using the latter
        # avoids sin(pi - x) for small x, which loses x's relative precision when a is large.
        half_sum = 0.5 * (alpha0 - beta) if upper_branch else 0.5 * (alpha0 + beta)
        shape_factor_p = math.sin(half_sum) ** 2
        shape_factor_e = math.cos(half_sum) ** 2
        p = 4.0 * semimajor_axis * radius1 * radius2 * sin_half_squared * shape_factor_p / chord**2
    else:
        branch = "hyperbolic"
        # Fast transfers: sqrt(mu) t ~ sqrt(A) (s - sigma (s - c)) (a straight line at the excess
        # speed); slow ones: sqrt(mu) t ~ sqrt(mu) t_p - K/A.
        fast = (target / (semiperimeter - sigma * s_minus_c)) ** 2
        near_parabolic = _safe_ratio(slope_scaled, parabolic_scaled - target)
        # A must stay > 0 (A = 0 is the degenerate infinite-energy line); a seed that underflowed
        # is lifted to the smallest normal float, and the bracket does the rest.
        seeds = tuple(max(seed, sys.float_info.min) for seed in (fast, near_parabolic))

        def scaled_time_and_derivative(big_a: float) -> tuple[float, float]:
            return _hyperbolic_time_scaled(big_a, semiperimeter, s_minus_c, sigma)

        big_a, iterations = _safeguarded_newton(
            scaled_time_and_derivative, seeds, target, True, rtol, max_iterations, parabolic_limit
        )
        semimajor_axis = -big_a
        alpha = 2.0 * math.asinh(math.sqrt(semiperimeter / (2.0 * big_a)))
        beta = sigma * 2.0 * math.asinh(math.sqrt(s_minus_c / (2.0 * big_a)))
        half_sum = 0.5 * (alpha + beta)
        # Hyperbolic Eq. (9): p = 4 A (s - r1)(s - r2) sinh^2(...)/c^2, e^2 = 1 + p/A.
        shape_factor_p = math.sinh(half_sum) ** 2
        shape_factor_e = math.cosh(half_sum) ** 2
        p = 4.0 * big_a * radius1 * radius2 * sin_half_squared * shape_factor_p / chord**2

    eccentricity = (
        math.sqrt(
            (radius1 - radius2) ** 2
            + 4.0 * radius1 * radius2 * sin_half_squared * shape_factor_e
        )
        / chord
    )
    if not (math.isfinite(p) and p > 0.0):
        raise LambertError(
            f"semi-latus rectum p = {p!r} km is not positive (a = {semimajor_axis!r} km)"
        )

    # Lagrange coefficients over the swept angle; 1 - cos(theta) = 2 sin^2(theta/2).
    one_minus_cos = 2.0 * sin_half_squared
    f = 1.0 - radius2 / p * one_minus_cos
    g = radius1 * radius2 * sin_transfer / math.sqrt(mu * p)
    g_dot = 1.0 - radius1 / p * one_minus_cos
    v1 = ((x2 - f * x1) / g, (y2 - f * y1) / g)
    v2 = ((g_dot * x2 - x1) / g, (g_dot * y2 - y1) / g)
    if not all(math.isfinite(component) for component in (*v1, *v2)):
        raise LambertError(
            f"non-finite velocity (v1 = {v1}, v2 = {v2} km/s) for r1 = "
            f"{position1.tolist()} km, r2 = {position2.tolist()} km, tof = {tof!r} s"
        )

    # Eq. (10) gives e cos(nu) = p/r - 1; the radial velocity r_dot = sqrt(mu/p) e sin(nu) fixes
    # the sign (and, via atan2, keeps nu accurate near 0 and pi where acos is ill-conditioned).
    radial_velocity1 = (x1 * v1[0] + y1 * v1[1]) / radius1
    nu1 = math.atan2(radial_velocity1 * math.sqrt(p / mu), p / radius1 - 1.0)
    if nu1 == -math.pi:
        nu1 = math.pi
    nu2 = nu1 + transfer_angle
    elements = {"a": semimajor_axis, "e": eccentricity, "p": p, "nu1": nu1, "nu2": nu2}
    if not all(math.isfinite(value) for value in elements.values()):
        raise LambertError(
            f"non-finite orbital elements {elements} for r1 = {position1.tolist()} km, "
            f"r2 = {position2.tolist()} km, tof = {tof!r} s, mu = {mu!r} km^3/s^2"
        )

    return LambertSolution(
        v1=np.array(v1),
        v2=np.array(v2),
        a=float(semimajor_axis),
        e=float(eccentricity),
        p=float(p),
        nu1=float(nu1),
        nu2=float(nu2),
        transfer_angle=float(transfer_angle),
        tof=tof,
        iterations=int(iterations),
        branch=branch,
        prograde=prograde,
    )
