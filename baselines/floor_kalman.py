"""The floor tracked with a Kalman filter: the method ``floor_tracking_kf``.

:class:`~baselines.floor_plan.FloorTrackingController` feeds the navigation solution straight
into a linear feedback about the floor. Under model error that feedback pays twice: it answers
each step's navigation noise with thrust, and it can only *react* to what the thruster or the
environment does differently from the model (J2 acting over paper-leo's 2,782 s; a finite
propellant that makes paper-geo's thruster 1.6 x stronger by the end of the burn), correcting it
late and at full price. This method estimates those errors and flies the same plan with them
taken into account.

**The filter** (a linear Kalman filter about the floor's trajectory; the step Jacobians are the
plan's own, :class:`~baselines.floor_plan.FloorPlan`). Its state, at grid time t_k:

* dx (4): the deviation from the floor's state x_k (km, rad, km/s, rad/s);
* d (2): a constant disturbance acceleration [d_r, d_theta], in units of thrust_limit (J2 over
  paper-leo's radii: -0.013 to -0.009, radial);
* eta: the thruster's magnitude error (applied / commanded - 1: a bias, or the acceleration bound
  rising as propellant is spent);
* psi: the thruster's pointing error, rad (counter-clockwise, radial towards circumferential);
* kappa: the propellant rate thrust_limit / (I_sp g0), 1/s (0 for the paper's constant
  acceleration bound): a thruster of constant force on a spacecraft losing mass delivers an
  acceleration that rises as d(1 + eta)/dt = (1 + eta)^2 kappa |c| (the rocket equation).

A command c (units of thrust_limit) is applied as (1 + eta) R(psi) c ~ c + eta c + psi J c
(J the quarter turn), so over step k, with A_k, E_k the plan's step Jacobians and u_k its thrust,

    dx_{k+1} = A_k dx_k + E_k ((1 + eta) c_k + psi J c_k + d - u_k),

linear in the filter's state for the known command (the Jacobian columns E_k c_k and E_k J c_k),
and eta_{k+1} = eta_k + (1 + eta_k)^2 kappa |c_k| dt (linearized about the estimate). d, eta and
psi are random walks, kappa a constant. The navigation solution measures x_k + v with the noise of
:data:`NAVIGATION_SIGMA`, its variance scaled by the innovations' mean normalized square (covariance
matching, :data:`NOISE_MATCHING_RATE`), never below the design value, so that a worse sensor is
believed less. A missed-thrust event (the command not applied at all) is a second hypothesis for
each step with a nonzero command, ``c_k`` replaced by 0; the filter takes it when its innovation is the
likelier by more than :data:`MISSED_THRUST_PRIOR` (a multiple-model test of two models), so a
missed window moves the deviation, which the feedback then corrects, and not the thruster's
estimated magnitude.

**The control** is the tracking feedback of the plan on the estimate: the predicted miss is
D (S_k dx + H_k d + min(eta, 0) T_k), with H_k = sum_{j >= k} C_j the arrival's sensitivity to a
constant acceleration over the steps left and T_k = sum over the saturated steps left of C_j u_j
(the part of a weak thruster's shortfall no command can make up), and the corrected thrust
v = u_k - G_k miss is commanded as R(-psi) v / (1 + eta), within the bound: the thruster then
delivers the planned acceleration, and the floor's ΔV, however strong it is.

The filter's constants are design assumptions, as a navigation and control engineer sets them
from the sensors' and the thruster's data sheets (here the ``realistic`` preset's 1-sigma values,
docs/perturbations.md), not read from the environment's perturbation configuration.

Whatever chooses a command other than this controller's (a policy correcting it: ``agents``'
residual base ``tracking_kf``) must report it with :meth:`FloorKalmanController.record_commands`
after each :meth:`~FloorKalmanController.predict`, or the filter predicts with the wrong command.

Units: s, km, rad, km/s, rad/s; thrust in units of the scenario's ``thrust_limit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baselines.base import ReferenceController
from baselines.floor_plan import FloorPlan, floor_plan, throttle
from orbit_env import Scenario
from orbit_env.constants import G0

#: Navigation 1-sigma the filter assumes: position km and velocity km/s per inertial axis (GPS-grade
#: navigation in low orbit, the ``realistic`` preset's 10 m and 10 mm/s).
NAVIGATION_SIGMA = (0.010, 1.0e-5)
#: Per-step thruster noise the filter assumes: magnitude (fraction) and pointing (rad) 1-sigma
#: (the ``realistic`` preset's 0.5 % and 0.1 degree).
THRUSTER_NOISE = (0.005, math.radians(0.1))
#: Initial 1-sigma of the disturbance acceleration (units of thrust_limit), the magnitude error
#: and the pointing error (rad).
INITIAL_SIGMA = (0.02, 0.05, math.radians(1.0))
#: The lowest specific impulse the filter allows for, s (a monopropellant thruster's ~200 s): the
#: 1-sigma of the propellant rate kappa = thrust_limit / (I_sp g0) is that of this I_sp, its mean 0
#: (the paper's constant acceleration bound).
LOWEST_SPECIFIC_IMPULSE_S = 200.0
#: Random-walk intensities, per square root of a second: disturbance (units of thrust_limit),
#: magnitude error (fraction), pointing error (rad).
RANDOM_WALK = (1.0e-4, 3.0e-4, 1.0e-4)
#: The filter's state: [dx (4), d_r, d_theta, eta, psi, kappa].
N_STATE = 9
#: Prior odds against a step's thrust having been missed, as a difference of normalized
#: innovation squares: 2 ln(99), a missed step taken to be a 1-in-100 event.
MISSED_THRUST_PRIOR = 2.0 * math.log(99.0)
#: Rate of the covariance matching of the navigation noise (per step): the factor on the assumed
#: variance follows the mean normalized innovation square over the last ~1 / rate steps, never
#: below 1 (the design value) nor above :data:`MAX_NOISE_SCALE`.
NOISE_MATCHING_RATE = 0.02
MAX_NOISE_SCALE = 1.0e4
#: A step whose planned throttle is at least this is saturated: a command cannot grow it.
SATURATED = 1.0 - 1e-6

_QUARTER_TURN = np.array([[0.0, -1.0], [1.0, 0.0]])  # J: [u_r, u_theta] -> [-u_theta, u_r]


@dataclass
class FilterBank:
    """The estimates of n copies (batch slots), each at the grid time of its step ``step``.

    Attributes:
        mean: (n, 9) the mean of [dx (4), d_r, d_theta, eta, psi, kappa] (module docstring).
        covariance: (n, 9, 9) its covariance.
        step: (n,) the grid index the estimate is at.
        command: (n, 2) the command given at that step (units of thrust_limit).
        commanded: (n,) whether a command has been given since the episode began.
        missed_steps: (n,) the steps taken as missed thrust.
        noise_scale: (n,) the factor on the assumed navigation variance (:data:`NOISE_MATCHING_RATE`).
    """

    mean: np.ndarray
    covariance: np.ndarray
    step: np.ndarray
    command: np.ndarray
    commanded: np.ndarray
    missed_steps: np.ndarray
    noise_scale: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "FilterBank":
        return cls(np.zeros((n, N_STATE)), np.zeros((n, N_STATE, N_STATE)), np.zeros(n, dtype=np.int64), np.zeros((n, 2)),
                   np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64), np.ones(n))


def _unit_disc(thrust: np.ndarray) -> np.ndarray:
    """Thrusts (n, 2) scaled back onto the unit disc where longer (the environment's bound)."""
    magnitude = np.hypot(thrust[:, 0], thrust[:, 1])
    return thrust / np.maximum(magnitude, 1.0)[:, None]


class FloorKalmanController(ReferenceController):
    """The minimum-fuel floor tracked on a Kalman filter's estimate (module docstring).

    One filter per batch slot of :meth:`predict`, all computed at once on arrays (training flies
    hundreds of copies through it, ``agents``' residual base ``tracking_kf``); :attr:`filters`
    holds them. On the nominal flight every innovation is zero to round-off, the estimate stays
    at the plan and the flight is the floor's. After t_f (an overrun) the thrust is zero.

    Args:
        scenario: the scenario (or registered id); its floor is solved (or read from the cache).

    Raises:
        baselines.fuel_optimal.FuelOptimalError: the floor cannot be solved.
    """

    name = "floor_tracking_kf"

    def __init__(self, scenario: Scenario | str) -> None:
        super().__init__(scenario)
        self.plan: FloorPlan = floor_plan(self.scenario)
        plan = self.plan
        n = len(plan.thrust)
        # H_k = sum_{j >= k} C_j, T_k = sum_{j >= k, saturated} C_j u_j (both with an empty sum at n).
        self._constant_sensitivity = np.zeros((n + 1, 4, 2))
        self._constant_sensitivity[:n] = np.cumsum(plan.control_sensitivity[::-1], axis=0)[::-1]
        saturated = (throttle(plan.thrust) >= SATURATED)[:, None]
        shortfall = np.einsum("kij,kj->ki", plan.control_sensitivity, plan.thrust) * saturated
        self._shortfall_sensitivity = np.zeros((n + 1, 4))
        self._shortfall_sensitivity[:n] = np.cumsum(shortfall[::-1], axis=0)[::-1]
        r = float(np.mean(plan.states[:, 0]))
        position, velocity = NAVIGATION_SIGMA
        self._measurement_noise = np.diag([position**2, (position / r) ** 2, velocity**2, (velocity / r) ** 2])
        self._initial_covariance = np.zeros((N_STATE, N_STATE))
        self._initial_covariance[:4, :4] = self._measurement_noise
        self._initial_covariance[4:6, 4:6] = np.eye(2) * INITIAL_SIGMA[0] ** 2
        self._initial_covariance[6, 6] = INITIAL_SIGMA[1] ** 2
        self._initial_covariance[7, 7] = INITIAL_SIGMA[2] ** 2
        self._initial_covariance[8, 8] = (self.scenario.thrust_limit / (LOWEST_SPECIFIC_IMPULSE_S * G0)) ** 2
        self.filters: FilterBank | None = None

    # -- SB3 predictor shape (one filter per slot, on arrays) -----------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Normalized thrust action(s) for observation(s) of shape (12,) or (n, 12); as
        :meth:`ReferenceController.predict` (``episode_start`` restarts those slots' filters)."""
        single, decoded, states, starts = self._read(observation, episode_start)
        n = len(states)
        if self.filters is None or len(self.filters.step) != n:
            self.filters = FilterBank.empty(n)
            starts[:] = True
        t = np.asarray(decoded.t, dtype=np.float64)
        step = self.plan.step_of(t, self.observation_scale.time_resolution)
        deviation = states - self.plan.states[step]
        bank = self.filters
        if starts.any():
            bank.mean[starts] = 0.0
            bank.mean[starts, :4] = deviation[starts]
            bank.covariance[starts] = self._initial_covariance
            bank.step[starts] = step[starts]
            bank.commanded[starts] = False
            bank.missed_steps[starts] = 0
            bank.noise_scale[starts] = 1.0
        on = ~starts & bank.commanded & (step == bank.step + 1)
        if on.any():
            self._update(np.flatnonzero(on), deviation[on])
        # Not one step on (a skipped or repeated call): start the deviation afresh.
        jumped = ~starts & ~on & (step != bank.step)
        bank.mean[jumped, :4] = deviation[jumped]
        bank.step[~starts] = step[~starts]
        command = self._command(bank.mean, step)
        bank.command[:] = command
        bank.commanded[:] = True
        actions = np.where((t >= self.scenario.t_f)[:, None], 0.0, command).astype(np.float32)
        return (actions[0] if single else actions), state

    def reset(self) -> None:
        """Forget every slot's filter."""
        self.filters = None

    def record_commands(self, actions) -> None:
        """Tell the filters what was commanded on the last :meth:`predict`, when something else
        chose it: ``actions`` (2,) or (n, 2), normalized thrust (units of thrust_limit), one per
        slot of that call.

        Each filter predicts a step with the command it assumes was given; a policy that
        corrects this controller's thrust (``agents``' residual on ``floor_tracking_kf``) must
        report its command, or the filter reads the correction as a disturbance.
        """
        commands = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        if self.filters is None or commands.shape[0] != len(self.filters.step):
            slots = 0 if self.filters is None else len(self.filters.step)
            raise ValueError(f"record_commands needs one command per slot of the last predict ({slots}), "
                             f"got {commands.shape[0]}")
        self.filters.command[:] = _unit_disc(commands)

    # -- the filter ----------------------------------------------------------------------------
    def _predict(self, rows: np.ndarray, applied: bool) -> tuple[np.ndarray, np.ndarray]:
        """Means (m, 9) and covariances (m, 9, 9) of filters ``rows`` at their next grid time, the
        last command applied or (``applied`` False) missed."""
        plan, bank = self.plan, self.filters
        k = bank.step[rows]
        a, e = plan.step_jacobian[k], plan.step_control_jacobian[k]
        c = bank.command[rows] if applied else np.zeros((len(rows), 2))
        turned = c @ _QUARTER_TURN.T
        mean = bank.mean[rows]
        dx, d, eta, psi, kappa = mean[:, :4], mean[:, 4:6], mean[:, 6:7], mean[:, 7:8], mean[:, 8:9]
        dt = (plan.times[k + 1] - plan.times[k])[:, None]
        transition = np.broadcast_to(np.eye(N_STATE), (len(rows), N_STATE, N_STATE)).copy()
        transition[:, :4, :4] = a
        transition[:, :4, 4:6] = e
        transition[:, :4, 6] = np.einsum("mij,mj->mi", e, c)
        transition[:, :4, 7] = np.einsum("mij,mj->mi", e, turned)
        # The propellant spent over the step raises the acceleration a = F / m:
        # d(1 + eta)/dt = (1 + eta)^2 kappa |c| (the rocket equation at the delivered (1 + eta) |c|).
        burn = np.hypot(c[:, 0], c[:, 1])[:, None] * dt
        transition[:, 6, 6] = (1.0 + 2.0 * (1.0 + eta) * kappa * burn)[:, 0]
        transition[:, 6, 8] = ((1.0 + eta) ** 2 * burn)[:, 0]
        predicted = mean.copy()
        predicted[:, :4] = (np.einsum("mij,mj->mi", a, dx)
                            + np.einsum("mij,mj->mi", e, (1.0 + eta) * c + psi * turned + d - plan.thrust[k]))
        predicted[:, 6:7] = eta + (1.0 + eta) ** 2 * kappa * burn
        dt = dt[:, 0]
        magnitude, pointing = THRUSTER_NOISE
        # The thruster's per-step noise: along the command (magnitude) and across it (pointing).
        along = np.einsum("mij,mj->mi", e, magnitude * c)
        across = np.einsum("mij,mj->mi", e, pointing * turned)
        noise = np.zeros((len(rows), N_STATE, N_STATE))
        noise[:, :4, :4] = (along[:, :, None] * along[:, None, :] + across[:, :, None] * across[:, None, :]
                            + 1e-6 * self._measurement_noise)  # and a floor for the linearization
        walk_d, walk_eta, walk_psi = RANDOM_WALK
        noise[:, 4, 4] = noise[:, 5, 5] = walk_d**2 * dt
        noise[:, 6, 6] = walk_eta**2 * dt
        noise[:, 7, 7] = walk_psi**2 * dt
        covariance = transition @ bank.covariance[rows] @ transition.transpose(0, 2, 1) + noise
        return predicted, covariance

    def _update(self, rows: np.ndarray, measured_deviation: np.ndarray) -> None:
        """Predict filters ``rows`` to their next grid time under both thrust hypotheses, keep the
        likelier of each, and update on the measured deviations (m, 4)."""
        bank = self.filters
        noise_scale = bank.noise_scale[rows][:, None, None]

        def hypothesis(applied: bool):
            mean, covariance = self._predict(rows, applied)
            innovation = measured_deviation - mean[:, :4]
            innovation_covariance = covariance[:, :4, :4] + noise_scale * self._measurement_noise
            score = np.einsum("mi,mi->m", innovation, np.linalg.solve(innovation_covariance, innovation[..., None])[..., 0])
            return mean, covariance, innovation, innovation_covariance, score

        mean, covariance, innovation, innovation_covariance, score = hypothesis(True)
        missed = np.zeros(len(rows), dtype=bool)
        thrusting = bank.command[rows].any(axis=1)
        if thrusting.any():
            other = hypothesis(False)
            missed = thrusting & (other[4] + MISSED_THRUST_PRIOR < score)
            mean, covariance, innovation, innovation_covariance, score = (
                np.where(missed.reshape((-1,) + (1,) * (x.ndim - 1)), y, x)
                for x, y in zip((mean, covariance, innovation, innovation_covariance, score), other))
        # Covariance matching: the normalized innovation square averages 4 (its dimension) when
        # the assumed navigation noise is the true one; a noisier navigation solution (a harsher
        # sensor than the design assumed) scales the variance up until it does again.
        bank.noise_scale[rows] = np.clip(bank.noise_scale[rows] * (1.0 + NOISE_MATCHING_RATE * (score / 4.0 - 1.0)),
                                         1.0, MAX_NOISE_SCALE)
        gain = np.linalg.solve(innovation_covariance, covariance[:, :4, :]).transpose(0, 2, 1)  # P H^T S^-1, (m, 9, 4)
        bank.mean[rows] = mean + np.einsum("mij,mj->mi", gain, innovation)
        updated = covariance - gain @ covariance[:, :4, :]
        bank.covariance[rows] = 0.5 * (updated + updated.transpose(0, 2, 1))
        bank.missed_steps[rows] += missed

    # -- the control ---------------------------------------------------------------------------
    def _command(self, mean: np.ndarray, step: np.ndarray) -> np.ndarray:
        """The tracked, compensated command (n, 2), units of thrust_limit, magnitude <= 1, of
        each slot's step ``step`` for its estimate ``mean`` (n, 9)."""
        plan = self.plan
        dx, d, eta, psi = mean[:, :4], mean[:, 4:6], mean[:, 6], mean[:, 7]
        predicted = (np.einsum("nij,nj->ni", plan.sensitivity[step], dx)
                     + np.einsum("nij,nj->ni", self._constant_sensitivity[step], d)
                     + np.minimum(eta, 0.0)[:, None] * self._shortfall_sensitivity[step])
        corrected = plan.thrust[step] - np.einsum("nij,nj->ni", plan.miss_gain[step], plan.miss_scale * predicted)
        cos, sin = np.cos(psi), np.sin(psi)  # turn by -psi
        command = np.stack([cos * corrected[:, 0] + sin * corrected[:, 1], -sin * corrected[:, 0] + cos * corrected[:, 1]],
                           axis=1)
        return _unit_disc(command / np.maximum(1.0 + eta, 0.1)[:, None])
