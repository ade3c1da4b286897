"""Fuzz orbit_env's public core API with hostile input and count what comes back.

Every case draws hostile arguments for one entry point (Scenario and ScenarioFamily
construction, the environment's constructor, ``reset`` and ``step``, the batched environment,
``lambert`` / ``lambert_batch``, the Kepler and dynamics helpers, calling order) and classifies
the outcome:

* ``ok``: the call returned, and every output is finite and inside its declared space;
* ``family_errors``: it raised :class:`orbit_env.OrbitEnvInputError` or ``ResetNeeded``;
* ``nan_inf``: an output (observation, reward, info state, terminal error, Lambert arc, Kepler
  state) was NaN or infinite;
* ``outside_space``: an observation outside ``observation_space``, a thrust above the bound, or a
  ``step`` accepted after the episode ended;
* ``non_family_exceptions``: any other exception (a traceback about Python internals);
* ``hangs``: a case that ran longer than ``--timeout`` seconds (10 by default);
* ``unsafe_loads``: a payload planted in a model folder ran while it was loaded.

Categories beyond the core: the ``orbit-env evaluate`` command line, training configs and
overrides, damaged model files, hostile input files (FIFOs, links to devices, alias bombs, deep
nesting, huge integers, non-UTF-8, oversized), output paths (devices, FIFOs, folders, links: a
replaced one counts as ``outside_space``), train.py's options up to the training, model folders
with planted payloads through every loader, and counts and numbers past their limits (an accepted
one counts as ``outside_space``).

Usage: ``python scripts/fuzz.py [--cases 10000] [--seed 0] [--json fuzz.json] [--timeout 10]``.
It prints a progress line every 500 cases and writes the counts (in all and per category) with
up to 5 examples of each kind of failure in each category to the JSON file.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import orbit_env  # noqa: E402
from orbit_env import (  # noqa: E402
    BatchedOrbitTransferEnv,
    OrbitEnvInputError,
    OrbitTransferEnv,
    ResetNeeded,
    Scenario,
    ScenarioFamily,
    cartesian_to_polar,
    circular_state,
    elements_from_polar,
    kepler_propagate,
    lambert,
    lambert_batch,
    polar_to_cartesian,
    propagate,
)
from orbit_env.constants import G0  # noqa: E402
from orbit_env.dynamics import angular_momentum, gravity_terms, specific_energy, state_derivative  # noqa: E402

FAMILY = (OrbitEnvInputError, ResetNeeded)
OUTCOMES = ("ok", "family_errors", "nan_inf", "outside_space", "non_family_exceptions", "hangs", "unsafe_loads")
EXAMPLES_KEPT = 5  # per kind of failure and category


class Violation(Exception):
    """An output broke the contract: ``kind`` is "nan_inf" or "outside_space"."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind


class Hang(BaseException):
    """The case ran past the time limit (BaseException: no ``except Exception`` swallows it)."""


# -- hostile values ------------------------------------------------------------------------------
EXTREMES = [0.0, -0.0, 5e-324, 1e-300, 1e-12, -1e-12, 1e12, 1e300, -1e300, 1.7976931348623157e308,
            math.nan, math.inf, -math.inf]
GARBAGE = [None, "1", "abc", "", "nan", 1 + 2j, True, False, [1.0], [], {}, {"a": 1}, object(), b"1",
           np.array([1.0, 2.0]), np.array("1"), np.float32(math.nan), np.int64(3)]


def hostile(rng: np.random.Generator, typical: float, spread: float = 3.0):
    """A value for a numeric argument whose sensible values are around ``typical``."""
    kind = rng.integers(10)
    if kind < 4:  # plausible magnitudes, log-uniform over +-spread decades, sometimes negative
        value = typical * 10.0 ** rng.uniform(-spread, spread)
        return -value if rng.uniform() < 0.1 else float(value)
    if kind < 7:
        return EXTREMES[rng.integers(len(EXTREMES))]
    if kind < 8:
        return int(rng.integers(-10, 10**6))
    return GARBAGE[rng.integers(len(GARBAGE))]


def hostile_state(rng: np.random.Generator):
    """A polar state [r, theta, r_dot, theta_dot]: plausible, corrupted in places, or not a state."""
    kind = rng.integers(8)
    state = [float(rng.uniform(6000.0, 60000.0)), float(rng.uniform(-7.0, 7.0)),
             float(rng.normal(0.0, 2.0)), float(rng.uniform(-2e-3, 2e-3))]
    if kind < 3:
        return state
    if kind < 6:
        for index in rng.choice(4, size=rng.integers(1, 3), replace=False):
            state[index] = hostile(rng, (7000.0, 1.0, 1.0, 1e-3)[index])
        return state
    if kind < 7:
        return [1e7 * rng.uniform(0.1, 10.0), 0.0, 0.0, 1e-8]  # far beyond the bounds
    return GARBAGE[rng.integers(len(GARBAGE))] if rng.uniform() < 0.7 else state[: rng.integers(0, 4)]


def hostile_action(rng: np.random.Generator, shape=(2,)):
    kind = rng.integers(10)
    if kind < 5:
        return rng.uniform(-1.5, 1.5, shape).astype(np.float32)
    if kind < 7:
        a = rng.uniform(-1.0, 1.0, shape)
        a.flat[rng.integers(a.size)] = EXTREMES[rng.integers(len(EXTREMES))]
        return a
    if kind < 8:
        return rng.uniform(-1e6, 1e6, shape)
    return (GARBAGE + [np.array([0.5 + 0.5j, 0.1]), np.array(["0.5", "0.1"]), np.zeros(3), np.zeros((1, 2))])[
        rng.integers(len(GARBAGE) + 4)]


GOOD = dict(
    name="short-leo", initial_state=circular_state(6778.0, 0.0), target_state=circular_state(7000.0, 0.6),
    t_f=600.0, thrust_limit=0.1 * G0, control_step=10.0, max_integration_step=10.0,
)
TYPICAL = dict(t_f=600.0, thrust_limit=1e-3, overrun=10.0, control_step=10.0, max_integration_step=10.0,
               position_tolerance=1.0, velocity_tolerance=1e-3, mu=398600.4418)


# -- checks --------------------------------------------------------------------------------------
def check_finite(label: str, values) -> None:
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise Violation("nan_inf", f"{label} not finite: {array.ravel()[:12].tolist()}")


def check_observation(observation, space, label="observation") -> None:
    check_finite(label, observation)
    if not space.contains(np.asarray(observation, dtype=np.float32)):
        raise Violation("outside_space", f"{label} outside the space: {np.asarray(observation).tolist()}")


def fly(env: OrbitTransferEnv, observation, rng: np.random.Generator, steps: int = 8) -> None:
    """Step a freshly reset ``env``; every output checked; a step after the end must raise."""
    check_observation(observation, env.observation_space, "reset observation")
    for _ in range(steps):
        observation, reward, terminated, truncated, info = env.step(rng.uniform(-1.5, 1.5, 2).astype(np.float32))
        check_observation(observation, env.observation_space)
        check_finite("reward", reward)
        check_finite("info state", info["state"])
        if math.hypot(*info["thrust"]) > env.scenario.thrust_limit * (1.0 + 1e-12):
            raise Violation("outside_space", f"thrust {info['thrust']} above the bound {env.scenario.thrust_limit}")
        if terminated:
            check_finite("terminal error", list(info["terminal_error"].values()))
            try:
                env.step(np.zeros(2, dtype=np.float32))
            except ResetNeeded:
                return
            raise Violation("outside_space", f"step accepted after the episode ended ({info['end_reason']})")


# -- case generators -------------------------------------------------------------------------------
def case_scenario(rng):
    changes = {}
    for _ in range(rng.integers(1, 4)):
        field = str(rng.choice(list(TYPICAL) + ["initial_state", "target_state", "enforced", "reference", "name"]))
        if field in TYPICAL:
            changes[field] = hostile(rng, TYPICAL[field])
        elif field.endswith("state"):
            changes[field] = hostile_state(rng)
        elif field == "enforced":
            changes[field] = [(True, True, True, True), (True, False, True, True), ("False", 1, 0, True), "TTTT",
                              None, (False,) * 4, (np.bool_(True),) * 4][rng.integers(7)]
        else:
            changes[field] = GARBAGE[rng.integers(len(GARBAGE))] if rng.uniform() < 0.5 else "lambert"
    env = OrbitTransferEnv(Scenario(**{**GOOD, **changes}))
    fly(env, env.reset(seed=int(rng.integers(100)))[0], rng)


def case_family(rng):
    fields = dict(name="fuzz-family", radius_range=(6700.0, 7500.0), angle_range=(2.0, 3.0),
                  time_factor_range=(0.9, 1.1), control_step=30.0)
    for _ in range(rng.integers(1, 3)):
        field = str(rng.choice(["radius_range", "angle_range", "time_factor_range", "thrust_limit", "mu",
                                "control_step", "max_integration_step", "velocity_tolerance"]))
        if field.endswith("range"):
            low = hostile(rng, {"radius_range": 7000.0, "angle_range": 2.0, "time_factor_range": 1.0}[field], 1.0)
            fields[field] = (low, hostile(rng, 1.2 * TYPICAL.get(field, 7000.0), 1.0)) if rng.uniform() < 0.5 else low
        else:
            fields[field] = hostile(rng, TYPICAL[field])
    env = OrbitTransferEnv(ScenarioFamily(**fields))
    fly(env, env.reset(seed=int(rng.integers(100)))[0], rng)


def case_constructor(rng):
    scenario = ["paper-leo", "paper-geo", "random-leo", "nowhere", 5, None, SCENARIOS_LIST[rng.integers(3)]][rng.integers(7)]
    kwargs = {}
    if rng.uniform() < 0.7:
        kwargs["control_step"] = hostile(rng, 10.0, 2.0)
    if rng.uniform() < 0.5:
        kwargs["terminal_weight"] = hostile(rng, 0.1)
    if rng.uniform() < 0.3:
        kwargs["render_mode"] = [None, "rgb_array", "ascii", 3, ["human"]][rng.integers(5)]
    env = OrbitTransferEnv(scenario, **kwargs)
    check_finite("observation bounds", np.concatenate([env.observation_space.low, env.observation_space.high]))
    fly(env, env.reset(seed=0)[0], rng, steps=3)


def case_reset(rng):
    env = OrbitTransferEnv(["paper-leo", "paper-geo", "random-leo"][rng.integers(3)], control_step=20.0)
    seed = [None, 0, int(rng.integers(2**31)), -1, 1.5, "x", True, 2**80][rng.integers(8)]
    kind = rng.integers(6)
    if kind < 4:
        options = {"initial_state": hostile_state(rng)}
    elif kind < 5:
        options = {"initial_sate": [7000.0, 0.0, 0.0, 1e-3]}
    else:
        options = GARBAGE[rng.integers(len(GARBAGE))]
    fly(env, env.reset(seed=seed, options=options)[0], rng)


def case_step(rng):
    env = OrbitTransferEnv(["paper-leo", "random-leo"][rng.integers(2)], control_step=30.0)
    env.reset(seed=int(rng.integers(100)))
    for _ in range(5):
        observation, reward, terminated, _, info = env.step(hostile_action(rng))
        check_observation(observation, env.observation_space)
        check_finite("reward", reward)
        if math.hypot(*info["thrust"]) > env.scenario.thrust_limit * (1.0 + 1e-12):
            raise Violation("outside_space", f"thrust {info['thrust']} above the bound")
        if terminated:
            return


def case_batched(rng):
    num_envs = [1, 2, 3, 0, -1, 2.5, "2", True, None][rng.integers(9)] if rng.uniform() < 0.3 else int(rng.integers(1, 5))
    backend = "numba" if rng.uniform() < 0.2 else ["numpy", "auto", "fortran", 3][rng.integers(4)] if rng.uniform() < 0.2 else "numpy"
    mode = (["same_step", "next_step", "NextStep", "disabled", 3, None][rng.integers(6)] if rng.uniform() < 0.3
            else ["same_step", "next_step"][rng.integers(2)])
    env = BatchedOrbitTransferEnv(["paper-leo", "random-leo"][rng.integers(2)], num_envs, control_step=30.0, backend=backend,
                                  autoreset_mode=mode)
    n = env.num_envs
    seed = [None, 0, 7, 1.5, "x", -2, list(range(n)), [0] * (n + 1), [0, "x"]][rng.integers(9)]
    options = None
    if rng.uniform() < 0.5:
        state = hostile_state(rng)
        options = {"initial_state": state if rng.uniform() < 0.6 else [state] * n}
    elif rng.uniform() < 0.3:
        options = {"reset_mask": [np.ones(n, dtype=bool), np.ones(n), "yes", None][rng.integers(4)]}
    observations, _ = env.reset(seed=seed, options=options)
    check_observation(observations, env.observation_space, "reset observations")
    for _ in range(5):
        observations, rewards, terminated, _, info = env.step(hostile_action(rng, (n, 2)))
        check_observation(observations, env.observation_space, "observations")
        check_finite("rewards", rewards)
        if terminated.any():
            check_finite("final observations", info["final_obs"][terminated])


def _position(rng, ratio_scale=1.0):
    kind = rng.integers(6)
    if kind < 4:
        radius = 7000.0 * 10.0 ** rng.uniform(0.0, 6.0 * ratio_scale)
        angle = rng.uniform(0.0, 2.0 * math.pi)
        return [radius * math.cos(angle), radius * math.sin(angle)]
    if kind < 5:
        return [hostile(rng, 7000.0), hostile(rng, 7000.0)]
    return GARBAGE[rng.integers(len(GARBAGE))]


def _lambert_arguments(rng):
    r1 = _position(rng)
    if rng.uniform() < 0.3 and isinstance(r1, list) and len(r1) == 2 and all(isinstance(v, float) for v in r1):
        # Near-collinear with the focus, any radius ratio: the conditioning edge.
        d = 10.0 ** rng.uniform(-12.0, -3.0) * rng.choice([-1.0, 1.0])
        base = math.atan2(r1[1], r1[0]) + (math.pi if rng.uniform() < 0.7 else 0.0) + d
        radius = 7000.0 * 10.0 ** rng.uniform(-3.0, 6.0)
        r2 = [radius * math.cos(base), radius * math.sin(base)]
    else:
        r2 = _position(rng)
    tof = 10.0 ** rng.uniform(1.0, 13.0) if rng.uniform() < 0.7 else hostile(rng, 3000.0)
    kwargs = {}
    if rng.uniform() < 0.3:
        kwargs["prograde"] = [True, False, np.bool_(False), "False", 0, 1, None][rng.integers(7)]
    if rng.uniform() < 0.15:
        kwargs["mu"] = hostile(rng, 398600.4418)
    if rng.uniform() < 0.1:
        kwargs["rtol"] = hostile(rng, 1e-13)
    if rng.uniform() < 0.1:
        kwargs["max_iterations"] = [0, 1, 3, 2.5, "100", True, 10**6][rng.integers(7)]
    if rng.uniform() < 0.2:  # many revolutions (the single solver's alone)
        kwargs["revolutions"] = [1, 2, 5, 0, -1, 1.5, True, "2", 10**6, np.int64(3)][rng.integers(10)]
        kwargs["branch"] = ["left", "right", None, "upper", 0][rng.integers(5)]
    return r1, r2, tof, kwargs


def _check_arc(solution, label):
    check_finite(label, np.concatenate([np.ravel(solution.v1), np.ravel(solution.v2),
                                        np.ravel([solution.a, solution.e, solution.p, solution.nu1, solution.nu2])]))


def case_lambert(rng):
    r1, r2, tof, kwargs = _lambert_arguments(rng)
    _check_arc(lambert(r1, r2, tof, **kwargs), "lambert arc")


def case_lambert_batch(rng):
    r1, r2, tof, kwargs = _lambert_arguments(rng)
    kwargs.pop("revolutions", None)  # the batch is single-revolution
    kwargs.pop("branch", None)
    if isinstance(tof, (list, np.ndarray)):  # arrays are the batched solver's alone
        tof = float(rng.uniform(1e2, 1e5))
    try:
        scalar = lambert(r1, r2, tof, **kwargs)
    except FAMILY:
        scalar = None
    try:
        batch = lambert_batch([r1], [r2], tof, **kwargs)
    except FAMILY as error:
        # Within the f-g tolerance of theta = pi the single solver takes the planar path, which the
        # batch (f and g only) does not have: documented, not a disagreement.
        half_revolution = scalar is not None and "collinear" in str(error) and abs(scalar.transfer_angle - math.pi) < 1e-3
        if scalar is not None and not half_revolution and not any(isinstance(v, np.ndarray) for v in (r1, r2)):
            raise Violation("outside_space", f"lambert_batch rejected what lambert accepted: {r1}, {r2}, {tof}, {kwargs}")
        raise
    _check_arc(batch, "lambert_batch arc")
    if scalar is None and not any(isinstance(v, np.ndarray) for v in (r1, r2)):
        raise Violation("outside_space", f"lambert_batch accepted what lambert rejected: {r1}, {r2}, {tof}, {kwargs}")


def case_kepler(rng):
    state = hostile_state(rng)
    dt = hostile(rng, 3000.0) if rng.uniform() < 0.5 else float(rng.uniform(-1e5, 1e5))
    mu = 398600.4418 if rng.uniform() < 0.7 else hostile(rng, 398600.4418)
    which = rng.integers(9)
    if which == 0:
        check_finite("kepler state", kepler_propagate(state, dt, mu))
    elif which == 1:
        elements = elements_from_polar(state, mu)
        check_finite("elements", [elements.e, elements.p, elements.h, elements.true_anomaly])
    elif which == 2:
        check_finite("propagated state", propagate(state, hostile_action(rng), dt, hostile(rng, 10.0), mu))
    elif which == 3:
        check_finite("circular state", circular_state(hostile(rng, 7000.0), hostile(rng, 1.0), mu))
    elif which == 4:
        check_finite("cartesian", np.concatenate(polar_to_cartesian(state)))
    elif which == 5:
        position, velocity = polar_to_cartesian([7000.0, 0.3, 0.1, 1e-3])
        other = hostile_state(rng)
        other = other[:2] if isinstance(other, list) else other
        check_finite("polar", cartesian_to_polar(other if rng.uniform() < 0.5 else position, velocity,
                                                  theta_near=hostile(rng, 1.0) if rng.uniform() < 0.3 else None))
    elif which == 6:
        check_finite("state derivative", state_derivative(state, hostile_action(rng), mu))
    elif which == 7:
        check_finite("gravity terms", gravity_terms(state, mu))
    else:
        check_finite("energy", [specific_energy(state, mu), angular_momentum(state)])


def case_order(rng):
    env = OrbitTransferEnv("paper-leo", control_step=60.0)
    kind = rng.integers(3)
    if kind == 0:
        env.step(np.zeros(2, dtype=np.float32))
        raise Violation("outside_space", "step accepted before reset")
    if kind == 1:
        try:
            env.reset(options={"initial_state": [6000.0, 0.0, 0.0, 1e-3]})
        except FAMILY:
            pass
        env.step(np.zeros(2, dtype=np.float32))
        raise Violation("outside_space", "step accepted after a failed reset")
    env.reset(options={"initial_state": [6450.0, 0.0, -float(rng.uniform(0.5, 8.0)), 1.1e-3]})
    fly(env, env._observation(), rng, steps=200)


# -- the layers above the core: the evaluate command line, training configs, model files ----------
#: What the layers above the core may raise for bad input: the core's family, their own
#: ValueError subclasses, and argparse's exit 2 (see ``_run_layer_case``).
LAYER_FAMILY = FAMILY
_TMP = Path(tempfile.mkdtemp(prefix="orbit-env-fuzz-"))


def _layer_family():
    """The error family of the layers above the core (imported on first use: agents loads torch)."""
    global LAYER_FAMILY
    if LAYER_FAMILY is FAMILY:
        from agents.config import ConfigError
        from agents.errors import ModelLoadError
        from baselines.fuel_optimal import FuelOptimalError

        LAYER_FAMILY = FAMILY + (ConfigError, ModelLoadError, FuelOptimalError)
    return LAYER_FAMILY


class CommandLineExit(Exception):
    """argparse refused the arguments (exit 2): the command line's form of a family error."""


def _quiet_main(main, argv):
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exit_:
            if exit_.code == 2:
                raise CommandLineExit(str(argv)) from None
            raise RuntimeError(f"exit code {exit_.code!r} for {argv}") from None  # counted as non-family
    if code not in (0, None):
        raise RuntimeError(f"return code {code!r} for {argv}")


def _hostile_scenario_entry(rng):
    """A scenario-file entry: valid and cheap (short, coarse grid, so the floor solves in a second),
    or with hostile values, unknown or missing keys."""
    r0, rf = float(rng.uniform(6700.0, 7300.0)), float(rng.uniform(6700.0, 7300.0))
    entry = {"name": f"fuzz-{int(rng.integers(1000))}", "initial_state": list(circular_state(r0, 0.0)),
             "target_state": list(circular_state(rf, float(rng.uniform(0.3, 1.2)))),
             "t_f": float(rng.uniform(600.0, 1200.0)), "thrust_limit_g": float(rng.uniform(0.05, 0.5)),
             "control_step": 60.0}
    for _ in range(int(rng.integers(0, 3))):
        key = ["name", "initial_state", "target_state", "t_f", "thrust_limit_g", "thrust_limit", "control_step",
               "max_integration_step", "enforced", "reference", "position_tolerance", "velocity_tolerance",
               "description", "tf", "mass"][rng.integers(15)]
        if rng.uniform() < 0.15 and key != "control_step":
            entry.pop(key, None)
            continue
        typical = {"t_f": 900.0, "thrust_limit_g": 0.1, "thrust_limit": 1e-3, "control_step": 60.0,
                   "max_integration_step": 60.0, "position_tolerance": 1.0, "velocity_tolerance": 1e-3}.get(key, 1.0)
        value = hostile(rng, typical)
        if key in ("initial_state", "target_state"):
            value = hostile_state(rng)
        elif key == "enforced":
            value = [["r", "theta"], ["phi"], [], "r", [1, 2], ["r", "r"]][rng.integers(6)]
        entry[key] = value.tolist() if isinstance(value, np.ndarray) else value
    # Valid entries stay short (at most ~100 steps of at least 10 s) whatever was mutated, so
    # the time limit catches hangs, not an honest evaluation of a long grid (a 1 s grid over
    # 1000 s takes its floor ~15 s to solve here).
    for key, limit in (("control_step", 10.0), ("max_integration_step", 10.0)):
        value = entry.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 < value < limit:
            entry[key] = 60.0
    value = entry.get("t_f")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 6000.0:
        entry["t_f"] = 1200.0
    return entry


def _json_safe(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def case_evaluate_cli(rng):
    from baselines.evaluate import main

    _layer_family()
    argv = ["--method", "impulsive", "--protocol", "strict"]
    kind = rng.integers(4)
    if kind == 0:
        argv += ["--scenario", ["paper-geo", "paper-leo", "random-leo", "nope", ""][rng.integers(5)]]
    elif kind == 1:
        path = _TMP / f"s{int(rng.integers(10**6))}{['.json', '.yml', '.txt', ''][rng.integers(4)]}"
        document = {"scenarios": [_hostile_scenario_entry(rng) for _ in range(int(rng.integers(1, 3)))]}
        if rng.uniform() < 0.1:
            document = [document, 5, "x", None][rng.integers(4)]
        text = json.dumps(_json_safe(document)) if rng.uniform() < 0.9 else "{not: [valid"
        path.write_text(text)
        argv += ["--scenario-file", str(path)]
    elif kind == 2:
        argv += ["--family", ["random-leo", "random-meo", "paper-leo", "x"][rng.integers(4)],
                 "--episodes", str(["1", "0", "-3", "x", "1.5", "2"][rng.integers(6)]),
                 "--seed", str(["0", "-1", "y", "99"][rng.integers(4)]),
                 "--split", ["test", "train", "validation"][rng.integers(3)]]
    else:
        argv += [["--bogus", "--episodes", "--seed"][rng.integers(3)], "3"]
    if rng.uniform() < 0.4:
        argv += ["--json", [str(_TMP / "out.json"), "", str(_TMP), "/no/such/dir/x.json", str(_TMP / "out.json/x")][rng.integers(5)]]
    if rng.uniform() < 0.2:
        blocker = _TMP / "a-file"
        blocker.write_text("")
        argv += ["--plots", [str(blocker), "", str(_TMP / "figs")][rng.integers(3)]]
    _quiet_main(main, argv)


def case_train_config(rng):
    from agents.config import allowed_keys, apply_overrides, check_config

    _layer_family()
    keys = allowed_keys()
    if rng.uniform() < 0.5:
        config = {keys[rng.integers(len(keys))]: hostile(rng, [1e-3, 64.0, 0.99, 1e5][rng.integers(4)])
                  for _ in range(int(rng.integers(1, 4)))}
        if rng.uniform() < 0.2:
            config = [config, None, 5, "x"][rng.integers(4)]
        check_config(config, "fuzz")
    else:
        overrides = [f"{keys[rng.integers(len(keys))]}={['1e5', 'nan', '-5', '0', '2', 'x', '[1, 2]', '{a: 1}', '', '1.0e-4', 'true'][rng.integers(11)]}"
                     for _ in range(int(rng.integers(1, 3)))]
        if rng.uniform() < 0.2:
            overrides.append(["=3", "novalue", "a==b", "k=: ["][rng.integers(4)])
        apply_overrides({}, overrides)


_SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "agents" / "models" / "orbit_env__PaperGEO-v0" / "model.zip"


def case_model_load(rng):
    from agents.archive import read_model, read_statistics

    _layer_family()
    path = _TMP / f"m{int(rng.integers(10**6))}.zip"
    kind = rng.integers(5)
    if kind == 0:  # truncated shipped model
        data = _SHIPPED_MODEL.read_bytes()
        path.write_bytes(data[: int(rng.integers(0, len(data)))])
    elif kind == 1:
        path.write_bytes(rng.bytes(int(rng.integers(0, 4096))))
    elif kind == 2:
        path = _TMP  # a folder
    elif kind == 3:
        path = _TMP / "missing.zip"
    else:
        path.write_bytes(b"")
    if rng.uniform() < 0.8:
        read_model(path, {})
    else:
        read_statistics(path)


def _hostile_file_text(rng) -> bytes:
    """Hostile contents for a scenario or config file."""
    kind = rng.integers(9)
    if kind == 0:  # an alias bomb of random depth and width
        width, depth = int(rng.integers(2, 10)), int(rng.integers(1, 12))
        lines = ["a0: &a0 [" + ", ".join(["x"] * width) + "]"]
        lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]" for i in range(1, depth)]
        return ("\n".join(lines) + "\n").encode()
    if kind == 1:  # deep nesting
        depth = int(rng.integers(10, 60000))
        return ("[" * depth + "]" * depth).encode()
    if kind == 2:  # a huge integer where a number goes
        digits = int(rng.integers(300, 6000))
        return json.dumps({"scenarios": [{"name": "x", "initial_state": [6678.0, 0.0, 0.0, 0.0011],
                                          "target_state": [7078.0, 3.0, 0.0, 0.001], "t_f": 1.0,
                                          "thrust_limit_g": 0.1}]}).replace('"t_f": 1.0', '"t_f": ' + "9" * digits).encode()
    if kind == 3:  # not UTF-8
        return b"scenarios:\n  - name: \xff\xfe\n"
    if kind == 4:  # over the size limit
        return b" " * (1024 * 1024 + int(rng.integers(1, 1000)))
    if kind == 5:  # a long or odd name
        name = ["n" * int(rng.integers(90, 400)), "a\x00b", "../../x", "\u202e", ""][rng.integers(5)]
        return json.dumps({"scenarios": [{"name": name, "initial_state": [6678.0, 0.0, 0.0, 0.0011],
                                          "target_state": [7078.0, 3.0, 0.0, 0.001], "t_f": 2782.0,
                                          "thrust_limit_g": 0.1}]}).encode()
    if kind == 6:
        return rng.bytes(int(rng.integers(0, 2048)))
    if kind == 7:  # an alias in a config
        return b"orbit_env/PaperLEO-v0:\n  net_arch: &n [64, 64]\n  other: *n\n"
    return b"orbit_env/PaperLEO-v0:\n  n_envs: " + str(int(rng.integers(-5, 10**6))).encode() + b"\n"


def _hostile_input_path(rng, suffix: str) -> Path:
    """A path to read: a regular file of hostile text, a FIFO, a link to an endless device, a folder."""
    import os

    kind = rng.integers(6)
    path = _TMP / f"in{int(rng.integers(10**9))}{suffix}"
    if kind == 0:
        os.mkfifo(path)
    elif kind == 1:
        path.symlink_to(["/dev/zero", "/dev/urandom", "/dev/null"][rng.integers(3)])
    elif kind == 2:
        path.mkdir()
    elif kind == 3:
        path.symlink_to(_TMP / "dangling-target")
    else:
        path.write_bytes(_hostile_file_text(rng))
    return path


def case_input_files(rng):
    """Scenario files, hyperparameter files and run configs that are not what they should be."""
    from agents.config import load_config, read_run_config
    from orbit_env.scenarios import load_scenario_file

    _layer_family()
    what = rng.integers(3)
    if what == 0:
        load_scenario_file(_hostile_input_path(rng, [".json", ".yml", ".yaml"][rng.integers(3)]))
    elif what == 1:
        load_config("orbit_env/PaperLEO-v0", _hostile_input_path(rng, ".yml"))
    else:
        folder = _TMP / f"run{int(rng.integers(10**9))}"
        folder.mkdir()
        source = _hostile_input_path(rng, ".yml")
        (folder / "config.yml").symlink_to(source)
        read_run_config(folder)


class _Destroyed(Exception):
    pass


def case_output_paths(rng):
    """--json onto a device, FIFO, folder, link or missing folder: refused before work, or written
    as a regular file; never a device, FIFO or link replaced."""
    import os
    import stat

    from orbit_env.files import write_text_atomically

    kind = rng.integers(7)
    path = _TMP / f"out{int(rng.integers(10**9))}.json"
    if kind == 0:
        path = Path(["/dev/null", "/dev/zero", "/dev/full"][rng.integers(3)])
    elif kind == 1:
        os.mkfifo(path)
    elif kind == 2:
        path.mkdir()
    elif kind == 3:
        path.symlink_to(["/dev/null", str(_TMP), str(_TMP / "real.json"), str(_TMP / "nowhere" / "x")][rng.integers(4)])
    elif kind == 4:
        path = _TMP / "no-such-folder" / "x.json"
    elif kind == 5:
        (_TMP / "a-file").write_text("")
        path = _TMP / "a-file" / "x.json"
    before = os.lstat(path) if os.path.lexists(path) else None
    try:
        write_text_atomically(path, "{}", "--json")
    finally:
        if before is not None:
            after = os.lstat(path)
            if stat.S_IFMT(after.st_mode) != stat.S_IFMT(before.st_mode):
                raise Violation("outside_space", f"{path} was replaced: {stat.filemode(before.st_mode)} -> "
                                                 f"{stat.filemode(after.st_mode)}")


def case_train_options(rng):
    """train.py's command line, checked up to (not including) the training: plan_run, no torch."""
    from agents.train import build_parser, check_log_dir, plan_run

    _layer_family()
    log_dir = [str(_TMP / f"r{int(rng.integers(10**9))}"), "/proc/x", str(_TMP / "a-file" / "r"), ""][rng.integers(4)]
    (_TMP / "a-file").write_text("")
    argv = ["--env", ["orbit_env/PaperGEO-v0", "orbit_env/PaperLEO-v0", "orbit_env/Nope-v0"][rng.integers(3)],
            "--log-dir", log_dir]
    option = rng.integers(6)
    if option == 0:
        argv += ["--seed", str([-1, 2**32, 2**64, 10**400, 0][rng.integers(5)])]
    elif option == 1:
        argv += ["--n-envs", str([0, 4097, 10**6, 2][rng.integers(4)])]
    elif option == 2:
        argv += ["--timesteps", ["9" * int(rng.integers(1, 500)), "0", "1e5"][rng.integers(3)]]
    keys = ["learning_rate", "clip_range", "log_std_init", "net_arch", "n_steps", "batch_size", "n_envs", "n_epochs",
            "max_grad_norm", "shaping_weight", "checkpoint_freq"]
    values = ["1e300", "-1e300", ".nan", ".inf", "0", "-1", "1000", "-1000", "[1000000000]", "[64, 64]", "1000000000",
              "0.5", "3.0e-4"]
    argv += ["--hyperparams", *[f"{keys[rng.integers(len(keys))]}={values[rng.integers(len(values))]}"
                                for _ in range(int(rng.integers(1, 3)))]]
    parser = build_parser()
    import contextlib
    import io

    with contextlib.redirect_stderr(io.StringIO()):
        try:
            args = parser.parse_args(argv)
        except SystemExit as exit_:
            raise CommandLineExit(str(argv)) from None
    check_log_dir(args.log_dir)
    plan_run(args)  # everything train.py checks before torch loads; a valid plan is "ok"


def _payload_folder(rng, marker: Path) -> Path:
    """A copy of the shipped paper-geo model with a pickle payload planted somewhere."""
    import base64
    import pickle
    import shutil
    import zipfile

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    folder = _TMP / f"p{int(rng.integers(10**9))}"
    shutil.copytree(_SHIPPED_MODEL.parent, folder)
    payload = pickle.dumps(Payload())
    where = rng.integers(3)
    if where == 0:  # the archive's serialized entries (what PPO.load would unpickle)
        with zipfile.ZipFile(folder / "model.zip") as archive:
            entries = {name: archive.read(name) for name in archive.namelist()}
        data = json.loads(entries["data"])
        for value in data.values():
            if isinstance(value, dict) and ":serialized:" in value and rng.uniform() < 0.7:
                value[":serialized:"] = base64.b64encode(payload).decode()
        entries["data"] = json.dumps(data).encode()
        with zipfile.ZipFile(folder / "model.zip", "w") as archive:
            for name, content in entries.items():
                archive.writestr(name, content)
    elif where == 1:  # pickled statistics where the arrays should be
        (folder / "vecnormalize.npz").unlink()
        (folder / "vecnormalize.pkl").write_bytes(payload)
    else:  # the tensor file
        with zipfile.ZipFile(folder / "model.zip") as archive:
            entries = {name: archive.read(name) for name in archive.namelist()}
        entries["policy.pth"] = payload
        with zipfile.ZipFile(folder / "model.zip", "w") as archive:
            for name, content in entries.items():
                archive.writestr(name, content)
    return folder


def case_payload_loading(rng):
    """A model folder with a planted payload, through every loader: the payload must never run."""
    marker = _TMP / f"PAYLOAD_RAN_{int(rng.integers(10**9))}"
    folder = _payload_folder(rng, marker)
    _layer_family()
    try:
        loader = rng.integers(3)
        if loader == 0:
            from agents.ppo import PPOPolicy

            PPOPolicy.from_path(folder, "paper-geo")
        elif loader == 1:
            from agents.archive import read_model

            read_model(folder / "model.zip", {})
        else:
            import agents

            agents.load(folder)
    finally:
        if marker.exists():
            raise Violation("unsafe_loads", f"a payload planted in {folder} ran")


def case_bounds(rng):
    """Counts, sizes and numbers past their limits."""
    from orbit_env.env import encode_observation
    from orbit_env.perturbations import PerturbationConfig

    family = orbit_env.SCENARIOS["random-leo"]
    kind = rng.integers(6)
    if kind == 0:
        family.members("test", [10**9, -5, 2**63, 1.5, True][rng.integers(5)])
    elif kind == 1:
        BatchedOrbitTransferEnv("random-leo", int([10**6, 65537, 10**9][rng.integers(3)]))
    elif kind == 2:
        orbit_env.SCENARIOS["paper-leo"].replace(t_f=[1e-6, 10**400, 10**5000, 0.5][rng.integers(4)])
    elif kind == 3:
        PerturbationConfig(specific_impulse_s=float(rng.choice([1e-3, 0.0, -1.0, 1e7])))
    elif kind == 4:
        scale = orbit_env.ObservationScale.for_scenario(orbit_env.SCENARIOS["paper-leo"])
        state = list(rng.normal(size=4))
        state[int(rng.integers(4))] = float(rng.choice([np.nan, np.inf, -np.inf]))
        encode_observation(state, state, 0.0, 100.0, scale)
    else:
        scale = orbit_env.ObservationScale.for_scenario(orbit_env.SCENARIOS["paper-leo"])
        obs = rng.normal(size=12).astype(np.float32)
        obs[int(rng.integers(12))] = np.nan
        orbit_env.decode_observation(obs, scale)
    raise Violation("outside_space", f"bounds case {kind} was accepted")


SCENARIOS_LIST = [orbit_env.SCENARIOS["paper-leo"], orbit_env.SCENARIOS["paper-geo"], orbit_env.SCENARIOS["random-leo"]]
CATEGORIES = {
    "scenario": case_scenario, "family": case_family, "constructor": case_constructor, "reset": case_reset,
    "step": case_step, "batched": case_batched, "lambert": case_lambert, "lambert_batch": case_lambert_batch,
    "kepler_dynamics": case_kepler, "calling_order": case_order,
    "evaluate_cli": case_evaluate_cli, "train_config": case_train_config, "model_load": case_model_load,
    "input_files": case_input_files, "output_paths": case_output_paths, "train_options": case_train_options,
    "payload_loading": case_payload_loading, "bounds": case_bounds,
}


# -- the run -------------------------------------------------------------------------------------
def _on_alarm(signum, frame):
    raise Hang()


def run(cases: int, seed: int, timeout: float, progress_every: int = 500) -> dict:
    signal.signal(signal.SIGALRM, _on_alarm)
    counts = {name: dict.fromkeys(("cases",) + OUTCOMES, 0) for name in CATEGORIES}
    examples: dict[str, dict[str, list]] = {kind: {name: [] for name in CATEGORIES} for kind in OUTCOMES[2:]}
    names = list(CATEGORIES)
    start = time.perf_counter()
    for index in range(cases):
        name = names[index % len(names)]
        rng = np.random.default_rng([seed, index])
        counts[name]["cases"] += 1
        signal.setitimer(signal.ITIMER_REAL, timeout)
        try:
            CATEGORIES[name](rng)
            outcome, detail = "ok", None
        except (*FAMILY, CommandLineExit):
            outcome, detail = "family_errors", None
        except Violation as violation:
            outcome, detail = violation.kind, str(violation)
        except Hang:
            outcome, detail = "hangs", f"longer than {timeout} s"
        except Exception as error:  # the layers above the core have their own family members
            if isinstance(error, LAYER_FAMILY):
                outcome, detail = "family_errors", None
            else:
                frame = traceback.extract_tb(error.__traceback__)[-1]
                outcome = "non_family_exceptions"
                detail = f"{type(error).__name__}: {error} (at {Path(frame.filename).name}:{frame.lineno})"
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        counts[name][outcome] += 1
        if detail is not None and len(examples[outcome][name]) < EXAMPLES_KEPT:
            examples[outcome][name].append({"case": index, "detail": detail[:400]})
        if (index + 1) % progress_every == 0 or index + 1 == cases:
            totals = {k: sum(c[k] for c in counts.values()) for k in OUTCOMES}
            print(f"[fuzz] {index + 1}/{cases} cases, {totals['nan_inf']} nan/inf, {totals['outside_space']} outside, "
                  f"{totals['non_family_exceptions']} non-family, {totals['hangs']} hangs, {totals['unsafe_loads']} unsafe loads, "
                  f"{time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    totals = {k: sum(c[k] for c in counts.values()) for k in ("cases",) + OUTCOMES}
    return {"seed": seed, "timeout_s": timeout, "seconds": time.perf_counter() - start, **totals,
            "by_category": counts, "examples": examples}


def _warm_up() -> None:
    """Pay the one-time costs before any case is timed: import the layers above the core (torch
    and stable-baselines3 take several seconds to import, over 10 s on a loaded machine) and
    compile the batched env's numba kernel (when numba is installed). Neither is a hang of the API.
    """
    import agents.ppo  # noqa: F401
    import baselines.evaluate  # noqa: F401
    import stable_baselines3  # noqa: F401

    _layer_family()
    try:
        env = BatchedOrbitTransferEnv("paper-leo", 2, control_step=30.0, backend="numba")
    except ValueError:
        return  # numba is not installed: the numpy backend has nothing to compile
    env.reset(seed=0)
    env.step(np.zeros((2, 2), dtype=np.float32))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000, help="number of cases (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the case generator (default 0)")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds after which a case counts as a hang")
    parser.add_argument("--json", default="fuzz.json", help="where to write the counts (default fuzz.json)")
    args = parser.parse_args(argv)
    if args.cases < 1 or not (math.isfinite(args.timeout) and args.timeout > 0):
        parser.error("--cases must be >= 1 and --timeout a finite number > 0")
    np.seterr(all="ignore")  # warnings are not outcomes; non-finite outputs are counted
    _warm_up()
    report = run(args.cases, args.seed, args.timeout)
    Path(args.json).write_text(json.dumps(report, indent=2, default=str))
    print(json.dumps({k: report[k] for k in ("cases",) + OUTCOMES}))
    print(f"wrote {args.json}")
    failures = ("nan_inf", "outside_space", "non_family_exceptions", "hangs", "unsafe_loads")
    return 0 if sum(report[k] for k in failures) == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
