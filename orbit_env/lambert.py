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

Implementation. One solver serves both entry points: :func:`_solve_arc` and the stages it calls
(geometry, the Newton solve on the branch, elements and velocities) are written once in plain
floats and ``math``. :func:`lambert` runs it as Python; :func:`lambert_batch` runs the same source
compiled by Numba (the ``fast`` extra) row by row, or as Python row by row without Numba. The
stages report a failure as a status code with its figures instead of raising, so the compiled
loop can carry on, and each front turns a code into a :class:`LambertError` naming the problem
(the batch names the indices).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orbit_env import errors
from orbit_env.array_forms import njit_chain
from orbit_env.constants import MU_EARTH

__all__ = ["BRANCHES", "MAX_REVOLUTIONS", "REVOLUTION_BRANCHES", "LambertBatchSolution", "LambertError", "LambertSolution",
           "lambert", "lambert_batch"]

#: Transfer angles closer than this times max(r1/r2, r2/r1) to 0, pi or 2 pi are rejected, rad:
#: r1 and r2 are then collinear with the focus, the transfer plane is undefined and
#: g = r1 r2 sin(theta)/sqrt(mu p) vanishes, so the f-g velocities do not exist, or lose more
#: than ~6 digits (the error grows with the radius ratio; see the module docstring).
COLLINEAR_ANGLE_TOLERANCE = 1e-10

#: Smallest accepted position norm, km. Below it the position is the focus itself for any
#: practical purpose and the transfer angle is meaningless.
MIN_POSITION_NORM = 1e-6

#: ``LambertSolution.branch`` / ``LambertBatchSolution.branch`` values, by branch code.
BRANCHES = ("lower", "upper", "hyperbolic")
_LOWER, _UPPER, _HYPERBOLIC = 0, 1, 2

_EPS = 2.220446049250313e-16  # float64 machine epsilon
_SMALLEST_NORMAL = 2.2250738585072014e-308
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

# What a solve ends with: success, or the failure whose figures travel in the result's last two
# fields (see _solve_arc).
_SOLVED = 0
_COLLINEAR = 1  # (transfer angle, rad; the tolerance, rad)
_NON_FINITE_TIME = 2  # (the semimajor-axis variable x, km; sqrt(mu) t there, km^(3/2))
_NOT_CONVERGED = 3  # (last x, km; |residual| relative to the time of flight)
_NON_POSITIVE_P = 4  # (p, km; a, km)
_NON_FINITE_VELOCITY = 5
_NON_FINITE_ELEMENTS = 6
# The fields of _solve_arc's result, in order.
_FIELDS = ("status", "v1x", "v1y", "v2x", "v2y", "a", "e", "p", "nu1", "nu2", "transfer_angle", "iterations",
           "branch", "detail1", "detail2")
_RESULT_SIZE = len(_FIELDS)

# Indices shown in a batch error message, at most.
_INDICES_SHOWN = 10


class LambertError(errors.OrbitEnvInputError):
    """Lambert's problem has no solution for the inputs, or the solver failed on them.

    A :class:`~orbit_env.errors.OrbitEnvInputError` (so a ``ValueError``).
    """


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
            "hyperbolic" for a single revolution; "left" or "right" (:data:`REVOLUTION_BRANCHES`)
            with one revolution or more.
        prograde: True for counter-clockwise motion (angular momentum along +z).
        revolutions: whole turns the arc makes besides ``transfer_angle`` (it sweeps
            2 pi revolutions + transfer_angle).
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
    revolutions: int = 0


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


# --------------------------------------------------------------------------------------------
# The solver: plain floats and math only (run as Python, or compiled by Numba row by row)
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


def _elliptic_time_scaled(d: float, s: float, c: float, s_minus_c: float, sigma: float,
                          upper: bool) -> tuple[float, float]:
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
    derivative = 1.5 * math.sqrt(a) * phi - (s * tan_half_alpha - s_minus_c * tan_half_beta) / math.sqrt(a)
    return scaled_time, derivative


def _hyperbolic_time_scaled(big_a: float, s: float, s_minus_c: float, sigma: float) -> tuple[float, float]:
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
    derivative = 1.5 * math.sqrt(big_a) * psi - (s * tanh_half_alpha - s_minus_c * tanh_half_beta) / math.sqrt(big_a)
    return scaled_time, derivative


def _time_and_derivative(branch: int, x: float, s: float, c: float, s_minus_c: float,
                         sigma: float) -> tuple[float, float]:
    """sqrt(mu) t and its derivative on ``branch`` at the unknown x (d = a - a_m, or A = -a)."""
    if branch == _HYPERBOLIC:
        return _hyperbolic_time_scaled(x, s, s_minus_c, sigma)
    return _elliptic_time_scaled(x, s, c, s_minus_c, sigma, branch == _UPPER)


def _safe_ratio(numerator: float, denominator: float) -> float:
    """numerator / denominator for a positive numerator, inf where the denominator is <= 0."""
    if denominator <= 0.0:
        return math.inf
    return numerator / denominator  # an overflow is inf, as wanted


def _bisection_point(lower: float, upper: float) -> float:
    """A point strictly inside the bracket (lower, upper), 0 <= lower < upper <= inf."""
    if math.isinf(upper):
        return _GEOMETRIC_BISECTION_RATIO * lower
    if lower == 0.0:
        return upper / _GEOMETRIC_BISECTION_RATIO
    if upper > _GEOMETRIC_BISECTION_RATIO * lower:
        return math.sqrt(lower * upper)
    return 0.5 * (lower + upper)


def _safeguarded_newton(branch: int, s: float, c: float, s_minus_c: float, sigma: float, first_seed: float,
                        second_seed: float, target: float, increasing: bool, rtol: float, max_iterations: int,
                        limit: float) -> tuple[int, float, int, float]:
    """Root x > 0 of T(x) = target for T = sqrt(mu) t on ``branch`` (monotone), by Newton kept in a bracket.

    Args:
        branch, s, c, s_minus_c, sigma: the branch and the arc's geometry (:func:`_time_and_derivative`).
        first_seed, second_seed: candidate first values of x (>= 0; the second NaN when there is
            none), each from an asymptotic model of T; both are evaluated, they narrow the bracket,
            and Newton starts from the better one.
        target: sqrt(mu) * tof.
        increasing: whether T rises with x.
        rtol: converged when |T - target| <= rtol * target.
        max_iterations: most Newton (or bisection) steps after the seeds.
        limit: x beyond which T is t_p within rounding (inf where T is unbounded); a root beyond
            it is accepted at the limit.

    Returns:
        ``(status, x, steps, figure)``: ``_SOLVED`` with the root; ``_NON_FINITE_TIME`` with the x
        where T was not finite and T there; ``_NOT_CONVERGED`` with the last x and its relative
        residual.
    """
    lower, upper = 0.0, math.inf
    tolerance = rtol * target
    x = residual = derivative = math.nan
    root_above = False
    for k in range(2):
        seed = first_seed if k == 0 else second_seed
        if math.isnan(seed):
            continue
        trial = min(seed, limit)
        scaled_time, slope = _time_and_derivative(branch, trial, s, c, s_minus_c, sigma)
        r = scaled_time - target
        if not math.isfinite(r):
            return _NON_FINITE_TIME, trial, 0, scaled_time
        above = (r < 0.0) == increasing
        if above:
            lower = max(lower, trial)
        else:
            upper = min(upper, trial)
        if math.isnan(x) or abs(r) < abs(residual):
            x, residual, derivative, root_above = trial, r, slope, above

    step = 0
    while True:
        if abs(residual) <= tolerance:
            return _SOLVED, x, step, 0.0
        if root_above and x >= limit:
            return _SOLVED, x, step, 0.0  # tof within rounding of t_p: the arc is numerically parabolic
        if step == max_iterations:
            return _NOT_CONVERGED, x, step, abs(residual) / target
        x_next = math.nan
        if math.isfinite(derivative) and derivative != 0.0:
            x_next = x - residual / derivative
        if not lower < x_next < upper:  # also catches NaN
            x_next = _bisection_point(lower, upper)
        x_next = min(x_next, limit)
        if abs(x_next - x) <= 2.0 * _EPS * x:
            return _SOLVED, x, step, 0.0  # at machine resolution: no representable x does better
        x = x_next
        step += 1
        scaled_time, derivative = _time_and_derivative(branch, x, s, c, s_minus_c, sigma)
        residual = scaled_time - target
        if not math.isfinite(residual):
            return _NON_FINITE_TIME, x, step, scaled_time
        root_above = (residual < 0.0) == increasing
        if root_above:
            lower = max(lower, x)
        else:
            upper = min(upper, x)


def _transfer_geometry(x1: float, y1: float, x2: float, y2: float, prograde: bool) -> tuple:
    """Stage 1: radii, the swept angle and the triangle of the arc, from the two positions (km).

    Returns ``(radius1, radius2, transfer_angle, collinear_tolerance, sin_half_squared,
    cos_half_squared, sin_transfer, chord, semiperimeter, s_minus_c, sigma)``.
    """
    radius1 = math.hypot(x1, y1)
    radius2 = math.hypot(x2, y2)
    cross = x1 * y2 - y1 * x2
    dot = x1 * x2 + y1 * y2
    counter_clockwise_angle = math.atan2(cross, dot) % _TWO_PI
    transfer_angle = counter_clockwise_angle if prograde else (_TWO_PI - counter_clockwise_angle) % _TWO_PI
    collinear_tolerance = COLLINEAR_ANGLE_TOLERANCE * max(radius1 / radius2, radius2 / radius1)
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
    return (radius1, radius2, transfer_angle, collinear_tolerance, sin_half_squared, cos_half_squared,
            sin_transfer, chord, semiperimeter, s_minus_c, sigma)


def _elliptic_arc(s: float, c: float, s_minus_c: float, sigma: float, target: float, parabolic_scaled: float,
                  slope_scaled: float, rtol: float, max_iterations: int) -> tuple:
    """Stage 2 on the lower or upper branch: seeds, Newton on d = a - a_m, the shape factors.

    Returns ``(status, branch, semimajor_axis, shape_scale, shape_factor_p, shape_factor_e,
    iterations, x, figure)``, x the Newton variable (here d) and figure as
    :func:`_safeguarded_newton` returns them; Eq. (9)'s p and e follow from the shape factors.
    """
    half_s = 0.5 * s
    minimum_energy_scaled = _elliptic_time_scaled(0.0, s, c, s_minus_c, sigma, False)[0]
    upper_branch = target > minimum_energy_scaled
    branch = _UPPER if upper_branch else _LOWER
    # Seeds from the two ends of each branch; the solver evaluates both and starts from the
    # better. Near a_m, sqrt(mu) t ~ sqrt(mu) t_m +/- 2 s sqrt(a - a_m).
    near_minimum_energy = (abs(target - minimum_energy_scaled) / (2.0 * s)) ** 2
    if upper_branch:
        # Far above t_m, alpha -> 2 pi: sqrt(mu) t ~ 2 pi a^(3/2) - sqrt(mu) t_p.
        far = ((target + parabolic_scaled) / _TWO_PI) ** (2.0 / 3.0) - half_s
        limit = math.inf  # t(a) grows without bound: no parabolic limit on this branch
    else:
        # Near the parabola, sqrt(mu) t ~ sqrt(mu) t_p + K/a.
        far = _safe_ratio(slope_scaled, target - parabolic_scaled) - half_s
        limit = _PARABOLIC_AXIS_FACTOR * s
    # d = 0 (tof = t_m exactly) is a valid seed: T is finite there, only dT/da is infinite.
    status, d, iterations, figure = _safeguarded_newton(
        branch, s, c, s_minus_c, sigma, near_minimum_energy, far if far > 0.0 else math.nan, target,
        upper_branch, rtol, max_iterations, limit)  # t(a) rises on the upper branch, falls on the lower
    semimajor_axis = half_s + d
    alpha0 = 2.0 * math.atan2(math.sqrt(s), math.sqrt(2.0 * d))
    beta = sigma * 2.0 * math.atan2(math.sqrt(s_minus_c), math.sqrt(c + 2.0 * d))
    # Eq. (9): p = 4 a (s - r1)(s - r2) sin^2((alpha + beta)/2) / c^2, and e^2 = 1 - p/a,
    # rewritten as c^2 e^2 = (r1 - r2)^2 + 4 r1 r2 sin^2(theta/2) cos^2((alpha + beta)/2) so
    # that small eccentricities do not cancel. On the upper branch alpha = 2 pi - alpha0 and
    # sin^2, cos^2 of (alpha + beta)/2 equal those of (alpha0 - beta)/2: using the latter
    # avoids sin(pi - x) for small x, which loses x's relative precision when a is large.
    half_sum = 0.5 * (alpha0 - beta) if upper_branch else 0.5 * (alpha0 + beta)
    return (status, branch, semimajor_axis, semimajor_axis, math.sin(half_sum) ** 2, math.cos(half_sum) ** 2,
            iterations, d, figure)


def _hyperbolic_arc(s: float, c: float, s_minus_c: float, sigma: float, target: float, parabolic_scaled: float,
                    slope_scaled: float, rtol: float, max_iterations: int) -> tuple:
    """Stage 2 on the hyperbolic branch: seeds, Newton on A = -a, the shape factors (as :func:`_elliptic_arc`)."""
    # Fast transfers: sqrt(mu) t ~ sqrt(A) (s - sigma (s - c)) (a straight line at the excess
    # speed); slow ones: sqrt(mu) t ~ sqrt(mu) t_p - K/A. A must stay > 0 (A = 0 is the
    # degenerate infinite-energy line); a seed that underflowed is lifted to the smallest normal
    # float, and the bracket does the rest.
    fast = max((target / (s - sigma * s_minus_c)) ** 2, _SMALLEST_NORMAL)
    near_parabolic = max(_safe_ratio(slope_scaled, parabolic_scaled - target), _SMALLEST_NORMAL)
    status, big_a, iterations, figure = _safeguarded_newton(
        _HYPERBOLIC, s, c, s_minus_c, sigma, fast, near_parabolic, target, True, rtol, max_iterations,
        _PARABOLIC_AXIS_FACTOR * s)
    alpha = 2.0 * math.asinh(math.sqrt(s / (2.0 * big_a)))
    beta = sigma * 2.0 * math.asinh(math.sqrt(s_minus_c / (2.0 * big_a)))
    half_sum = 0.5 * (alpha + beta)
    # Hyperbolic Eq. (9): p = 4 A (s - r1)(s - r2) sinh^2(...)/c^2, e^2 = 1 + p/A.
    return (status, _HYPERBOLIC, -big_a, big_a, math.sinh(half_sum) ** 2, math.cosh(half_sum) ** 2,
            iterations, big_a, figure)


def _solve_arc(x1: float, y1: float, x2: float, y2: float, tof: float, mu: float, prograde: bool, rtol: float,
               max_iterations: int) -> tuple:
    """The whole solve on validated inputs: geometry, the branch's Newton solve, elements, velocities.

    Returns the 15 floats named by ``_FIELDS``: ``status`` (``_SOLVED`` or a failure code), the
    velocities, a, e, p, nu1, nu2, the transfer angle, the iterations, the branch code, and two
    figures describing a failure.
    """
    nan = math.nan
    (radius1, radius2, transfer_angle, collinear_tolerance, sin_half_squared, _, sin_transfer, chord,
     s, s_minus_c, sigma) = _transfer_geometry(x1, y1, x2, y2, prograde)
    distance_to_collinear = min(transfer_angle, abs(transfer_angle - math.pi), _TWO_PI - transfer_angle)
    if not distance_to_collinear >= collinear_tolerance:
        return (float(_COLLINEAR), nan, nan, nan, nan, nan, nan, nan, nan, nan, transfer_angle, 0.0, nan,
                transfer_angle, collinear_tolerance)
    target = math.sqrt(mu) * tof
    parabolic_scaled = _parabolic_time_scaled(s, chord, s_minus_c, sigma)
    slope_scaled = _parabolic_time_slope_scaled(s, s_minus_c, sigma)
    if target > parabolic_scaled:
        arc = _elliptic_arc(s, chord, s_minus_c, sigma, target, parabolic_scaled, slope_scaled, rtol, max_iterations)
    else:
        arc = _hyperbolic_arc(s, chord, s_minus_c, sigma, target, parabolic_scaled, slope_scaled, rtol, max_iterations)
    status, branch, semimajor_axis, shape_scale, shape_factor_p, shape_factor_e, iterations, x, figure = arc
    if status != _SOLVED:
        return (float(status), nan, nan, nan, nan, nan, nan, nan, nan, nan, transfer_angle, float(iterations),
                float(branch), x, figure)
    # Eq. (9) on either branch: p = 4 a (s - r1)(s - r2) sin^2(.)/c^2 (A and sinh^2 if hyperbolic).
    p = 4.0 * shape_scale * radius1 * radius2 * sin_half_squared * shape_factor_p / chord**2
    eccentricity = math.sqrt((radius1 - radius2) ** 2 + 4.0 * radius1 * radius2 * sin_half_squared * shape_factor_e) / chord
    if not (math.isfinite(p) and p > 0.0):
        return (float(_NON_POSITIVE_P), nan, nan, nan, nan, semimajor_axis, nan, p, nan, nan, transfer_angle,
                float(iterations), float(branch), p, semimajor_axis)

    # Lagrange coefficients over the swept angle; 1 - cos(theta) = 2 sin^2(theta/2).
    one_minus_cos = 2.0 * sin_half_squared
    f = 1.0 - radius2 / p * one_minus_cos
    g = radius1 * radius2 * sin_transfer / math.sqrt(mu * p)
    g_dot = 1.0 - radius1 / p * one_minus_cos
    v1x, v1y = (x2 - f * x1) / g, (y2 - f * y1) / g
    v2x, v2y = (g_dot * x2 - x1) / g, (g_dot * y2 - y1) / g
    if not (math.isfinite(v1x) and math.isfinite(v1y) and math.isfinite(v2x) and math.isfinite(v2y)):
        return (float(_NON_FINITE_VELOCITY), v1x, v1y, v2x, v2y, semimajor_axis, eccentricity, p, nan, nan,
                transfer_angle, float(iterations), float(branch), nan, nan)

    # Eq. (10) gives e cos(nu) = p/r - 1; the radial velocity r_dot = sqrt(mu/p) e sin(nu) fixes
    # the sign (and, via atan2, keeps nu accurate near 0 and pi where acos is ill-conditioned).
    radial_velocity1 = (x1 * v1x + y1 * v1y) / radius1
    nu1 = math.atan2(radial_velocity1 * math.sqrt(p / mu), p / radius1 - 1.0)
    if nu1 == -math.pi:
        nu1 = math.pi
    nu2 = nu1 + transfer_angle
    finite = (math.isfinite(semimajor_axis) and math.isfinite(eccentricity) and math.isfinite(nu1)
              and math.isfinite(nu2))
    return (float(_SOLVED if finite else _NON_FINITE_ELEMENTS), v1x, v1y, v2x, v2y, semimajor_axis, eccentricity, p,
            nu1, nu2, transfer_angle, float(iterations), float(branch), nan, nan)


def _solve_rows(position1, position2, tof, mu, prograde, rtol, max_iterations, out) -> None:
    """:func:`_solve_arc` of every row of ``position1``, ``position2`` (n, 2), ``tof``, ``prograde`` (n,) into ``out`` (n, 15)."""
    for i in range(tof.shape[0]):
        row = _solve_arc(position1[i, 0], position1[i, 1], position2[i, 0], position2[i, 1], tof[i], mu,
                         prograde[i], rtol, max_iterations)
        for k in range(_RESULT_SIZE):
            out[i, k] = row[k]


#: The solver's functions in the order they must be compiled (each calls only those before it).
_KERNEL_FUNCTIONS = ("_x_minus_sin", "_sinh_minus_x", "_parabolic_time_scaled", "_parabolic_time_slope_scaled",
                     "_elliptic_time_scaled", "_hyperbolic_time_scaled", "_time_and_derivative", "_safe_ratio",
                     "_bisection_point", "_safeguarded_newton", "_transfer_geometry", "_elliptic_arc",
                     "_hyperbolic_arc", "_solve_arc", "_solve_rows")
_COMPILED_ROWS = None


def _compiled_rows():
    """:func:`_solve_rows` compiled by Numba from this module's own source, or None without Numba.

    Each function is compiled with the solver functions it calls pointed at their compiled
    versions; "numpy" error model, so a division by zero or an overflow gives inf / NaN (then a
    failure code), as the checks expect. Compiled once per process (a few seconds).
    """
    global _COMPILED_ROWS
    if _COMPILED_ROWS is None:
        try:
            import numba
        except ImportError:
            _COMPILED_ROWS = False
        else:
            namespace = njit_chain(globals(), _KERNEL_FUNCTIONS)
            _COMPILED_ROWS = namespace["_solve_rows"]
    return _COMPILED_ROWS or None


# --------------------------------------------------------------------------------------------
# Many revolutions, and the half revolution in the plane: Izzo's variable (plain Python)
# --------------------------------------------------------------------------------------------

#: ``LambertSolution.branch`` of a solution with one revolution or more: on which side of the
#: minimum of Izzo's time curve T(x) it lies (:func:`_izzo_time`; "left": x below the minimum's,
#: "right": above). Every time of flight above the least one has one solution on each.
REVOLUTION_BRANCHES = ("left", "right")
#: Most whole revolutions a Lambert arc may make (MAX_ABS_ANGLE / 2 pi is ~16,000).
MAX_REVOLUTIONS = 100_000


def _izzo_time(x: float, lam: float, revolutions: int) -> float:
    """Izzo's non-dimensional time of flight T = sqrt(2 mu / s^3) t at the variable ``x``.

    Lagrange's equation (the module docstring) in D. Izzo, "Revisiting Lambert's problem", Celestial
    Mechanics and Dynamical Astronomy 121 (2015), Eqs. (6)-(9): x^2 = 1 - a_m / a with a_m = s/2
    (x = 0 the minimum-energy ellipse, |x| < 1 ellipses, x = 1 the parabola, x > 1 hyperbolas) and
    lam = sqrt(r1 r2) cos(theta/2) / s in (-1, 1). With cos(alpha/2) = x, sin(beta/2) = lam sqrt(1 - x^2),

        T = [2 pi M + (alpha - sin alpha) - (beta - sin beta)] / (2 (1 - x^2)^(3/2)),

    and the same with sinh, cosh for x > 1 (M = 0 only). Decreasing in x for M = 0; for M >= 1 it
    tends to infinity at x = -1 and x = 1 with one minimum between.
    """
    if x == 1.0:
        return 2.0 / 3.0 * (1.0 - lam**3)
    one_minus_x2 = (1.0 - x) * (1.0 + x)
    if one_minus_x2 <= 0.0 and x < 1.0:  # x = -1: the time of flight is unbounded there
        return math.inf
    if x < 1.0:
        alpha = 2.0 * math.acos(x)
        beta = 2.0 * math.asin(lam * math.sqrt(one_minus_x2))
        return (_TWO_PI * revolutions + _x_minus_sin(alpha) - _x_minus_sin(beta)) / (2.0 * one_minus_x2**1.5)
    alpha = 2.0 * math.acosh(x)
    beta = 2.0 * math.asinh(lam * math.sqrt(-one_minus_x2))
    return (_sinh_minus_x(alpha) - _sinh_minus_x(beta)) / (2.0 * (-one_minus_x2) ** 1.5)


def _izzo_time_slope_numerator(x: float, lam: float, revolutions: int) -> float:
    """(1 - x^2) dT/dx = 3 T x - 2 + 2 lam^3 x / y (Izzo 2015, Eq. 22), y = sqrt(1 - lam^2 (1 - x^2)):
    its sign is the slope's on (-1, 1), zero at the minimum time of M >= 1 revolutions."""
    y = math.sqrt(1.0 - lam * lam * (1.0 - x) * (1.0 + x))
    return 3.0 * _izzo_time(x, lam, revolutions) * x - 2.0 + 2.0 * lam**3 * x / y


def _izzo_root(function, low: float, high: float, max_iterations: int) -> tuple[float, int]:
    """The root of ``function`` between ``low`` and ``high`` (of opposite signs): Brent's method to
    the last bits of x; (root, iterations)."""
    from scipy.optimize import brentq

    root, result = brentq(function, low, high, xtol=1e-300, rtol=4.0 * _EPS, maxiter=max_iterations,
                          full_output=True, disp=False)
    if not result.converged:
        raise LambertError(f"Lambert solve (Izzo's variable) did not converge in {max_iterations} iterations "
                           f"(x in [{low!r}, {high!r}])")
    return float(root), int(result.iterations)


def _izzo_end(target: float, lam: float, revolutions: int, side: float) -> float:
    """An x on the open end of (-1, 1) at ``side`` (-1 or +1) where T(x) exceeds ``target``."""
    gap = 1e-2
    while gap > 1e-15:  # below, 1 - gap rounds to 1 and x would sit on the end itself
        x = side * (1.0 - gap)
        if _izzo_time(x, lam, revolutions) > target:
            return x
        gap *= 1e-2
    raise LambertError(f"no arc: the time of flight is beyond what {revolutions} revolutions can represent")


def _izzo_solve_x(target: float, lam: float, revolutions: int, branch: str | None,
                  max_iterations: int) -> tuple[float, int, float]:
    """Izzo's x with T(x) = ``target``: (x, iterations, T_min), T_min the least T of
    ``revolutions`` (0 for M = 0, none being)."""
    if revolutions == 0:
        low = _izzo_end(target, lam, 0, -1.0)
        high = 1.0
        while _izzo_time(high, lam, 0) > target:
            high = 2.0 * high
            if high > 1e150:
                raise LambertError("no single-revolution arc is fast enough (the time of flight is too short)")
        root, iterations = _izzo_root(lambda x: _izzo_time(x, lam, 0) - target, low, high, max_iterations)
        return root, iterations, 0.0
    # The minimum time first: the slope's numerator is negative near x = -1 and positive near 1.
    left_end = _izzo_end(1.0 / _EPS, lam, revolutions, -1.0)
    right_end = _izzo_end(1.0 / _EPS, lam, revolutions, 1.0)
    x_min, first = _izzo_root(lambda x: _izzo_time_slope_numerator(x, lam, revolutions), left_end, right_end,
                              max_iterations)
    time_min = _izzo_time(x_min, lam, revolutions)
    if not target > time_min:
        raise _ShortOfRevolutions(time_min)
    if branch == "left":
        low, high = _izzo_end(target, lam, revolutions, -1.0), x_min
    else:
        low, high = x_min, _izzo_end(target, lam, revolutions, 1.0)
    root, iterations = _izzo_root(lambda x: _izzo_time(x, lam, revolutions) - target, low, high, max_iterations)
    return root, first + iterations, time_min


class _ShortOfRevolutions(Exception):
    """The time of flight is at or below the least time of the asked revolutions (non-dimensional)."""

    def __init__(self, time_min: float):
        super().__init__(time_min)
        self.time_min = time_min


def _solve_izzo(x1: float, y1: float, x2: float, y2: float, tof: float, mu: float, prograde: bool,
                revolutions: int, branch: str | None, max_iterations: int) -> "LambertSolution":
    """The planar Lambert arc sweeping ``revolutions`` whole turns plus the transfer angle, by Izzo's
    variable (no f and g: the velocities' radial and transverse parts, Izzo 2015 Eqs. (12)-(13),
    defined in the plane at theta = pi as well)."""
    (radius1, radius2, transfer_angle, tolerance, sin_half_squared, cos_half_squared, _, chord, s, _,
     beyond_pi) = _transfer_geometry(x1, y1, x2, y2, prograde)
    if not min(transfer_angle, _TWO_PI - transfer_angle) >= tolerance:
        raise LambertError(
            f"r1 = {[x1, y1]} km and r2 = {[x2, y2]} km are collinear with the focus on one ray (transfer angle "
            f"{transfer_angle!r} rad, within {tolerance:.3g} rad of a whole number of turns): no conic arc joins "
            "them in the direction of motion but a rectilinear one")
    # lam = sqrt(1 - c/s) with the sign of cos(theta/2), from s (s - c) = r1 r2 cos^2(theta/2).
    lam = beyond_pi * math.sqrt(radius1 * radius2 * cos_half_squared) / s
    target = math.sqrt(2.0 * mu / s**3) * tof
    try:
        x, iterations, _ = _izzo_solve_x(target, lam, revolutions, branch, max_iterations)
    except _ShortOfRevolutions as short:
        t_min = short.time_min / math.sqrt(2.0 * mu / s**3)
        raise LambertError(
            f"tof = {tof!r} s is at or below the shortest {revolutions}-revolution arc between r1 and r2 "
            f"({t_min:.6g} s): ask fewer revolutions or a longer time") from None
    y = math.sqrt(1.0 - lam * lam * (1.0 - x) * (1.0 + x))
    gamma = math.sqrt(0.5 * mu * s)
    rho = (radius1 - radius2) / chord
    # sigma = sqrt(1 - rho^2) = 2 sqrt(r1 r2) sin(theta/2) / c, with no cancellation near rho = +-1.
    sigma = 2.0 * math.sqrt(radius1 * radius2 * sin_half_squared) / chord
    radial1 = gamma * ((lam * y - x) - rho * (lam * y + x)) / radius1
    radial2 = -gamma * ((lam * y - x) + rho * (lam * y + x)) / radius2
    transverse1 = gamma * sigma * (y + lam * x) / radius1
    transverse2 = gamma * sigma * (y + lam * x) / radius2
    turn = 1.0 if prograde else -1.0

    def velocity(px: float, py: float, radius: float, radial: float, transverse: float) -> np.ndarray:
        ux, uy = px / radius, py / radius
        return np.array((radial * ux - turn * transverse * uy, radial * uy + turn * transverse * ux))

    v1 = velocity(x1, y1, radius1, radial1, transverse1)
    v2 = velocity(x2, y2, radius2, radial2, transverse2)
    a = 0.5 * s / ((1.0 - x) * (1.0 + x)) if x != 1.0 else math.inf
    p = (radius1 * transverse1) ** 2 / mu
    e_cos, e_sin = p / radius1 - 1.0, math.sqrt(p / mu) * radial1
    nu1 = math.atan2(e_sin, e_cos)
    if revolutions:
        branch_name = branch
    else:
        branch_name = "hyperbolic" if x >= 1.0 else ("lower" if x >= 0.0 else "upper")
    solution = LambertSolution(
        v1=v1, v2=v2, a=a, e=math.hypot(e_cos, e_sin), p=p, nu1=nu1, nu2=nu1 + transfer_angle,
        transfer_angle=transfer_angle, tof=tof,
        iterations=iterations, branch=branch_name, prograde=prograde, revolutions=revolutions)
    if not (np.isfinite(v1).all() and np.isfinite(v2).all() and math.isfinite(p) and p > 0.0):
        raise LambertError(f"non-finite or degenerate arc for r1 = {[x1, y1]} km, r2 = {[x2, y2]} km, tof = {tof!r} s")
    return solution


# --------------------------------------------------------------------------------------------
# Input validation: one set of rules, for one problem or n
# --------------------------------------------------------------------------------------------


def _index_list(indices: np.ndarray) -> str:
    """'[3, 17, ...] (5 of 100)' for an error message."""
    indices = np.asarray(indices).ravel()
    shown = indices[:_INDICES_SHOWN].tolist()
    more = f", ... ({indices.size} in all)" if indices.size > _INDICES_SHOWN else ""
    return f"{shown}{more}"


def _real_array(value: object, name: str, what: str) -> np.ndarray:
    """``value`` as a float64 array of real numbers (no strings, bools, complex), or LambertError."""
    try:
        return np.array(errors.real_array(value, name), dtype=float)
    except errors.OrbitEnvInputError:
        raise LambertError(f"{name} must be {what}; got {errors.describe(value)}") from None


def _as_position(value: object, name: str) -> tuple[float, float]:
    """One position (x, y), km: a finite real (2,) vector away from the focus."""
    position = _real_array(value, name, "a planar position of 2 real numbers, km")
    if position.shape != (2,):
        raise LambertError(f"{name} must have shape (2,), km; got shape {position.shape}: {value!r}")
    x, y = float(position[0]), float(position[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise LambertError(f"{name} must be finite, km; got {[x, y]}")
    if math.hypot(x, y) < MIN_POSITION_NORM:
        raise LambertError(f"{name} = {[x, y]} km is at the focus (|{name}| < {MIN_POSITION_NORM} km)")
    return x, y


def _as_positions(value: object, name: str) -> np.ndarray:
    """n positions, km, as an (n, 2) float array: the rules of :func:`_as_position` for each row."""
    positions = _real_array(value, name, "planar positions of shape (n, 2) (real numbers), km")
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise LambertError(f"{name} must have shape (n, 2), km; got shape {positions.shape}")
    finite = np.isfinite(positions).all(axis=1)
    if not finite.all():
        raise LambertError(f"{name} must be finite, km; problems {_index_list(np.flatnonzero(~finite))} are not")
    at_focus = np.hypot(positions[:, 0], positions[:, 1]) < MIN_POSITION_NORM
    if at_focus.any():
        raise LambertError(f"{name} is at the focus (|{name}| < {MIN_POSITION_NORM} km) for problems "
                           f"{_index_list(np.flatnonzero(at_focus))}")
    return positions


def _as_times(value: object, n: int) -> np.ndarray:
    """n times of flight, s, as an (n,) float array: each as :func:`_as_positive_finite` demands."""
    what = f"a number or an array of shape ({n},), s"
    try:
        times = np.array(np.broadcast_to(_real_array(value, "tof", what), (n,)))
    except ValueError as error:  # LambertError, or a shape that does not broadcast
        if isinstance(error, LambertError):
            raise
        raise LambertError(f"tof must be {what}; got {errors.describe(value)}") from None
    bad = ~(np.isfinite(times) & (times > 0.0))
    if bad.any():
        raise LambertError(f"tof must be positive and finite, s; problems {_index_list(np.flatnonzero(bad))} are not")
    return times


def _as_prograde(value: object, n: int | None = None) -> bool | np.ndarray:
    """The direction of motion: a bool (``n`` None), or a bool or bool array of shape (n,) as (n,) bools.

    Only real booleans are accepted (``prograde="False"`` is an error, not True): the single and
    batched solvers take the same values.
    """
    if n is None and isinstance(value, (bool, np.bool_)):
        return bool(value)
    directions = np.asarray(value) if isinstance(value, (bool, np.bool_, np.ndarray, list, tuple)) else None
    shapes = ((),) if n is None else ((), (n,))
    if directions is None or directions.dtype != bool or directions.shape not in shapes:
        allowed = "True or False" if n is None else f"a bool or a bool array of shape ({n},)"
        raise LambertError(f"prograde must be {allowed}; got {errors.describe(value)}")
    return bool(directions) if n is None else np.array(np.broadcast_to(directions, (n,)))


def _as_positive_finite(value: object, name: str, unit: str) -> float:
    try:
        number = errors.real_number(value, name)
    except errors.OrbitEnvInputError:
        raise LambertError(f"{name} must be a positive finite number, {unit}; got {errors.describe(value)}") from None
    if number <= 0.0:
        raise LambertError(f"{name} must be positive and finite, {unit}; got {number!r}")
    return number


def _solver_options(mu: object, rtol: object, max_iterations: object) -> tuple[float, float, int]:
    mu = _as_positive_finite(mu, "mu", "km^3/s^2")
    rtol = _as_positive_finite(rtol, "rtol", "dimensionless")
    if rtol >= 1.0:
        raise LambertError(f"rtol must be below 1; got {rtol!r}")
    try:
        iterations = errors.integer(max_iterations, "max_iterations", low=1)
    except errors.OrbitEnvInputError as error:
        raise LambertError(str(error).replace("must be an integer", "must be an integer >= 1")) from None
    return mu, rtol, iterations


def _failure(status: int, rows: np.ndarray, detail1: np.ndarray, detail2: np.ndarray, what: str, rtol: float,
             max_iterations: int) -> LambertError:
    """The error for the problems ``rows`` that ended with ``status`` (``what`` names them)."""
    first1, first2 = float(detail1[0]), float(detail2[0])
    if status == _COLLINEAR:
        return LambertError(
            f"r1 and r2 are collinear with the focus for {what} (transfer angle {first1!r} rad is within "
            f"{first2:.3g} rad of 0 or pi, {COLLINEAR_ANGLE_TOLERANCE} rad x the radius ratio): the transfer "
            "plane and the f-g velocities are undefined or inaccurate")
    if status == _NON_FINITE_TIME:
        return LambertError(f"sqrt(mu) * time of flight evaluated to {first2!r} km^(3/2) for {what} (at the "
                            f"semimajor-axis variable x = {first1!r} km)")
    if status == _NOT_CONVERGED:
        return LambertError(f"Lambert solve did not converge in {max_iterations} iterations for {what} "
                            f"(|residual| up to {float(np.max(detail2)):.3e} relative to the time of flight, "
                            f"rtol = {rtol!r})")
    if status == _NON_POSITIVE_P:
        return LambertError(f"semi-latus rectum p = {first1!r} km is not positive (a = {first2!r} km) for {what}")
    if status == _NON_FINITE_VELOCITY:
        return LambertError(f"non-finite velocity for {what}")
    return LambertError(f"non-finite orbital elements for {what}")


def _solve_arc_in_python(x1, y1, x2, y2, tof, mu, prograde, rtol, max_iterations) -> tuple:
    """:func:`_solve_arc` as Python, a floating-point range error reported as non-finite elements.

    Only absurd magnitudes reach it (e.g. tof ~ 1e300 s, where a^(3/2) overflows); compiled, the
    same arithmetic gives inf, which the checks report the same way.
    """
    try:
        return _solve_arc(x1, y1, x2, y2, tof, mu, prograde, rtol, max_iterations)
    except (OverflowError, ZeroDivisionError):
        return (float(_NON_FINITE_ELEMENTS),) + (math.nan,) * (_RESULT_SIZE - 1)


#: Names accepted for ``lambert_batch``'s ``backend``.
BATCH_BACKENDS = ("auto", "python", "numba")


def _kernel_for(backend: object):
    """The compiled rows for ``backend``, or None for Python rows; LambertError for a bad name."""
    if not isinstance(backend, str) or backend not in BATCH_BACKENDS:
        raise LambertError(f"backend must be one of {BATCH_BACKENDS}, got {backend!r}")
    if backend == "python":
        return None
    kernel = _compiled_rows()
    if kernel is None and backend == "numba":
        raise LambertError("backend='numba' needs the optional numba package (the fast extra: pip install numba)")
    return kernel


def _solve_validated(position1: np.ndarray, position2: np.ndarray, tof: np.ndarray, mu: float,
                     prograde: np.ndarray, rtol: float, max_iterations: int, kernel) -> np.ndarray:
    """The (n, 15) results of every problem: by the compiled rows ``kernel``, or Python row by row (None)."""
    out = np.empty((tof.shape[0], _RESULT_SIZE))
    if kernel is not None:
        kernel(position1, position2, tof, mu, prograde, rtol, max_iterations, out)
        return out
    for i in range(tof.shape[0]):
        out[i] = _solve_arc_in_python(float(position1[i, 0]), float(position1[i, 1]), float(position2[i, 0]),
                                      float(position2[i, 1]), float(tof[i]), mu, bool(prograde[i]), rtol,
                                      max_iterations)
    return out


def _raise_failures(results: np.ndarray, rtol: float, max_iterations: int, describe) -> None:
    """Raise for the first failure code among ``results`` (``describe(rows)`` names the problems)."""
    status = results[:, 0]
    failed = np.flatnonzero(status != _SOLVED)
    if failed.size:
        code = int(status[failed[0]])
        rows = failed[status[failed] == code]
        raise _failure(code, rows, results[rows, 13], results[rows, 14], describe(rows), rtol, max_iterations)


# --------------------------------------------------------------------------------------------
# The two entry points
# --------------------------------------------------------------------------------------------


def lambert(
    r1: object,
    r2: object,
    tof: float,
    mu: float = MU_EARTH,
    *,
    prograde: bool = True,
    revolutions: int = 0,
    branch: str | None = None,
    rtol: float = 1e-13,
    max_iterations: int = 100,
) -> LambertSolution:
    """Solve the planar Lambert problem: the coasting arc from r1 to r2 in tof.

    A single revolution (``revolutions=0``) by the paper's Lagrange form; with whole revolutions
    besides the transfer angle, or at a transfer angle of exactly pi (where the 3-D f-g formulation
    is singular but the planar transfer is well defined), by Izzo's variable, which gives the
    velocities' radial and transverse parts directly (:func:`_solve_izzo`).

    Args:
        r1: initial position, km, Cartesian, shape (2,).
        r2: final position, km, Cartesian, shape (2,).
        tof: time of flight, s, > 0.
        mu: gravitational parameter, km^3/s^2, > 0.
        prograde: True for counter-clockwise motion (angular momentum +z); False for clockwise,
            in which case the transfer angle is measured clockwise.
        revolutions: whole turns swept besides the transfer angle, an integer in
            [0, MAX_REVOLUTIONS].
        branch: with ``revolutions >= 1``, which of the two arcs: "left" or "right"
            (:data:`REVOLUTION_BRANCHES`); must be None for a single revolution.
        rtol: relative tolerance on the time of flight at which Newton stops (0 < rtol < 1);
            the Izzo path solves to the last bits of its variable.
        max_iterations: most Newton-Raphson steps (>= 1).

    Returns:
        The :class:`LambertSolution`.

    Raises:
        LambertError: bad inputs (tof, mu, rtol not positive finite; a position not a finite,
            nonzero (2,) vector; r1, r2 on one ray from the focus; a bad revolutions or branch),
            a tof at or below the shortest arc of the asked revolutions, no convergence within
            max_iterations, or a non-finite result.
    """
    x1, y1 = _as_position(r1, "r1")
    x2, y2 = _as_position(r2, "r2")
    tof = _as_positive_finite(tof, "tof", "s")
    mu, rtol, max_iterations = _solver_options(mu, rtol, max_iterations)
    prograde = _as_prograde(prograde)
    try:
        revolutions = errors.integer(revolutions, "revolutions", low=0, high=MAX_REVOLUTIONS)
    except errors.OrbitEnvInputError as error:
        raise LambertError(str(error)) from None
    if revolutions and (not isinstance(branch, str) or branch not in REVOLUTION_BRANCHES):
        raise LambertError(f"branch must be one of {REVOLUTION_BRANCHES} with revolutions = {revolutions}; "
                           f"got {errors.describe(branch)}")
    if not revolutions and branch is not None:
        raise LambertError(f"branch must be None for a single revolution (revolutions = 0); got {errors.describe(branch)}")
    if revolutions:
        return _solve_izzo(x1, y1, x2, y2, tof, mu, prograde, revolutions, branch, max_iterations)
    # One problem: plain Python (Numba's call overhead and first compilation would cost more).
    row = _solve_arc_in_python(x1, y1, x2, y2, tof, mu, prograde, rtol, max_iterations)
    if row[0] == _COLLINEAR and abs(row[13] - math.pi) < 0.5 * math.pi:
        # Within the f-g tolerance of theta = pi: in the plane the arc is well defined.
        return _solve_izzo(x1, y1, x2, y2, tof, mu, prograde, 0, None, max_iterations)
    if row[0] != _SOLVED:
        raise _failure(int(row[0]), np.zeros(1, dtype=int), np.array([row[13]]), np.array([row[14]]),
                       f"r1 = {[x1, y1]} km, r2 = {[x2, y2]} km, tof = {tof!r} s, mu = {mu!r} km^3/s^2",
                       rtol, max_iterations)
    return LambertSolution(
        v1=np.array((row[1], row[2])), v2=np.array((row[3], row[4])), a=row[5], e=row[6], p=row[7],
        nu1=row[8], nu2=row[9], transfer_angle=row[10], tof=tof, iterations=int(row[11]),
        branch=BRANCHES[int(row[12])], prograde=prograde,
    )


def lambert_batch(
    r1: object,
    r2: object,
    tof: object,
    mu: float = MU_EARTH,
    *,
    prograde: bool | object = True,
    rtol: float = 1e-13,
    max_iterations: int = 100,
    backend: str = "auto",
) -> LambertBatchSolution:
    """Solve n planar single-revolution Lambert problems at once (:func:`lambert` for each row).

    The same solver as :func:`lambert`, compiled by Numba when it is installed (the ``fast``
    extra; ~1M solves/s here), else run as Python row by row: each row equals ``lambert`` of it
    (to the last bit in Python; compiled, to within the C library's rounding of the elementary
    functions).

    Args:
        r1: initial positions, km, Cartesian, shape (n, 2).
        r2: final positions, km, Cartesian, shape (n, 2).
        tof: times of flight, s, > 0, shape (n,) (or one number for all).
        mu: gravitational parameter, km^3/s^2, > 0.
        prograde: True for counter-clockwise motion; one bool or a bool array of shape (n,).
        rtol: relative tolerance on the time of flight (0 < rtol < 1).
        max_iterations: most Newton-Raphson steps (>= 1).
        backend: "auto" (compiled when Numba is installed, else Python), "python" or "numba".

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
    times = _as_times(tof, n)
    mu, rtol, max_iterations = _solver_options(mu, rtol, max_iterations)
    directions = _as_prograde(prograde, n)
    kernel = _kernel_for(backend)
    results = _solve_validated(position1, position2, times, mu, directions, rtol, max_iterations, kernel)
    _raise_failures(results, rtol, max_iterations, lambda rows: f"problems {_index_list(rows)}")
    return LambertBatchSolution(
        v1=results[:, 1:3].copy(), v2=results[:, 3:5].copy(), a=results[:, 5].copy(), e=results[:, 6].copy(),
        p=results[:, 7].copy(), nu1=results[:, 8].copy(), nu2=results[:, 9].copy(),
        transfer_angle=results[:, 10].copy(), tof=times, iterations=results[:, 11].astype(np.int64),
        branch=np.array(BRANCHES)[results[:, 12].astype(np.int64)], prograde=directions,
    )


def two_impulse_delta_v(states: np.ndarray, targets: np.ndarray, tof: np.ndarray, mu: float,
                        cap: np.ndarray) -> np.ndarray:
    """The impulsive cost to go, km/s: for each row, the two-impulse delta-V from polar state
    ``states[i]`` (km, rad, km/s, rad/s) to the polar target state ``targets[i]`` reached
    ``tof[i]`` s later, along the single-revolution Lambert arc in the state's direction of motion:
    |v1 - v| at the start plus |v_target - v2| at the end (Section III's "LO" comparison point, from
    anywhere on the way). Rows (n, 4), (n, 4), (n,); ``cap`` (n,) or one number, km/s.

    Never raises: a row with no arc (tof <= 0, positions collinear with the focus, no convergence)
    or a cost above ``cap`` gives ``cap``, so a learning aid built on it stays bounded and finite.
    The compiled solver (:func:`lambert_batch`'s rows) when Numba is installed, else Python.
    """
    from orbit_env.kepler import polar_to_cartesian

    states = np.asarray(states, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    n = states.shape[0]
    cap = np.broadcast_to(np.asarray(cap, dtype=np.float64), (n,))
    tof = np.broadcast_to(np.asarray(tof, dtype=np.float64), (n,))
    # Kepler's polar_to_cartesian refuses states that are not finite or whose Cartesian form
    # overflows: only rows with every entry below 1e150 go to it (a product of two stays finite).
    def representable(x):
        return (np.abs(x) < 1e150).all(axis=-1)

    solvable = representable(states) & representable(targets) & (tof < 1e150) & (tof > 0.0)
    out = cap.copy()
    rows = np.flatnonzero(solvable)
    if rows.size:
        position1, v = polar_to_cartesian(states[rows])
        position2, v_target = polar_to_cartesian(targets[rows])
        results = _solve_validated(np.ascontiguousarray(position1), np.ascontiguousarray(position2),
                                   np.ascontiguousarray(tof[rows]), float(mu),
                                   np.ascontiguousarray(states[rows, 3] > 0.0), 1e-10, 60, _compiled_rows())
        solved = results[:, 0] == _SOLVED
        with np.errstate(invalid="ignore", over="ignore"):
            cost = (np.hypot(results[:, 1] - v[:, 0], results[:, 2] - v[:, 1])
                    + np.hypot(v_target[:, 0] - results[:, 3], v_target[:, 1] - results[:, 4]))
        cost = np.where(solved & np.isfinite(cost), cost, np.inf)
        out[rows] = np.minimum(cost, cap[rows])
    return out
