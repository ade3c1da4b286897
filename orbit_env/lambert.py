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
approach collinearity, and near theta = pi also with the radius ratio: measured against a
60-digit solution, the velocity at the far end errs by ~0.05 eps (r_far / r_near) / |theta - pi|
(11 % at |theta - pi| = 1e-10 rad, r2/r1 = 1e6). A problem is rejected within
1e-10 rad x max(r1/r2, r2/r1) of 0, pi or 2 pi, which keeps the velocities' relative error at
a few 1e-6 at most, as the unscaled 1e-10 rad did at r1 = r2 (measured: at most 4e-6 over 113
accepted near-collinear problems with radius ratios from 1e-6 to 1e6, all branches).

Units: km, s, rad, km/s; mu in km^3/s^2. Motion is counter-clockwise (angular momentum +z) when
prograde, clockwise otherwise. Every failure raises :class:`LambertError`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from orbit_env import errors
from orbit_env.constants import MU_EARTH

__all__ = ["BRANCHES", "LambertBatchSolution", "LambertError", "LambertSolution", "lambert", "lambert_batch"]

#: Transfer angles closer than this times max(r1/r2, r2/r1) to 0, pi or 2 pi are rejected, rad:
#: r1 and r2 are then collinear with the focus, the transfer plane is undefined and
#: g = r1 r2 sin(theta)/sqrt(mu p) vanishes, so the f-g velocities do not exist, or lose more
#: than ~6 digits (the error grows with the radius ratio; see the module docstring).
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


class LambertError(errors.OrbitEnvInputError):
    """Lambert's problem has no solution for the inputs, or the solver failed on them.

    A :class:`~orbit_env.errors.OrbitEnvInputError` (so a ``ValueError``).
    """


def _collinear_tolerance(radius1, radius2):
    """Smallest accepted distance of the transfer angle from 0, pi, 2 pi, rad (floats or arrays)."""
    return COLLINEAR_ANGLE_TOLERANCE * np.maximum(radius1 / radius2, radius2 / radius1)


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


def _real_array(value: object, name: str, what: str) -> np.ndarray:
    """``value`` as a float64 array of real numbers (no strings, bools, complex), or LambertError."""
    try:
        return np.array(errors.real_array(value, name), dtype=float)
    except errors.OrbitEnvInputError:
        raise LambertError(f"{name} must be {what}; got {errors.describe(value)}") from None


def _as_prograde(value: object, n: int | None = None) -> bool | np.ndarray:
    """The direction of motion: a bool (``n`` None), or a bool or bool array of shape (n,).

    Only real booleans are accepted (``prograde="False"`` is an error, not True): the scalar and
    batched solvers take the same values.
    """
    directions = np.asarray(value) if isinstance(value, (bool, np.bool_, np.ndarray, list, tuple)) else None
    shapes = ((),) if n is None else ((), (n,))
    if directions is None or directions.dtype != bool or directions.shape not in shapes:
        allowed = "True or False" if n is None else f"a bool or a bool array of shape ({n},)"
        raise LambertError(f"prograde must be {allowed}; got {errors.describe(value)}")
    return bool(directions) if n is None else np.array(np.broadcast_to(directions, (n,)))


def _as_iteration_limit(value: object) -> int:
    try:
        return errors.integer(value, "max_iterations", low=1)
    except errors.OrbitEnvInputError as error:
        raise LambertError(str(error).replace("must be an integer", "must be an integer >= 1")) from None


def _as_position(value: object, name: str) -> np.ndarray:
    position = _real_array(value, name, "a planar position of 2 real numbers, km")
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
        number = errors.real_number(value, name)
    except errors.OrbitEnvInputError:
        raise LambertError(f"{name} must be a positive finite number, {unit}; got {errors.describe(value)}") from None
    if number <= 0.0:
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
    max_iterations = _as_iteration_limit(max_iterations)
    prograde = _as_prograde(prograde)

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
    collinear_tolerance = float(_collinear_tolerance(radius1, radius2))
    if not distance_to_collinear >= collinear_tolerance:
        raise LambertError(
            f"r1 = {position1.tolist()} km and r2 = {position2.tolist()} km are collinear with the "
            f"focus (transfer angle {transfer_angle!r} rad is within {collinear_tolerance:.3g} rad of "
            f"0 or pi, {COLLINEAR_ANGLE_TOLERANCE} rad x the radius ratio): the transfer plane and "
            "the f-g velocities are undefined or inaccurate"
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


# --------------------------------------------------------------------------------------------
# Batched solver: the scalar solver's steps on arrays, every problem in lockstep
# --------------------------------------------------------------------------------------------

#: ``LambertBatchSolution.branch`` values, by branch code.
BRANCHES = ("lower", "upper", "hyperbolic")
_LOWER, _UPPER, _HYPERBOLIC = range(len(BRANCHES))
_BRANCH_ARRAY = np.array(BRANCHES)
# Indices named in an error message, at most.
_INDICES_SHOWN = 10
# lambert_batch solves this many problems at a time: the ~30 temporaries of a Newton step then
# stay in the CPU caches (measured ~25 % faster than one pass over 100,000 problems).
_BATCH_CHUNK = 16384


@dataclass(frozen=True)
class LambertBatchSolution:
    """n single-revolution Lambert arcs: :class:`LambertSolution`'s fields as arrays.

    Attributes:
        v1: Cartesian velocities at r1, km/s, shape (n, 2).
        v2: Cartesian velocities at r2, km/s, shape (n, 2).
        a: semimajor axes, km (negative for hyperbolic transfers), shape (n,).
        e: eccentricities, shape (n,).
        p: semi-latus recta, km, shape (n,).
        nu1: true anomalies at r1, rad, in (-pi, pi], shape (n,).
        nu2: true anomalies at r2, rad (nu1 + transfer_angle), shape (n,).
        transfer_angle: angles swept in the direction of motion, rad, in (0, 2 pi), shape (n,).
        tof: times of flight, s, shape (n,).
        iterations: Newton (or bisection) steps after the seeds, shape (n,), int.
        branch: "lower", "upper" or "hyperbolic" (see :data:`BRANCHES`), shape (n,), str.
        prograde: True for counter-clockwise motion, shape (n,), bool.
    """

    v1: np.ndarray
    v2: np.ndarray
    a: np.ndarray
    e: np.ndarray
    p: np.ndarray
    nu1: np.ndarray
    nu2: np.ndarray
    transfer_angle: np.ndarray
    tof: np.ndarray
    iterations: np.ndarray
    branch: np.ndarray
    prograde: np.ndarray

    def __len__(self) -> int:
        return len(self.a)

    def solution(self, index: int) -> LambertSolution:
        """Problem ``index`` as a :class:`LambertSolution`."""
        return LambertSolution(
            v1=self.v1[index].copy(), v2=self.v2[index].copy(), a=float(self.a[index]),
            e=float(self.e[index]), p=float(self.p[index]), nu1=float(self.nu1[index]),
            nu2=float(self.nu2[index]), transfer_angle=float(self.transfer_angle[index]),
            tof=float(self.tof[index]), iterations=int(self.iterations[index]),
            branch=str(self.branch[index]), prograde=bool(self.prograde[index]),
        )


def _index_list(indices: np.ndarray) -> str:
    """'[3, 17, ...] (5 of 100)' for an error message."""
    indices = np.asarray(indices).ravel()
    shown = indices[:_INDICES_SHOWN].tolist()
    more = f", ... ({indices.size} in all)" if indices.size > _INDICES_SHOWN else ""
    return f"{shown}{more}"


# x - sin x = x^3 (1/3! - x^2/5! + x^4/7! - ...) and sinh x - x = x^3 (1/3! + x^2/5! + ...),
# summed by Horner's rule. Eight terms reach 1e-18 relative for |x| < 0.5 (the scalar helpers
# sum ten the other way round; the two differ by an ulp or so).
_SERIES_ARRAY_TERMS = 8
_SIN_SERIES = tuple((-1.0) ** k / math.factorial(2 * k + 3) for k in range(_SERIES_ARRAY_TERMS))
_SINH_SERIES = tuple(1.0 / math.factorial(2 * k + 3) for k in range(_SERIES_ARRAY_TERMS))


def _odd_series_cubed(x: np.ndarray, coefficients: tuple[float, ...]) -> np.ndarray:
    """x^3 * sum_k coefficients[k] x^(2k), by Horner's rule."""
    x_squared = x * x
    total = coefficients[-1]
    for coefficient in coefficients[-2::-1]:
        total = total * x_squared + coefficient
    return total * x_squared * x


def _x_minus_sin_array(x: np.ndarray, sin_x: np.ndarray | None = None) -> np.ndarray:
    """Element-wise :func:`_x_minus_sin`: a series where |x| < 0.5.

    ``sin_x`` may be passed when the caller has sin(x) more cheaply than ``np.sin`` (which costs
    ~15 ns an element here, several times the rest of a Newton step).
    """
    out = x - (np.sin(x) if sin_x is None else sin_x)
    small = np.abs(x) < _SERIES_ARGUMENT_LIMIT
    if small.any():
        out[small] = _odd_series_cubed(x[small], _SIN_SERIES)
    return out


def _sinh_minus_x_array(x: np.ndarray, sinh_x: np.ndarray | None = None) -> np.ndarray:
    """Element-wise :func:`_sinh_minus_x`: a series where |x| < 0.5 (``sinh_x`` as above)."""
    out = (np.sinh(x) if sinh_x is None else sinh_x) - x
    small = np.abs(x) < _SERIES_ARGUMENT_LIMIT
    if small.any():
        out[small] = _odd_series_cubed(x[small], _SINH_SERIES)
    return out


def _parabolic_time_scaled_array(s, c, s_minus_c, sigma):
    """Element-wise :func:`_parabolic_time_scaled`, km^(3/2)."""
    sum_of_cubes_roots = s**1.5 + s_minus_c**1.5
    # For sigma = +1, s^(3/2) - (s-c)^(3/2) without the cancellation (see the scalar version).
    difference = c * (s * s + s * s_minus_c + s_minus_c * s_minus_c) / sum_of_cubes_roots
    return math.sqrt(2.0) / 3.0 * np.where(sigma > 0.0, difference, sum_of_cubes_roots)


def _elliptic_time_scaled_array(d, s, c, s_minus_c, sigma, upper_sign, sqrt_s=None, sqrt_s_minus_c=None):
    """Element-wise :func:`_elliptic_time_scaled`: (sqrt(mu) t, d(sqrt(mu) t)/da).

    ``upper_sign`` is -1 on the upper branch and +1 on the lower one; ``sqrt_s`` and
    ``sqrt_s_minus_c`` may be passed precomputed. Arithmetic differs from the scalar version
    only where that is much faster, changing results by a few ulps: a^(3/2) as a sqrt(a), sign
    products for branch selections, and sin(alpha0) = 2 sin(alpha0/2) cos(alpha0/2) from the
    half-angle definitions instead of np.sin (likewise for beta0).
    """
    if sqrt_s is None:
        sqrt_s, sqrt_s_minus_c = np.sqrt(s), np.sqrt(s_minus_c)
    a = 0.5 * s + d
    sqrt_a = np.sqrt(a)
    two_a = 2.0 * a
    two_d = 2.0 * d
    c_plus_two_d = c + two_d
    sqrt_two_d = np.sqrt(two_d)
    sqrt_c_plus_two_d = np.sqrt(c_plus_two_d)
    alpha0 = 2.0 * np.arctan2(sqrt_s, sqrt_two_d)
    beta0 = 2.0 * np.arctan2(sqrt_s_minus_c, sqrt_c_plus_two_d)
    # sin^2(alpha0/2) = s/2a, cos^2(alpha0/2) = 2d/2a; sin^2(beta0/2) = (s-c)/2a, cos^2 = (c+2d)/2a.
    sin_alpha0 = 2.0 * sqrt_s * sqrt_two_d / two_a
    sin_beta0 = 2.0 * sqrt_s_minus_c * sqrt_c_plus_two_d / two_a
    # Upper branch: (2 pi - alpha0) - sin(2 pi - alpha0) = 2 pi - (alpha0 - sin alpha0).
    alpha_term = (1.0 - upper_sign) * math.pi + upper_sign * _x_minus_sin_array(alpha0, sin_alpha0)
    phi = alpha_term - sigma * _x_minus_sin_array(beta0, sin_beta0)
    scaled_time = a * sqrt_a * phi
    # tan(alpha/2) is infinite at a_m (d = 0), dt/da's vertical tangent; Newton then bisects.
    tan_half_alpha = upper_sign * (sqrt_s / sqrt_two_d)
    tan_half_beta = sigma * (sqrt_s_minus_c / sqrt_c_plus_two_d)
    derivative = 1.5 * sqrt_a * phi - (s * tan_half_alpha - s_minus_c * tan_half_beta) / sqrt_a
    return scaled_time, derivative


def _hyperbolic_time_scaled_array(big_a, s, s_minus_c, sigma):
    """Element-wise :func:`_hyperbolic_time_scaled`: (sqrt(mu) t, d(sqrt(mu) t)/dA)."""
    sqrt_big_a = np.sqrt(big_a)
    half_alpha_sinh_squared = s / (2.0 * big_a)
    half_beta_sinh_squared = s_minus_c / (2.0 * big_a)
    half_alpha_sinh = np.sqrt(half_alpha_sinh_squared)
    half_beta_sinh = np.sqrt(half_beta_sinh_squared)
    alpha = 2.0 * np.arcsinh(half_alpha_sinh)
    beta0 = 2.0 * np.arcsinh(half_beta_sinh)
    # sinh x = 2 sinh(x/2) cosh(x/2), cosh(x/2) = sqrt(1 + sinh^2(x/2)): no np.sinh needed.
    sinh_alpha = 2.0 * half_alpha_sinh * np.sqrt(1.0 + half_alpha_sinh_squared)
    sinh_beta0 = 2.0 * half_beta_sinh * np.sqrt(1.0 + half_beta_sinh_squared)
    psi = _sinh_minus_x_array(alpha, sinh_alpha) - sigma * _sinh_minus_x_array(beta0, sinh_beta0)
    scaled_time = big_a * sqrt_big_a * psi
    tanh_half_alpha = np.sqrt(s / (2.0 * big_a + s))
    tanh_half_beta = sigma * np.sqrt(s_minus_c / (2.0 * big_a + s_minus_c))
    derivative = 1.5 * sqrt_big_a * psi - (s * tanh_half_alpha - s_minus_c * tanh_half_beta) / sqrt_big_a
    return scaled_time, derivative


def _safe_ratio_array(numerator, denominator):
    """Element-wise :func:`_safe_ratio`: inf where the denominator is <= 0 (or the ratio overflows)."""
    return np.where(denominator > 0.0, numerator / np.where(denominator > 0.0, denominator, 1.0), np.inf)


def _bisection_point_array(lower, upper):
    """Element-wise :func:`_bisection_point`."""
    ratio = _GEOMETRIC_BISECTION_RATIO
    return np.where(
        np.isinf(upper), ratio * lower,
        np.where(lower == 0.0, upper / ratio,
                 np.where(upper > ratio * lower, np.sqrt(lower * upper), 0.5 * (lower + upper))),
    )


def _safeguarded_newton_array(time_and_derivative, parameters, seeds, target, increasing, rtol, max_iterations,
                              limit, names):
    """Element-wise :func:`_safeguarded_newton`, every problem of the group in lockstep.

    Args:
        time_and_derivative: (x, *parameters) -> (T(x), dT/dx), element-wise.
        parameters: arrays of the group's problems that ``time_and_derivative`` takes after x.
        seeds: arrays of candidate first values, NaN where a problem has no such seed (the first
            array has none missing).
        target: sqrt(mu) * tof per problem.
        increasing: whether T rises with x, per problem.
        rtol, max_iterations: as in the scalar solver.
        limit: the parabolic limit on x per problem (inf where T is unbounded).
        names: the caller's index of each problem, for error messages.

    Returns:
        (x, iterations) per problem.
    """
    m = target.size
    x_out = np.empty(m)
    iterations_out = np.empty(m, dtype=np.int64)
    # Working arrays of the problems still iterating, compacted as problems finish (a gather per
    # array only when some finish, not at every step).
    position = np.arange(m)
    parameters = tuple(parameters)
    tolerance = rtol * target
    lower = np.zeros(m)
    upper = np.full(m, np.inf)

    def evaluate(values):
        scaled_time, slope = time_and_derivative(values, *parameters)
        r = scaled_time - target
        if not np.isfinite(r).all():
            bad = ~np.isfinite(r)
            raise LambertError(
                f"sqrt(mu) * time of flight evaluated to a non-finite value for problems "
                f"{_index_list(names[position[bad]])} (semimajor-axis variable x = "
                f"{values[bad][:3].tolist()} km)"
            )
        above = (r < 0.0) == increasing
        np.maximum(lower, values, out=lower, where=above)
        np.minimum(upper, values, out=upper, where=~above)
        return r, slope, above

    x = residual = derivative = root_above = None
    for seed in seeds:
        # A missing seed repeats the first one: no better, and the same bracket.
        values = np.minimum(seed if x is None else np.where(np.isnan(seed), x, seed), limit)
        r, slope, above = evaluate(values)
        if x is None:
            x, residual, derivative, root_above = values, r, slope, above
        else:
            better = np.abs(r) < np.abs(residual)
            x = np.where(better, values, x)
            residual = np.where(better, r, residual)
            derivative = np.where(better, slope, derivative)
            root_above = np.where(better, above, root_above)

    step = 0
    while True:
        done = (np.abs(residual) <= tolerance) | (root_above & (x >= limit))
        if done.any():
            x_out[position[done]] = x[done]
            iterations_out[position[done]] = step
            keep = ~done
            position, x, residual, derivative, root_above = (
                position[keep], x[keep], residual[keep], derivative[keep], root_above[keep])
            target, tolerance, increasing, limit, lower, upper = (
                target[keep], tolerance[keep], increasing[keep], limit[keep], lower[keep], upper[keep])
            parameters = tuple(p[keep] for p in parameters)
        if not position.size:
            return x_out, iterations_out
        if step == max_iterations:
            raise LambertError(
                f"Lambert solve did not converge in {max_iterations} iterations for problems "
                f"{_index_list(names[position])} (|residual| up to "
                f"{np.max(np.abs(residual) / target):.3e} relative to the time of flight, "
                f"rtol = {rtol!r})"
            )
        x_next = x - residual / derivative
        # Where the Newton step leaves the bracket, bisect. That also covers the scalar solver's
        # "derivative not finite or zero" case: an infinite derivative gives x_next = x, which is
        # an end of the bracket (the last evaluation put it there), a zero one gives +-inf, and
        # NaN fails both comparisons.
        outside = ~((lower < x_next) & (x_next < upper))
        if outside.any():
            x_next[outside] = _bisection_point_array(lower[outside], upper[outside])
        x_next = np.minimum(x_next, limit)
        # At machine resolution no representable x does better: those stop where they are.
        resolved = np.abs(x_next - x) <= 2.0 * _EPS * x
        if resolved.any():
            x_out[position[resolved]] = x[resolved]
            iterations_out[position[resolved]] = step
            keep = ~resolved
            position, x_next = position[keep], x_next[keep]
            target, tolerance, increasing, limit, lower, upper = (
                target[keep], tolerance[keep], increasing[keep], limit[keep], lower[keep], upper[keep])
            parameters = tuple(p[keep] for p in parameters)
            if not position.size:
                return x_out, iterations_out
        x = x_next
        step += 1
        residual, derivative, root_above = evaluate(x)


def _as_positions(value: object, name: str) -> np.ndarray:
    positions = _real_array(value, name, "planar positions of shape (n, 2) (real numbers), km")
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise LambertError(f"{name} must have shape (n, 2), km; got shape {positions.shape}")
    if not np.isfinite(positions).all():
        bad = ~np.isfinite(positions).all(axis=1)
        raise LambertError(f"{name} must be finite, km; problems {_index_list(np.flatnonzero(bad))} are not")
    # |r|^2 < MIN^2 (an overflow to inf is no false alarm, an underflow to 0 a right one).
    with np.errstate(over="ignore", under="ignore"):
        at_focus = positions[:, 0] ** 2 + positions[:, 1] ** 2 < MIN_POSITION_NORM**2
    if at_focus.any():
        raise LambertError(
            f"{name} is at the focus (|{name}| < {MIN_POSITION_NORM} km) for problems "
            f"{_index_list(np.flatnonzero(at_focus))}"
        )
    return positions


def lambert_batch(
    r1: object,
    r2: object,
    tof: object,
    mu: float = MU_EARTH,
    *,
    prograde: bool | object = True,
    rtol: float = 1e-13,
    max_iterations: int = 100,
) -> LambertBatchSolution:
    """Solve n planar single-revolution Lambert problems at once (vectorized :func:`lambert`).

    The same method as :func:`lambert` (Newton on the semimajor axis with the same seeds,
    bracket and bisection fallback, the same branches: lower, upper, hyperbolic, either side of
    pi), on arrays; results agree with the scalar solver to rounding.

    Args:
        r1: initial positions, km, Cartesian, shape (n, 2).
        r2: final positions, km, Cartesian, shape (n, 2).
        tof: times of flight, s, > 0, shape (n,) (or one number for all).
        mu: gravitational parameter, km^3/s^2, > 0.
        prograde: True for counter-clockwise motion; one bool or a bool array of shape (n,).
        rtol: relative tolerance on the time of flight (0 < rtol < 1).
        max_iterations: most Newton-Raphson steps (>= 1).

    Returns:
        The :class:`LambertBatchSolution`.

    Raises:
        LambertError: if any problem is invalid (non-finite, misshapen or focal positions,
            collinear r1 and r2, tof not positive and finite) or does not converge; the message
            names the indices of the offending problems.
    """
    position1 = _as_positions(r1, "r1")
    position2 = _as_positions(r2, "r2")
    n = position1.shape[0]
    if position2.shape[0] != n:
        raise LambertError(f"r1 and r2 must hold as many positions; got {n} and {position2.shape[0]}")
    try:
        times = np.array(np.broadcast_to(_real_array(tof, "tof", f"a number or an array of shape ({n},), s"), (n,)))
    except ValueError as error:  # LambertError, or a shape that does not broadcast
        if isinstance(error, LambertError):
            raise
        raise LambertError(f"tof must be a number or an array of shape ({n},), s; got {errors.describe(tof)}") from None
    bad_time = ~(np.isfinite(times) & (times > 0.0))
    if bad_time.any():
        raise LambertError(f"tof must be positive and finite, s; problems {_index_list(np.flatnonzero(bad_time))} are not")
    mu = _as_positive_finite(mu, "mu", "km^3/s^2")
    rtol = _as_positive_finite(rtol, "rtol", "dimensionless")
    if rtol >= 1.0:
        raise LambertError(f"rtol must be below 1; got {rtol!r}")
    max_iterations = _as_iteration_limit(max_iterations)
    directions = _as_prograde(prograde, n)
    # Overflow and 0/0 become inf/nan here and are reported as LambertError by the checks below.
    with np.errstate(all="ignore"):
        if n <= _BATCH_CHUNK:
            return _solve_batch(position1, position2, times, mu, directions, rtol, max_iterations, 0)
        parts = [
            _solve_batch(position1[k:k + _BATCH_CHUNK], position2[k:k + _BATCH_CHUNK], times[k:k + _BATCH_CHUNK],
                         mu, directions[k:k + _BATCH_CHUNK], rtol, max_iterations, k)
            for k in range(0, n, _BATCH_CHUNK)
        ]
    return LambertBatchSolution(**{
        name: np.concatenate([getattr(part, name) for part in parts])
        for name in LambertBatchSolution.__dataclass_fields__
    })


def _solve_batch(position1, position2, tof, mu, prograde, rtol, max_iterations, offset) -> LambertBatchSolution:
    """The batched solve proper, on validated inputs (see :func:`lambert_batch`); mirrors _solve.

    ``offset`` is the index of the first problem in the caller's arrays, for error messages.
    """
    n = tof.size
    x1, y1 = position1[:, 0], position1[:, 1]
    x2, y2 = position2[:, 0], position2[:, 1]
    radius1 = np.hypot(x1, y1)
    radius2 = np.hypot(x2, y2)
    cross = x1 * y2 - y1 * x2
    dot = x1 * x2 + y1 * y2
    counter_clockwise_angle = np.arctan2(cross, dot) % _TWO_PI
    transfer_angle = np.where(prograde, counter_clockwise_angle, (_TWO_PI - counter_clockwise_angle) % _TWO_PI)
    distance_to_collinear = np.minimum(
        np.minimum(transfer_angle, np.abs(transfer_angle - math.pi)), _TWO_PI - transfer_angle
    )
    collinear = ~(distance_to_collinear >= _collinear_tolerance(radius1, radius2))
    if collinear.any():
        raise LambertError(
            f"r1 and r2 are collinear with the focus (transfer angle within "
            f"{COLLINEAR_ANGLE_TOLERANCE} rad x the radius ratio of 0 or pi) for problems "
            f"{_index_list(offset + np.flatnonzero(collinear))}: the transfer plane and the f-g velocities "
            "are undefined or inaccurate"
        )

    ux1, uy1 = x1 / radius1, y1 / radius1
    ux2, uy2 = x2 / radius2, y2 / radius2
    sin_half_squared = 0.25 * ((ux1 - ux2) ** 2 + (uy1 - uy2) ** 2)
    cos_half_squared = 0.25 * ((ux1 + ux2) ** 2 + (uy1 + uy2) ** 2)
    sin_transfer = np.where(prograde, cross / (radius1 * radius2), -cross / (radius1 * radius2))
    chord = np.hypot(x2 - x1, y2 - y1)
    semiperimeter = 0.5 * (radius1 + radius2 + chord)
    s_minus_c = radius1 * radius2 * cos_half_squared / semiperimeter
    sigma = np.where(transfer_angle < math.pi, 1.0, -1.0)
    target = math.sqrt(mu) * tof
    parabolic_scaled = _parabolic_time_scaled_array(semiperimeter, chord, s_minus_c, sigma)
    slope_scaled = 0.4 * ((0.5 * semiperimeter) ** 2.5 - sigma * (0.5 * s_minus_c) ** 2.5)
    parabolic_limit = _PARABOLIC_AXIS_FACTOR * semiperimeter
    half_s = 0.5 * semiperimeter

    semimajor_axis = np.empty(n)
    iterations = np.zeros(n, dtype=np.int64)
    branch = np.full(n, _HYPERBOLIC, dtype=np.int64)
    shape_factor_p = np.empty(n)
    shape_factor_e = np.empty(n)
    shape_scale = np.empty(n)  # a on the elliptic branches, A = -a on the hyperbolic one

    elliptic = np.flatnonzero(target > parabolic_scaled)
    if elliptic.size:
        s, c, smc, sg = semiperimeter[elliptic], chord[elliptic], s_minus_c[elliptic], sigma[elliptic]
        tgt, tp, hs = target[elliptic], parabolic_scaled[elliptic], half_s[elliptic]
        minimum_energy_scaled, _ = _elliptic_time_scaled_array(np.zeros(elliptic.size), s, c, smc, sg, 1.0)
        upper = tgt > minimum_energy_scaled
        near_minimum_energy = (np.abs(tgt - minimum_energy_scaled) / (2.0 * s)) ** 2
        far = np.where(
            upper,
            ((tgt + tp) / _TWO_PI) ** (2.0 / 3.0) - hs,
            _safe_ratio_array(slope_scaled[elliptic], tgt - tp) - hs,
        )
        limit = np.where(upper, np.inf, parabolic_limit[elliptic])

        d, steps = _safeguarded_newton_array(
            _elliptic_time_scaled_array, (s, c, smc, sg, np.where(upper, -1.0, 1.0), np.sqrt(s), np.sqrt(smc)),
            (near_minimum_energy, np.where(far > 0.0, far, np.nan)), tgt, upper, rtol, max_iterations,
            limit, offset + elliptic,
        )
        a = hs + d
        # sin and cos of (alpha0 +/- beta)/2 from the half angles' own definitions,
        # sin^2(alpha0/2) = s/2a, cos^2(alpha0/2) = 2d/2a, sin^2(beta0/2) = (s-c)/2a,
        # cos^2(beta0/2) = (c+2d)/2a, by the angle-sum formulas: as accurate as the scalar
        # solver's sin((alpha0 - beta)/2) (no sin(pi - x) either) and no np.sin, np.cos.
        two_a = 2.0 * a
        sin_half_alpha, cos_half_alpha = np.sqrt(s / two_a), np.sqrt(2.0 * d / two_a)
        sin_half_beta, cos_half_beta = sg * np.sqrt(smc / two_a), np.sqrt((c + 2.0 * d) / two_a)
        # Upper branch: (alpha + beta)/2 with alpha = 2 pi - alpha0 has the sin^2 and cos^2 of
        # (alpha0 - beta)/2.
        beta_sign = np.where(upper, -1.0, 1.0)
        sin_half_sum = sin_half_alpha * cos_half_beta + beta_sign * cos_half_alpha * sin_half_beta
        cos_half_sum = cos_half_alpha * cos_half_beta - beta_sign * sin_half_alpha * sin_half_beta
        semimajor_axis[elliptic] = a
        shape_scale[elliptic] = a
        shape_factor_p[elliptic] = sin_half_sum**2
        shape_factor_e[elliptic] = cos_half_sum**2
        iterations[elliptic] = steps
        branch[elliptic] = np.where(upper, _UPPER, _LOWER)

    hyperbolic = np.flatnonzero(~(target > parabolic_scaled))
    if hyperbolic.size:
        s, smc, sg = semiperimeter[hyperbolic], s_minus_c[hyperbolic], sigma[hyperbolic]
        tgt, tp = target[hyperbolic], parabolic_scaled[hyperbolic]
        fast = (tgt / (s - sg * smc)) ** 2
        near_parabolic = _safe_ratio_array(slope_scaled[hyperbolic], tp - tgt)
        seeds = tuple(np.maximum(seed, sys.float_info.min) for seed in (fast, near_parabolic))

        big_a, steps = _safeguarded_newton_array(
            _hyperbolic_time_scaled_array, (s, smc, sg), seeds, tgt, np.ones(hyperbolic.size, dtype=bool),
            rtol, max_iterations, parabolic_limit[hyperbolic], offset + hyperbolic,
        )
        # Here the angles themselves, not the angle-sum formulas of the elliptic case: for fast
        # transfers beyond pi sinh(alpha/2) and sinh(beta/2) are large and nearly cancel.
        alpha = 2.0 * np.arcsinh(np.sqrt(s / (2.0 * big_a)))
        beta = sg * 2.0 * np.arcsinh(np.sqrt(smc / (2.0 * big_a)))
        half_sum = 0.5 * (alpha + beta)
        semimajor_axis[hyperbolic] = -big_a
        shape_scale[hyperbolic] = big_a
        shape_factor_p[hyperbolic] = np.sinh(half_sum) ** 2
        shape_factor_e[hyperbolic] = np.cosh(half_sum) ** 2
        iterations[hyperbolic] = steps

    # Eq. (9) on either branch: p = 4 a (s - r1)(s - r2) sin^2(.)/c^2 (A and sinh^2 if hyperbolic).
    p = 4.0 * shape_scale * radius1 * radius2 * sin_half_squared * shape_factor_p / chord**2
    eccentricity = np.sqrt((radius1 - radius2) ** 2 + 4.0 * radius1 * radius2 * sin_half_squared * shape_factor_e) / chord
    bad = ~(np.isfinite(p) & (p > 0.0))
    if bad.any():
        raise LambertError(f"semi-latus rectum p is not positive for problems {_index_list(offset + np.flatnonzero(bad))}")

    one_minus_cos = 2.0 * sin_half_squared
    f = 1.0 - radius2 / p * one_minus_cos
    g = radius1 * radius2 * sin_transfer / np.sqrt(mu * p)
    g_dot = 1.0 - radius1 / p * one_minus_cos
    v1 = np.empty((n, 2))
    v2 = np.empty((n, 2))
    v1[:, 0], v1[:, 1] = (x2 - f * x1) / g, (y2 - f * y1) / g
    v2[:, 0], v2[:, 1] = (g_dot * x2 - x1) / g, (g_dot * y2 - y1) / g
    if not (np.isfinite(v1).all() and np.isfinite(v2).all()):
        bad = ~(np.isfinite(v1).all(axis=1) & np.isfinite(v2).all(axis=1))
        raise LambertError(f"non-finite velocity for problems {_index_list(offset + np.flatnonzero(bad))}")

    radial_velocity1 = (x1 * v1[:, 0] + y1 * v1[:, 1]) / radius1
    nu1 = np.arctan2(radial_velocity1 * np.sqrt(p / mu), p / radius1 - 1.0)
    nu1 = np.where(nu1 == -math.pi, math.pi, nu1)
    nu2 = nu1 + transfer_angle
    bad = ~(np.isfinite(semimajor_axis) & np.isfinite(eccentricity) & np.isfinite(nu1) & np.isfinite(nu2))
    if bad.any():
        raise LambertError(f"non-finite orbital elements for problems {_index_list(offset + np.flatnonzero(bad))}")

    return LambertBatchSolution(
        v1=v1, v2=v2, a=semimajor_axis, e=eccentricity, p=p, nu1=nu1, nu2=nu2,
        transfer_angle=transfer_angle, tof=tof, iterations=iterations, branch=_BRANCH_ARRAY[branch],
        prograde=prograde,
    )
