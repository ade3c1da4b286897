"""The Q-law: a closed-loop guidance law for many-revolution low-thrust orbit transfers.

A. E. Petropoulos, "Low-thrust orbit transfers using candidate Lyapunov functions with a mechanism
for coasting", AIAA/AAS Astrodynamics Specialist Conference, 2004 (AIAA 2004-5089), planar form.
The proximity quotient of the osculating semimajor axis a and eccentricity e to the target orbit's,

    Q = W_a S_a ((a - a_T) / adot_xx)^2 + W_e ((e - e_T) / edot_xx)^2,
    adot_xx = 2 F sqrt(a^3 (1 + e) / (mu (1 - e))),   edot_xx = 2 F p / h,
    S_a = (1 + ((a - a_T) / (3 a_T))^4)^(1/2),

(each element's distance in units of its best rate of change at the thrust F) is driven down as
fast as the thrust can: with Gauss's planar equations

    da/dt = 2 a^2 / h (e sin nu u_r + p / r u_theta),
    de/dt = (p sin nu u_r + ((p + r) cos nu + r e) u_theta) / h,

the thrust points along -(D_r, D_theta), D = dQ/da d(adot)/du + dQ/de d(edot)/du, and its rate
dQ/dt = -F |D|. The effectivity eta = |D| / max over the orbit's true anomalies of |D| says how
good the present point is for thrusting; below the cut-off eta_cut the law coasts.

Tuned once, by rules, for every scenario (not per scenario): W_a = W_e = 1; the cut-off from the
time budget, eta_cut = 0.5 max(0, 1 - 2 t_burn / t_f) with t_burn the Edelbaum spiral's burn time
|v_c(a_0) - v_c(a_T)| / F (no coasting when the burns need half of t_f or more); each step's
throttle the one of 41 in [0, 1] that leaves Q least after the step (Gauss's rates held over it:
a greedy law with finite steps otherwise flips from one side of the target to the other every
step); and no thrust once the impulsive delta-V to go (v |a - a_T| / 2a + v |e - e_T| / 2) and the
radius error to go (|a - a_T| + a |e - e_T|) are below a tenth of the tolerances.

Measured (docs/floor.md): on the 2.5-revolution raise with the angle free it lands within 0.1 km
for 0.381 km/s, 1.84 x Hohmann: the osculating eccentricity a continuous burn of 0.01 g raises
(~0.02) reads to the law as an error and it spends thrust on it (mean elements are the known
remedy, not done here). The law transfers orbit to orbit: it targets a and e
only (the argument of periapsis of a circular target is immaterial) and does not phase, so on a
scenario whose polar angle is enforced it arrives on the orbit but not at the point. Units: km, s,
rad, km/s, km/s^2.
"""

from __future__ import annotations

import math

import numpy as np

from baselines.base import ReferenceController
from orbit_env import Scenario

#: The eccentricity's weight W_e (W_a = 1). Smaller weights were tried on the 2.5-revolution
#: raise (0.3, 0.1, 0.03): each cost more or missed (docs/floor.md).
WEIGHT_E = 1.0
#: True anomalies sampled on the osculating orbit for the effectivity's best point.
EFFECTIVITY_SAMPLES = 72
_SAMPLED_ANOMALIES = np.linspace(0.0, 2.0 * math.pi, EFFECTIVITY_SAMPLES, endpoint=False)
#: S_a's constants (Petropoulos 2004: m = 3, n = 4, r = 2).
SCALE_M, SCALE_N, SCALE_R = 3.0, 4.0, 2.0
#: Relative step of the central differences of Q in a and e.
DIFFERENCE_STEP = 1e-6
#: Throttles tried for each step (the one that leaves Q least is flown).
THROTTLES = np.linspace(0.0, 1.0, 41)
#: The law stops thrusting once the impulsive delta-V to go is below this share of the
#: scenario's velocity tolerance.
DONE_FRACTION = 0.1


class QLawError(ValueError):
    """The Q-law cannot fly this scenario (its target is not a bound orbit)."""


class QLawController(ReferenceController):
    """The planar Q-law (module docstring), flown closed loop on the observed state."""

    name = "q_law"

    def __init__(self, scenario: Scenario | str) -> None:
        super().__init__(scenario)
        s = self.scenario
        self.mu = s.mu
        self.thrust = s.thrust_limit
        a_t, e_t, _, _, _ = self._elements(np.asarray(s.target_state, dtype=float))
        if not (math.isfinite(a_t) and a_t > 0.0 and e_t < 1.0):
            raise QLawError(f"{s.name!r}: the target state is not on a bound orbit (a = {a_t:.6g} km, "
                            f"e = {e_t:.6g}); the Q-law transfers between bound orbits")
        self.a_target, self.e_target = a_t, e_t
        a_0, _, _, _, _ = self._elements(np.asarray(s.initial_state, dtype=float))
        burn_time = abs(math.sqrt(self.mu / a_0) - math.sqrt(self.mu / a_t)) / self.thrust
        #: The effectivity cut-off, from the time budget (module docstring).
        self.eta_cut = 0.5 * max(0.0, 1.0 - 2.0 * burn_time / s.t_f)

    # -- the law ------------------------------------------------------------------------------------
    def _elements(self, state: np.ndarray) -> tuple[float, float, float, float, float]:
        """(a, e, nu, p, h) of a polar state: km, -, rad, km, km^2/s."""
        r, _, r_dot, theta_dot = (float(v) for v in state)
        h = r * r * theta_dot
        energy = 0.5 * (r_dot * r_dot + (r * theta_dot) ** 2) - self.mu / r
        a = -self.mu / (2.0 * energy) if energy != 0.0 else math.inf
        p = h * h / self.mu
        e_cos, e_sin = p / r - 1.0, r_dot * abs(h) / self.mu
        return a, math.hypot(e_cos, e_sin), math.atan2(e_sin, e_cos), p, abs(h)

    def _quotient(self, a: float, e: float) -> float:
        """Q(a, e) at the thrust bound (module docstring)."""
        f = self.thrust
        e = min(max(e, 0.0), 0.999999)
        a_rate = 2.0 * f * math.sqrt(a**3 * (1.0 + e) / (self.mu * (1.0 - e)))
        p = a * (1.0 - e * e)
        e_rate = 2.0 * f * p / math.sqrt(self.mu * p)
        scale = (1.0 + ((a - self.a_target) / (SCALE_M * self.a_target)) ** SCALE_N) ** (1.0 / SCALE_R)
        return scale * ((a - self.a_target) / a_rate) ** 2 + WEIGHT_E * ((e - self.e_target) / e_rate) ** 2

    def _gradient(self, a: float, e: float) -> tuple[float, float]:
        """(dQ/da, dQ/de) by central differences."""
        da = DIFFERENCE_STEP * a
        de = DIFFERENCE_STEP
        e_low = max(e - de, 0.0)
        q_a = (self._quotient(a + da, e) - self._quotient(a - da, e)) / (2.0 * da)
        q_e = (self._quotient(a, e + de) - self._quotient(a, e_low)) / (e + de - e_low)
        return q_a, q_e

    @staticmethod
    def _direction(q_a, q_e, a, e, nu, p, h):
        """(D_r, D_theta) at true anomaly(ies) ``nu`` of the orbit (a, e, p, h)."""
        r = p / (1.0 + e * np.cos(nu))
        d_r = q_a * 2.0 * a * a / h * e * np.sin(nu) + q_e * p * np.sin(nu) / h
        d_theta = q_a * 2.0 * a * a / h * p / r + q_e * ((p + r) * np.cos(nu) + r * e) / h
        return d_r, d_theta

    def _thrust(self, state: np.ndarray, t: float, memory) -> np.ndarray:
        if t >= self.scenario.t_f:
            return np.zeros(2)
        a, e, nu, p, h = self._elements(state)
        if not (math.isfinite(a) and a > 0.0 and e < 1.0):
            return np.zeros(2)  # off a bound orbit: nothing this law can say
        speed = math.sqrt(self.mu / a)
        to_go = speed * abs(a - self.a_target) / (2.0 * a) + 0.5 * speed * abs(e - self.e_target)
        position_to_go = abs(a - self.a_target) + a * abs(e - self.e_target)
        if (to_go < DONE_FRACTION * self.scenario.velocity_tolerance
                and position_to_go < DONE_FRACTION * self.scenario.position_tolerance):
            return np.zeros(2)
        q_a, q_e = self._gradient(a, e)
        d_r, d_theta = self._direction(q_a, q_e, a, e, nu, p, h)
        size = math.hypot(d_r, d_theta)
        if size == 0.0:
            return np.zeros(2)
        best = float(np.max(np.hypot(*self._direction(q_a, q_e, a, e, _SAMPLED_ANOMALIES, p, h))))
        if best > 0.0 and size / best < self.eta_cut:
            return np.zeros(2)
        direction = -np.array([d_r, d_theta]) / size
        return self._throttle(a, e, nu, p, h, direction) * self.thrust * direction

    def _throttle(self, a, e, nu, p, h, direction) -> float:
        """The throttle in [0, 1] whose step (Gauss's rates held over one control step) leaves Q
        least: full thrust far from the target; near it a smaller one, where full thrust would
        carry a or e past their targets (the finite steps of a greedy law otherwise flip from one
        side of the target to the other every step)."""
        r = p / (1.0 + e * math.cos(nu))
        u_r, u_theta = direction
        a_rate = 2.0 * a * a / h * (e * math.sin(nu) * u_r + p / r * u_theta)
        e_rate = (p * math.sin(nu) * u_r + ((p + r) * math.cos(nu) + r * e) * u_theta) / h
        step = self.thrust * self.scenario.control_step
        quotients = [self._quotient(a + a_rate * s * step, abs(e + e_rate * s * step)) for s in THROTTLES]
        return float(THROTTLES[int(np.argmin(quotients))])
