"""The one error family of orbit_env's public API, and the ranges of input it accepts.

Every public entry point of the core package (Scenario construction, the environment's
constructor, ``reset`` and ``step``, the batched environment, ``lambert`` / ``lambert_batch``,
the Kepler and dynamics helpers) rejects an input it cannot turn into a finite, meaningful
answer with :class:`OrbitEnvInputError`, a ``ValueError`` whose message names the argument, the
value given and what is allowed. Calling the environment out of order (``step`` before
``reset``, or after the episode ended) raises :class:`ResetNeeded`, which is both a
``RuntimeError`` and Gymnasium's ``gymnasium.error.ResetNeeded``.

The limits below are physical sanity bounds, far outside any real maneuver, chosen so that every
quantity the environment derives from its inputs (speeds, energies, observation bounds, the
terminal reward) stays finite in float64 and the observation bounds finite in float32. Units:
km, s, rad, km/s, km/s^2, km^3/s^2.
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Mapping

import numpy as np
from gymnasium.error import ResetNeeded as _GymnasiumResetNeeded

__all__ = [
    "MAX_ABS_ANGLE", "MAX_NUM_ENVS", "MAX_RADIUS", "MAX_SPEED", "MAX_STEPS_PER_EPISODE",
    "MAX_SUBSTEPS_PER_STEP", "MAX_TERMINAL_WEIGHT", "MAX_THRUST_LIMIT", "MIN_POSITION_TOLERANCE", "MIN_TRANSFER_TIME",
    "MIN_VELOCITY_TOLERANCE", "MU_RANGE", "OrbitEnvInputError", "ResetNeeded",
]


class OrbitEnvInputError(ValueError):
    """An argument given to orbit_env is outside what the call accepts.

    The message names the argument, the value and the accepted range or type. Subclasses:
    :class:`orbit_env.lambert.LambertError`.
    """


class ResetNeeded(_GymnasiumResetNeeded, RuntimeError):
    """``step`` called before ``reset`` or after the episode ended (a RuntimeError)."""


#: Largest accepted radius, km: 0.67 AU, far beyond any body a planet-centred two-body model
#: with an Earth-sized crash radius describes (the Earth's Hill sphere is ~1.5e6 km).
MAX_RADIUS = 1e8
#: Largest accepted speed |v| = hypot(r_dot, r theta_dot), km/s: 3 % of the speed of light, far
#: beyond where Newtonian two-body motion is the model.
MAX_SPEED = 1e4
#: Largest accepted |theta| (unwrapped polar angle), rad: ~16,000 revolutions; there float64
#: still resolves the angle to 1.5e-11 rad (sub-millimetre at GEO radius).
MAX_ABS_ANGLE = 1e5
#: Largest accepted thrust bound, km/s^2 (~100 g, beyond any spacecraft propulsion).
MAX_THRUST_LIMIT = 1.0
#: Accepted gravitational parameters, km^3/s^2: from a small moon's to 75 times Jupiter's.
MU_RANGE = (1e-3, 1e10)
#: Smallest accepted success tolerances, km and km/s (1 mm and 1 um/s): the terminal reward
#: divides by them.
MIN_POSITION_TOLERANCE = 1e-6
MIN_VELOCITY_TOLERANCE = 1e-9
#: Shortest accepted transfer time t_f, s: no thrust-bounded maneuver is shorter, and the
#: success criterion cannot tell a shorter one from the start.
MIN_TRANSFER_TIME = 1.0
#: Largest accepted terminal-reward weight (dimensionless).
MAX_TERMINAL_WEIGHT = 1e6
#: Most control steps in one episode: t_end / control_step. The time grid is held in memory.
MAX_STEPS_PER_EPISODE = 1_000_000
#: Most RK4 sub-steps in one control step: ceil(control_step / max_integration_step).
MAX_SUBSTEPS_PER_STEP = 10_000
#: Most copies of a batched environment: a family's reset draws a member per copy (~0.5 ms each
#: on a 2-core machine, so ~35 s at this size); PPO here uses 8-256.
MAX_NUM_ENVS = 65_536


def describe(value: object) -> str:
    """``repr`` of a value for an error message, shortened, with its type."""
    if isinstance(value, int) and value.bit_length() > 400:  # repr() of a huge int is slow or refused
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits (int)"
    try:
        text = repr(value)
    except ValueError:  # e.g. a container holding a huge int
        text = f"<{type(value).__name__} that cannot be shown>"
    if len(text) > 120:
        text = text[:117] + "..."
    return f"{text} ({type(value).__name__})"


def real_number(
    value: object,
    name: str,
    unit: str = "",
    *,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """``value`` as a finite float, or :class:`OrbitEnvInputError` naming ``name``.

    Accepts Python and NumPy real numbers (not bool, str, complex or None) and 0-d real arrays;
    ``low`` / ``high`` bound the value (inclusive unless told otherwise).
    """
    unit_text = f" {unit}" if unit else ""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise OrbitEnvInputError(f"{name} must be a real number{unit_text}; got {describe(value)}")
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError) as error:
        raise OrbitEnvInputError(f"{name} must be a real number{unit_text}; got {describe(value)}") from error
    if not math.isfinite(number):
        raise OrbitEnvInputError(f"{name} must be finite{unit_text}; got {number!r}")
    too_low = low is not None and (number < low if low_inclusive else number <= low)
    too_high = high is not None and (number > high if high_inclusive else number >= high)
    if too_low or too_high:
        raise OrbitEnvInputError(
            f"{name} must be {_range_text(low, high, low_inclusive, high_inclusive)}{unit_text}; got {number!r}"
        )
    return number


def _range_text(low, high, low_inclusive, high_inclusive) -> str:
    if low is not None and high is not None:
        return f"in {'[' if low_inclusive else '('}{low!r}, {high!r}{']' if high_inclusive else ')'}"
    if low is not None:
        return f"{'>=' if low_inclusive else '>'} {low!r}"
    return f"{'<=' if high_inclusive else '<'} {high!r}"


def integer(value: object, name: str, *, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int (Python or NumPy integer, not bool), within [low, high]."""
    if isinstance(value, (bool, np.bool_)):
        raise OrbitEnvInputError(f"{name} must be an integer; got {describe(value)}")
    try:
        number = operator.index(value)
    except TypeError:
        raise OrbitEnvInputError(f"{name} must be an integer; got {describe(value)}") from None
    if (low is not None and number < low) or (high is not None and number > high):
        raise OrbitEnvInputError(f"{name} must be {_range_text(low, high, True, True)}; got "
                                 f"{describe(number).rsplit(' (', 1)[0]}")
    return number


def boolean(value: object, name: str) -> bool:
    """``value`` as a bool: only ``True``/``False`` (or NumPy bools) are accepted, not ``"False"``."""
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype == bool:
        value = value.item()
    if not isinstance(value, (bool, np.bool_)):
        raise OrbitEnvInputError(f"{name} must be True or False; got {describe(value)}")
    return bool(value)


def seed(value: object, name: str = "seed") -> int | None:
    """A reset seed: None or a non-negative integer (what ``gymnasium.utils.seeding`` accepts)."""
    if value is None:
        return None
    return integer(value, name, low=0)


def options_mapping(options: object, known: tuple[str, ...]) -> Mapping:
    """``reset(options=...)``: None or a mapping whose keys are all in ``known``."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise OrbitEnvInputError(f"reset options must be a dict or None; got {describe(options)}")
    unknown = [key for key in options if key not in known]
    if unknown:
        raise OrbitEnvInputError(f"unknown reset options {sorted(map(repr, unknown))}; known: {list(known)}")
    return options


def real_array(value: object, name: str, unit: str = "") -> np.ndarray:
    """``value`` as a float64 array of real numbers (no strings, bools, complex or objects).

    Finiteness and shape are the caller's to check (it knows which entries to name).
    """
    unit_text = f", {unit}" if unit else ""
    if isinstance(value, (str, bytes, Mapping)):
        raise OrbitEnvInputError(f"{name} must be an array of real numbers{unit_text}; got {describe(value)}")
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as error:  # ragged nesting
        raise OrbitEnvInputError(f"{name} must be an array of real numbers{unit_text}; got {describe(value)}") from error
    if array.dtype.kind == "O":
        # Python numbers of mixed kinds (Fraction, Decimal, ...) may come as objects.
        if not all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in array.flat):
            raise OrbitEnvInputError(
                f"{name} must be an array of real numbers{unit_text}; got {describe(value)}"
            )
    elif array.dtype.kind not in "iuf":
        raise OrbitEnvInputError(
            f"{name} must be an array of real numbers{unit_text}; got {describe(value)} of dtype {array.dtype}"
        )
    try:
        return np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as error:
        raise OrbitEnvInputError(f"{name} must be an array of real numbers{unit_text}; got {describe(value)}") from error
