"""Learning aids that leave the environment's own reward definition untouched."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from orbit_env.kepler import coast
from orbit_env.scenarios import state_distance, terminal_penalty

#: What the shaping potential measures: the distance to the target orbit now (polar angle free),
#: to the scenario's reference trajectory at the current time (phase included), the terminal
#: error the spacecraft would end with if it coasted from here to t_f (the zero-effort miss), or
#: the one it would end with if it flew the rest of the floor's plan (to first order), or the
#: impulsive cost to go: the two-impulse Lambert delta-V from here to the target at t_f.
SHAPING_TARGETS = ("target", "reference", "coast", "plan", "lambert", "coast_lambert")
#: The targets whose potential includes the impulsive cost to go (``"coast_lambert"``: the
#: zero-effort miss's potential plus the Lambert one).
LAMBERT_TARGETS = ("lambert", "coast_lambert")
#: How a distance potential grows with the terminal penalty p (tolerance units): ``"linear"``,
#: -weight * terminal_weight * p (the terminal reward's units); ``"log"``, -weight * log(1 + p)
#: (the fuel reward's units), which halving the miss credits the same at 5,000 km as at 2 km.
SHAPING_SCALES = ("linear", "log")
#: The Lambert potential's cost to go is capped at this many times dv_ref (the impulsive delta-V of
#: the whole transfer): a state with no arc, or one far off, is "as bad as three transfers", which
#: keeps the potential bounded (an overshoot of the target angle asks for a near-full revolution
#: in the time left, a hyperbola of tens of km/s).
LAMBERT_COST_CAP = 3.0


def penalty_potential(penalty, weight: float, terminal_weight: float, scale: str = "linear"):
    """The distance part of a shaping potential for terminal penalties ``penalty`` (tolerance units,
    :func:`orbit_env.scenarios.terminal_penalty`; a float or an array): see :data:`SHAPING_SCALES`.
    The one formula of the per-copy wrapper, the batched NumPy path and the compiled kernel's caller."""
    if scale == "log":
        return -float(weight) * np.log1p(penalty)
    return -float(weight) * float(terminal_weight) * penalty


def lambert_potential(states, t, t_f, targets, mu: float, dv_ref, weight: float) -> np.ndarray:
    """The ``"lambert"`` shaping potential of each row: ``-weight * min(cost, cap) / dv_ref``, with
    ``cost`` the two-impulse delta-V from polar state ``states[i]`` at time ``t[i]`` to the target
    state ``targets[i]`` at ``t_f[i]`` (:func:`orbit_env.lambert.two_impulse_delta_v`, km/s) and
    ``cap = LAMBERT_COST_CAP * dv_ref``. In the fuel reward's units (dimensionless): with weight 1,
    a step that spends its delta-V as the impulsive solution would, lowering the cost to go by as
    much, earns a shaped reward of ~0; waste and wrong directions earn less. Arrays (n, 4), (n,).
    Computable from the observation alone (state, target, time to go): nothing of the floor."""
    from orbit_env.lambert import two_impulse_delta_v

    dv_ref = np.broadcast_to(np.asarray(dv_ref, dtype=np.float64), (len(states),))
    cost = two_impulse_delta_v(states, targets, np.asarray(t_f, dtype=np.float64) - np.asarray(t, dtype=np.float64),
                               mu, LAMBERT_COST_CAP * dv_ref)
    return -float(weight) * cost / dv_ref


def check_lambert_shaping(scenario) -> None:
    """A ValueError unless ``scenario`` fixes the whole target state (the Lambert arc ends at a point:
    a free polar angle, as in the apogee kick, has none)."""
    enforced = getattr(scenario, "enforced", None)
    if enforced is not None and not all(enforced):
        raise ValueError(f"shaping_towards 'lambert' needs a target state with every component enforced; "
                         f"{getattr(scenario, 'name', scenario)!r} leaves {enforced} free (use 'coast')")


class TargetDistanceShaping(gym.Wrapper):
    """Potential-based reward shaping towards the target (Ng, Harada & Russell 1999).

    Adds ``gamma * Phi(s') - Phi(s)`` to each reward, with
    ``Phi(s) = -weight * terminal_weight * (d_position / position_tolerance +
    d_velocity / velocity_tolerance)``, in the units of the environment's terminal term. What the
    distances measure (``towards``):

    * ``"target"``: the current state to the final orbit (polar angle free);
    * ``"reference"``: the current state to the reference trajectory x_d(t) (phase included);
    * ``"coast"``: the scenario's own terminal error of the state reached by coasting from here
      to t_f (the zero-effort miss of guidance theory). It does not change while the engine is
      off and at t_f it is the terminal error itself, so each step is credited with what its
      thrust did to the predicted miss, phase and radius drift included;
    * ``"plan"``: the terminal error of flying the rest of the minimum-fuel floor's plan from
      here (:meth:`baselines.floor_plan.FloorPlan.predicted_final_state`, first order): the potential
      for a policy that corrects the plan (``action_mode: floor_residual``), constant along the
      floor's own trajectory.

    Potential-based shaping does not change which policies are optimal; it gives a dense signal
    where the terminal term alone is sparse. The potential of a terminal state is 0, so an
    episode's shaping terms add up to ``-Phi(s_0)`` less the discounting (exactly, for
    ``gamma = 1``). The term goes to ``info["reward_shaping"]``.
    """

    def __init__(self, env: gym.Env, weight: float = 1.0, gamma: float = 0.99, *, towards: str = "target",
                 scale: str = "linear"):
        super().__init__(env)
        if towards not in SHAPING_TARGETS:
            raise ValueError(f"towards must be one of {SHAPING_TARGETS}, got {towards!r}")
        if scale not in SHAPING_SCALES:
            raise ValueError(f"scale must be one of {SHAPING_SCALES}, got {scale!r}")
        self.scale = scale
        if towards in LAMBERT_TARGETS:
            check_lambert_shaping(env.unwrapped.base_scenario)
        self.weight = float(weight)
        self.gamma = float(gamma)
        self.towards = towards
        self._potential = 0.0

    @property
    def potential(self) -> float:
        """Phi of the current state (0 after a terminal step), the reward's units."""
        return self._potential

    def _phi(self, state, t: float) -> float:
        base = self.env.unwrapped
        scenario = base.scenario
        lambert = 0.0
        if self.towards in LAMBERT_TARGETS:
            lambert = float(lambert_potential(np.asarray([state], dtype=float), np.array([t]), np.array([scenario.t_f]),
                                              np.asarray([scenario.target_state]), scenario.mu, base._dv_ref,
                                              self.weight)[0])
            if self.towards == "lambert":
                return lambert
        if self.towards in ("coast", "coast_lambert"):
            error = scenario.terminal_error(coast(state, scenario.t_f - t, scenario))
            position, velocity = error.position_km, error.velocity_km_s
        elif self.towards == "plan":
            from baselines.floor_plan import floor_plan

            error = scenario.terminal_error(floor_plan(scenario).predicted_final_state(state, t))
            position, velocity = error.position_km, error.velocity_km_s
        elif self.towards == "reference":
            # Distance to where the reference trajectory x_d(t) is now (phase included).
            position, velocity = state_distance(state, base.reference.state(t), scenario.enforced)
        else:
            free_angle = (scenario.enforced[0], False, *scenario.enforced[2:])
            position, velocity = state_distance(state, scenario.target_state, free_angle)
        return lambert + float(penalty_potential(terminal_penalty(position, velocity, scenario.position_tolerance,
                                                                  scenario.velocity_tolerance),
                                                 self.weight, base.terminal_weight, self.scale))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._potential = self._phi(info["state"], info["t"])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        potential = 0.0 if terminated else self._phi(info["state"], info["t"])
        shaping = self.gamma * potential - self._potential
        self._potential = potential
        info["reward_shaping"] = shaping
        return obs, reward + shaping, terminated, truncated, info


#: How the policy's two outputs map to the environment's thrust command: as it is, as a throttle
#: and a steering angle, or as a correction added to the minimum-fuel floor's planned thrust.
ACTION_MODES = ("cartesian", "throttle_steering", "floor_residual")
#: What a floor-residual action corrects: the floor's planned thrust of the step ("plan", flown
#: open-loop when the correction is zero) or that thrust after the floor-tracking feedback
#: (``"tracking"``, :meth:`baselines.floor_plan.FloorPlan.tracking_thrust` from the observed state,
#: the method ``floor_tracking`` when the correction is zero), or the floor tracked on a Kalman
#: filter's estimate (``"tracking_kf"``, :class:`baselines.floor_kalman.FloorKalmanController`, one
#: filter per copy, told the corrected command; the method ``floor_tracking_kf`` when it is zero).
RESIDUAL_BASES = ("plan", "tracking", "tracking_kf")
#: The bases whose throttle takes any value in [0, 1] (a feedback's), so a zero output must fly
#: them exactly (``snap=False`` in :func:`floor_residual_to_thrust`).
FEEDBACK_BASES = ("tracking", "tracking_kf")


def throttle_steering_to_thrust(action):
    """Environment action [u_r, u_theta] / thrust_limit for a policy action [throttle, steering].

    Both inputs in [-1, 1] (clipped): throttle ``(a0 + 1) / 2`` in [0, 1] of the thrust bound, so
    a saturated output means exactly off or exactly full (bang-bang is the fuel-optimal shape);
    steering ``pi * a1``, the thrust direction from the local horizontal (prograde) towards the
    radial outward direction. Magnitude and direction are separate outputs: in the Cartesian
    mode a radial command also throttles the circumferential thrust through the magnitude bound,
    and the agent learns to use one for the other. Shape (..., 2) in, (..., 2) out, float32.
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    throttle = 0.5 * (a[..., 0] + 1.0)
    steering = math.pi * a[..., 1]
    return np.stack([throttle * np.sin(steering), throttle * np.cos(steering)], axis=-1).astype(np.float32)


def deadzone_to_thrust(action, deadzone: float):
    """Environment action [u_r, u_theta] / thrust_limit for a Cartesian policy action with a dead zone
    on its magnitude (``action_deadzone``): ``a * max(0, |a| - deadzone) / ((1 - deadzone) |a|)``, the
    soft threshold (the L1 proximal map) of the vector. Outputs within ``deadzone`` of zero coast
    exactly and |a| >= 1 is full thrust (the environment bounds the magnitude), so the fuel-optimal
    bang-off-bang shape needs no output at exactly 0; noise around a mean inside the zone still
    leaves it, so a coast keeps its gradient (a saturated throttle of ``throttle_steering`` does not).
    Shape (..., 2) in, (..., 2) out, float32; ``deadzone`` in [0, 0.5)."""
    a = np.asarray(action, dtype=np.float64)
    norm = np.sqrt(np.sum(a * a, axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.where(norm > deadzone, (norm - deadzone) / ((1.0 - deadzone) * np.where(norm > 0, norm, 1.0)), 0.0)
    return (a * gain).astype(np.float32)


def _checked_deadzone(deadzone, name: str) -> float:
    """``deadzone`` as a float if it is a number in [0, 0.5) (of the policy's output), else a
    ValueError naming ``name``, the value and the range."""
    if (isinstance(deadzone, bool) or not isinstance(deadzone, (int, float)) or not math.isfinite(deadzone)
            or not 0.0 <= float(deadzone) < 0.5):
        raise ValueError(f"{name} must be a number in [0, 0.5) (of the policy's output), got {deadzone!r}")
    return float(deadzone)


def check_action_deadzone(deadzone) -> float:
    """``deadzone`` as a float if it is a number in [0, 0.5) (the Cartesian action's dead zone), else a ValueError."""
    return _checked_deadzone(deadzone, "action_deadzone")


class DeadzoneActions(gym.ActionWrapper):
    """The policy acts with a Cartesian command whose magnitude has a dead zone (:func:`deadzone_to_thrust`)."""

    def __init__(self, env: gym.Env, deadzone: float):
        super().__init__(env)
        self.deadzone = check_action_deadzone(deadzone)

    def action(self, action):
        return deadzone_to_thrust(action, self.deadzone)


class ThrottleSteeringActions(gym.ActionWrapper):
    """The policy acts with [throttle, steering] (see :func:`throttle_steering_to_thrust`)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def action(self, action):
        return throttle_steering_to_thrust(action)


#: The floor residual's throttle lives in logit space between these bounds: a coast of the plan
#: (throttle 0) is held at logit(EPS) and a full burn at logit(1 - EPS), and the output throttle
#: is snapped to exactly 0 or 1 within 1.5 EPS of them, so a zero correction flies the plan itself.
#: 1e-3 rather than smaller: the span below grows with logit(1 - EPS), and with it how far a
#: switching step's throttle moves per unit of output (one seed on paper-leo, 3M steps: 1e-6
#: ended 0.66 km / 0.24 m/s but its checkpoints wandered 1-7 km; 1e-3 ended 0.70 km / 0.94 m/s
#: with its last three checkpoints inside the tolerance). Exploration noise then leaks ~1e-3 of
#: the bound into coasts; a deterministic zero correction leaks nothing (the snap).
RESIDUAL_THROTTLE_EPS = 1e-3
#: Logit span of the throttle correction: an output of +-1 turns a coast full on or a burn off.
RESIDUAL_LOGIT_SPAN = 2.0 * math.log((1.0 - RESIDUAL_THROTTLE_EPS) / RESIDUAL_THROTTLE_EPS)


def check_residual_scale(scale) -> float:
    """``scale`` as a float if it is a number in (0, 1] (the floor residual's steering authority,
    a fraction of pi), else a ValueError naming it."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < float(scale) <= 1.0:
        raise ValueError(f"residual_scale must be a number in (0, 1] (a fraction of pi), got {scale!r}")
    return float(scale)


def floor_residual_to_thrust(action, planned, scale: float = 0.1, *, snap: bool = True, deadzone: float = 0.0):
    """Environment action for a policy action [a0, a1] that corrects the floor's plan.

    ``planned``: the minimum-fuel floor's thrust of the current step in units of the thrust
    bound (:meth:`baselines.floor_plan.FloorPlan.thrust_at`), as throttle q and steering angle phi
    (phi from the local horizontal towards radial outward, as in
    :func:`throttle_steering_to_thrust`). Both outputs are clipped to [-1, 1]; then

    * throttle ``sigmoid(logit(q) + RESIDUAL_LOGIT_SPAN * a0)``, with q kept in
      [EPS, 1 - EPS] and the result snapped to 0 or 1 at those ends;
    * steering ``phi + pi * scale * a1`` (rad).

    A zero output flies the floor open-loop (exactly, unless a planned throttle lies within
    1.5 EPS of 0 or 1 without being there, which the snap moves; the floors shipped have none):
    the residual (Silver et al. 2018, "Residual policy
    learning") starts at the floor's ΔV and has only the feedback to learn. Why the logit and not
    ``planned + a``: the floor burns at the bound, where zero-mean exploration noise added to
    the command can only lower the magnitude (the environment bounds it at 1). Measured on
    paper-leo (10 s steps, 512 copies): Gaussian noise of 0.0077 bounds per component, as
    a trained policy's, moved the *mean* arrival by -1.95 km in radius and +4.06 km along track,
    and the policy's mean learned to compensate for it, so its noise-free (deterministic) flight
    ended 2-5 km off. In logit space a saturated burn stays saturated under noise, and steering
    noise costs only its square. Shape (..., 2) in, (..., 2) out, float32.

    With ``snap=False`` (the floor-tracking base, whose throttle takes any value in [0, 1]) the
    logit's change is added to the unclipped throttle instead, clipped to [0, 1], so that a zero
    output is the base exactly (the snap would zero a coast's small feedback thrust, or turn a
    burn cut by 1e-4 back to full); a saturated burn's noise then lowers its mean throttle by
    ~0.4 sigma * 13.8 EPS (1e-4 at sigma e^-4).

    ``deadzone`` (delta, in [0, 0.5)): each output is soft-thresholded first,
    ``sign(a) max(|a| - delta, 0) / (1 - delta)``, so every output within delta of zero flies the
    base exactly and +-1 still spans the full range. Why: the base is already fuel-optimal on the
    nominal scenario, and a correction's cost is first order in a coast (the throttle is the ΔV);
    a policy's mean wanders by the noise of its gradient (~0.005-0.03 on paper-geo), which costs
    ~1e-4 km/s with no dead zone. The soft threshold is the proximal map of the L1 norm, the
    shape a fuel (L1) cost gives a correction.
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if deadzone:
        a = np.sign(a) * np.maximum(np.abs(a) - deadzone, 0.0) / (1.0 - deadzone)
    planned = np.asarray(planned, dtype=np.float64)
    eps = RESIDUAL_THROTTLE_EPS
    base = np.hypot(planned[..., 0], planned[..., 1])
    q = np.clip(base, eps, 1.0 - eps)
    logit = np.log(q / (1.0 - q)) + RESIDUAL_LOGIT_SPAN * a[..., 0]
    throttle = 1.0 / (1.0 + np.exp(-logit))
    if snap:
        throttle = np.where(throttle <= 1.5 * eps, 0.0, np.where(throttle >= 1.0 - 1.5 * eps, 1.0, throttle))
    else:
        throttle = np.clip(base + (throttle - q), 0.0, 1.0)
    steering = np.arctan2(planned[..., 0], planned[..., 1]) + math.pi * scale * a[..., 1]
    return np.stack([throttle * np.sin(steering), throttle * np.cos(steering)], axis=-1).astype(np.float32)


def check_residual_deadzone(deadzone) -> float:
    """``deadzone`` as a float if it is a number in [0, 0.5) (the floor residual's dead zone, in
    units of the policy's output), else a ValueError naming it."""
    return _checked_deadzone(deadzone, "residual_deadzone")


def residual_options(config) -> dict:
    """The floor residual's mapping keywords of a run's ``config``: ``scale``, ``base`` and
    ``deadzone`` (:func:`floor_residual_to_thrust`), with their defaults; the one place every
    consumer (train.py's envs, the batched aids, the zoo, :class:`agents.ppo.PPOPolicy`) reads them."""
    return {"scale": float(config.get("residual_scale", 0.1)), "base": str(config.get("residual_base", "plan")),
            "deadzone": float(config.get("residual_deadzone", 0.0))}


def check_residual_base(base) -> str:
    """``base`` if it is one of :data:`RESIDUAL_BASES`, else a ValueError naming it."""
    if base not in RESIDUAL_BASES:
        raise ValueError(f"residual_base must be one of {RESIDUAL_BASES}, got {base!r}")
    return base


def tracked_base_thrust(plan, observation, scale, target) -> np.ndarray:
    """The floor-tracking thrust (units of the bound) for raw observation(s) (12,) or (n, 12) in
    ``scale``: the state as the method ``floor_tracking`` reads it
    (:func:`baselines.base.observed_states`, ``target`` the scenario's) and the observed time;
    (2,) or (n, 2)."""
    from baselines.base import observed_states
    from orbit_env import decode_observation

    obs = np.asarray(observation, dtype=np.float64)
    batch = obs.reshape(1, -1) if obs.ndim == 1 else obs
    decoded = decode_observation(batch, scale)
    thrust = plan.tracking_thrust(observed_states(batch, decoded, target), decoded.t, scale.time_resolution)
    return thrust[0] if obs.ndim == 1 else thrust


class FloorResidualActions(gym.Wrapper):
    """The policy acts with a correction to the floor's plan (see :func:`floor_residual_to_thrust`).

    Args:
        env: an ``OrbitTransferEnv`` (or a wrapper of one, whose observations begin with the
            environment's own); the plan is the floor of the scenario it flies, solved on its
            control grid (:func:`baselines.floor_plan.floor_plan`) when first needed.
        scale: the steering correction's authority, a fraction of pi.
        base: one of :data:`RESIDUAL_BASES`: the floor's planned thrust, or that thrust with the
            floor-tracking feedback from the last observation.
        deadzone: outputs within it of zero fly the base exactly (:func:`floor_residual_to_thrust`).
    """

    def __init__(self, env: gym.Env, scale: float = 0.1, base: str = "plan", deadzone: float = 0.0):
        super().__init__(env)
        self.scale = check_residual_scale(scale)
        self.base = check_residual_base(base)
        self.deadzone = check_residual_deadzone(deadzone)
        self._observation = None
        self._kalman = None  # with base "tracking_kf": the filter of the scenario flown
        self._episode_start = True

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._observation = obs
        self._episode_start = True
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._observation = obs
        return obs, reward, terminated, truncated, info

    def action(self, action):
        """The environment's action for the policy's correction ``action``."""
        from baselines.floor_plan import floor_plan

        env = self.env.unwrapped
        plan = floor_plan(env.scenario)
        from orbit_env.env import OBS_SIZE

        if self.base == "plan":
            planned = plan.thrust_at(env._t)
        elif self.base == "tracking":
            planned = tracked_base_thrust(plan, self._observation[:OBS_SIZE], env.observation_scale,
                                          env.scenario.target_state)
        else:
            if self._kalman is None or self._kalman.scenario is not env.scenario:
                from baselines.floor_kalman import FloorKalmanController

                self._kalman = FloorKalmanController(env.scenario)
            planned, _ = self._kalman.predict(self._observation[:OBS_SIZE], episode_start=self._episode_start)
        self._episode_start = False
        thrust = floor_residual_to_thrust(action, planned, self.scale, snap=self.base not in FEEDBACK_BASES,
                                          deadzone=self.deadzone)
        if self._kalman is not None and self.base == "tracking_kf":
            self._kalman.record_commands(thrust)
        return thrust
