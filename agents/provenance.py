"""What a learned policy was trained on, and the check that refuses anything else.

A ``train.py`` run records under ``trained_on`` in its ``config.yml``:

* ``kind`` (``scenario`` or ``family``) and ``name`` (its registry id);
* ``fields``: the physics fields (:data:`SCENARIO_PHYSICS_FIELDS` or
  :data:`FAMILY_PHYSICS_FIELDS`) as plain YAML numbers, and ``fingerprint``, the SHA-256 of their
  exact values (:func:`scenario_fingerprint`);
* ``control_step``: the control step the policy acted on, s.

The wrappers the policy needs (error features, action mode, observation normalization) are the
run's own config keys, which the loader reads. A run folder without ``trained_on`` (the shipped
models predate it) has it derived from its ``env_id`` and ``env_kwargs`` through the registry
when it is loaded (:func:`trained_on_from_run_config`), so those keep working unchanged.

:meth:`TrainedOn.check` is the one test: a single-scenario policy accepts exactly its scenario
(same fingerprint, same control step, any name); a family-trained policy accepts any member of
its family (``ScenarioFamily.contains``) at its control step. Anything else raises
:class:`~agents.errors.ScenarioMismatchError` naming the scenario, what the policy was trained on
and what differs.

The fingerprint is a property of a scenario and belongs in ``orbit_env.scenarios``; it lives here
until it moves there (``orbit_env`` must not import ``agents``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Mapping
from typing import Any

from orbit_env import Scenario, ScenarioFamily

from agents.errors import ModelLoadError, ScenarioMismatchError

#: Bumped whenever what the fingerprint covers or how it is computed changes.
FINGERPRINT_VERSION = 1

#: The fields of a Scenario that define the problem a policy learns: where it starts, what it
#: must reach and when, the thrust bound, the success tolerances (the terminal reward is in their
#: units), the episode's length (overrun: the observation's time unit is t_f + overrun) and mu.
SCENARIO_PHYSICS_FIELDS = ("initial_state", "target_state", "t_f", "thrust_limit", "enforced", "overrun",
                           "position_tolerance", "velocity_tolerance", "mu")
#: The Scenario fields the fingerprint leaves out, and why. Every field is in one of the two.
SCENARIO_OTHER_FIELDS = {
    "name": "an identifier: a renamed copy is the same problem",
    "description": "text for people",
    "control_step": "recorded and checked on its own (TrainedOn.control_step)",
    "max_integration_step": "the integrator's sub-step: numerics, not the problem",
    "reference": "the classical controllers' desired trajectory: a policy neither observes it nor is scored on it",
}
#: The same split for a ScenarioFamily.
FAMILY_PHYSICS_FIELDS = ("radius_range", "final_radius_range", "angle_range", "time_factor_range",
                         "max_impulsive_ratio", "max_burn_fraction", "thrust_limit", "position_tolerance",
                         "velocity_tolerance", "mu")
FAMILY_OTHER_FIELDS = {
    "name": SCENARIO_OTHER_FIELDS["name"],
    "description": SCENARIO_OTHER_FIELDS["description"],
    "control_step": SCENARIO_OTHER_FIELDS["control_step"],
    "max_integration_step": SCENARIO_OTHER_FIELDS["max_integration_step"],
    "_example": "a cached corner draw, derived from the other fields",
    "train_members": "how many members a training run draws from (the train_members hyperparameter, "
                     "in config.yml); every member is the family's own, and a policy flies any of them",
    "_pool": "the training members already built, a cache derived from the other fields",
}
#: Units of the scalar fields, for messages.
_UNITS = {"t_f": "s", "overrun": "s", "control_step": "s", "thrust_limit": "km/s^2", "position_tolerance": "km",
          "velocity_tolerance": "km/s", "mu": "km^3/s^2"}
KINDS = ("scenario", "family")


def _kind(scenario: Scenario | ScenarioFamily) -> str:
    if isinstance(scenario, Scenario):
        return "scenario"
    if isinstance(scenario, ScenarioFamily):
        return "family"
    raise TypeError(f"expected a Scenario or a ScenarioFamily, got {type(scenario).__name__}")


def _plain(value: Any) -> Any:
    """A field value as YAML writes and reads it back: bools, floats and lists of them."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def _exact(value: Any) -> str:
    """An exact text of a plain value: floats in hex, so 0.1 and 0.1000000000000001 differ."""
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, (int, float)):
        return float(value).hex()
    if isinstance(value, (tuple, list)):
        return "(" + ",".join(_exact(v) for v in value) + ")"
    return repr(value)


def physics_fields(scenario: Scenario | ScenarioFamily) -> dict[str, Any]:
    """The fingerprinted fields of a scenario or family, as plain YAML-able values."""
    names = SCENARIO_PHYSICS_FIELDS if _kind(scenario) == "scenario" else FAMILY_PHYSICS_FIELDS
    return {name: _plain(getattr(scenario, name)) for name in names}


def fingerprint_of_fields(kind: str, fields: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of ``fields`` of a ``kind`` ("scenario" or "family"), exact floats."""
    parts = [f"orbit-env-{kind}-v{FINGERPRINT_VERSION}"]
    parts += [f"{name}={_exact(fields[name])}" for name in sorted(fields)]
    return hashlib.sha256(";".join(parts).encode()).hexdigest()


def scenario_fingerprint(scenario: Scenario | ScenarioFamily) -> str:
    """SHA-256 (hex) of the physics fields of a scenario or family (not its name or control step)."""
    return fingerprint_of_fields(_kind(scenario), physics_fields(scenario))


def _show(name: str, value: Any) -> str:
    unit = _UNITS.get(name)
    if isinstance(value, list):
        return "[" + ", ".join(repr(v) for v in value) + "]"
    return f"{value!r} {unit}" if unit else repr(value)


def _differences(trained: Mapping[str, Any], given: Mapping[str, Any]) -> list[str]:
    out = []
    for name in sorted(set(trained) | set(given)):
        a, b = trained.get(name), given.get(name)
        if a is None or b is None or _exact(a) != _exact(b):
            out.append(f"{name} (trained {_show(name, a)}, got {_show(name, b)})")
    return out


@dataclasses.dataclass(frozen=True)
class TrainedOn:
    """What a policy was trained on: a scenario or a family, its physics and the control step.

    Attributes:
        kind: "scenario" or "family".
        name: the registry id of the scenario or family.
        fields: its physics fields (:func:`physics_fields`).
        control_step: the control step the policy acted on, s.
    """

    kind: str
    name: str
    fields: Mapping[str, Any]
    control_step: float

    @classmethod
    def of(cls, scenario: Scenario | ScenarioFamily) -> "TrainedOn":
        """What a policy trained on ``scenario`` (at its own control step) was trained on."""
        return cls(_kind(scenario), scenario.name, physics_fields(scenario), float(scenario.control_step))

    @property
    def fingerprint(self) -> str:
        """SHA-256 (hex) of :attr:`fields`."""
        return fingerprint_of_fields(self.kind, self.fields)

    def as_dict(self) -> dict[str, Any]:
        """The ``trained_on`` entry of a run's config.yml."""
        return {"kind": self.kind, "name": self.name, "fingerprint": self.fingerprint,
                "control_step": self.control_step, "fields": dict(self.fields)}

    @classmethod
    def from_dict(cls, data: Any, where: str) -> "TrainedOn":
        """Read a ``trained_on`` entry; a malformed or edited one is a :class:`ModelLoadError`."""
        if not isinstance(data, Mapping):
            raise ModelLoadError(f"{where}: trained_on must be a mapping, got {data!r}")
        missing = {"kind", "name", "fingerprint", "control_step", "fields"} - set(data)
        if missing:
            raise ModelLoadError(f"{where}: trained_on lacks {sorted(missing)}")
        kind, name, fields, step = data["kind"], data["name"], data["fields"], data["control_step"]
        if kind not in KINDS:
            raise ModelLoadError(f"{where}: trained_on.kind must be one of {KINDS}, got {kind!r}")
        if not isinstance(name, str):
            raise ModelLoadError(f"{where}: trained_on.name must be a string, got {name!r}")
        expected = SCENARIO_PHYSICS_FIELDS if kind == "scenario" else FAMILY_PHYSICS_FIELDS
        if not isinstance(fields, Mapping) or set(fields) != set(expected):
            raise ModelLoadError(f"{where}: trained_on.fields must hold exactly {list(expected)}, got {fields!r}")
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not (math.isfinite(step) and step > 0):
            raise ModelLoadError(f"{where}: trained_on.control_step must be a number > 0 (s), got {step!r}")
        trained_on = cls(kind, name, {k: _plain(v) for k, v in fields.items()}, float(step))
        if trained_on.fingerprint != data["fingerprint"]:
            raise ModelLoadError(f"{where}: trained_on.fingerprint {data['fingerprint']!r} is not the SHA-256 "
                                 f"of its fields ({trained_on.fingerprint}): the entry was edited or corrupted")
        return trained_on

    def describe(self) -> str:
        """One phrase: what the policy was trained on."""
        return (f"{self.kind} {self.name!r} (fingerprint {self.fingerprint[:12]}, "
                f"control step {self.control_step!r} s)")

    def registered_family(self) -> ScenarioFamily:
        """The registry's family of this name at the trained control step, if it is still the same."""
        from orbit_env import get_scenario

        try:
            family = get_scenario(self.name)
        except ValueError:
            raise ScenarioMismatchError(f"the family {self.name!r} this policy was trained on is no longer "
                                        "registered in orbit_env.SCENARIOS") from None
        if not isinstance(family, ScenarioFamily):
            raise ScenarioMismatchError(f"{self.name!r} is now a single scenario, not the family this policy "
                                        "was trained on")
        changed = _differences(self.fields, physics_fields(family))
        if changed:
            raise ScenarioMismatchError(f"the registered family {self.name!r} has changed since this policy was "
                                        f"trained on it: {'; '.join(changed)}")
        return dataclasses.replace(family, control_step=self.control_step)

    def check(self, scenario: Scenario | ScenarioFamily, *, what: str = "this policy") -> None:
        """Raise :class:`ScenarioMismatchError` unless ``scenario`` is what the policy was trained on.

        A single-scenario policy accepts a scenario with the same physics fields (any name) at the
        same control step; a family-trained policy accepts its family, or any member of it
        (``ScenarioFamily.contains``) at the family's control step.
        """
        given_kind = _kind(scenario)
        label = f"{given_kind} {scenario.name!r}"
        head = f"{what} was trained on {self.describe()}, not on {label}"
        differs = []
        if float(scenario.control_step) != self.control_step:
            differs.append(f"control_step (trained {self.control_step!r} s, got {scenario.control_step!r} s; "
                           f".replace(control_step={self.control_step!r}) flies it on the trained grid)")
        if self.kind == "scenario" or given_kind == "family":
            if given_kind != self.kind:
                raise ScenarioMismatchError(f"{head}: a policy trained on a {self.kind} flies "
                                            f"{'one scenario' if self.kind == 'scenario' else 'the members of its family'}")
            differs = _differences(self.fields, physics_fields(scenario)) + differs
            if differs:
                raise ScenarioMismatchError(f"{head}: it differs in {'; '.join(differs)}")
            return
        family = self.registered_family()
        contains = getattr(family, "contains", None)
        if contains is None:
            raise ScenarioMismatchError(f"{head}: cannot tell whether it is a member of the family, as this "
                                        "orbit_env's ScenarioFamily has no contains(scenario)")
        if differs:
            raise ScenarioMismatchError(f"{head}: it differs in {'; '.join(differs)}")
        if not contains(scenario):
            ranges = ", ".join(f"{name}={_show(name, value)}" for name, value in self.fields.items())
            raise ScenarioMismatchError(f"{head}: it is not a member of the family ({ranges})")


def trained_on_for_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> TrainedOn:
    """What a policy trained on ``gym.make(env_id, **env_kwargs)`` is trained on.

    Builds the environment (cheap: no torch) and reads its base scenario or family, so the
    control step and any ``scenario=`` keyword are exactly the ones training uses.
    """
    import gymnasium as gym

    import orbit_env  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        return TrainedOn.of(env.unwrapped.base_scenario)
    finally:
        env.close()


def trained_on_from_run_config(config: Mapping[str, Any], where: str) -> TrainedOn:
    """The ``trained_on`` of a run's config, or, for runs that predate it, derived from the registry."""
    from gymnasium.error import Error as GymnasiumError

    if "trained_on" in config:
        return TrainedOn.from_dict(config["trained_on"], where)
    try:
        return trained_on_for_env(config["env_id"], config.get("env_kwargs"))
    except (KeyError, TypeError, ValueError, GymnasiumError) as exc:
        raise ModelLoadError(f"{where}: cannot tell what this run was trained on from env_id "
                             f"{config.get('env_id')!r} and env_kwargs {config.get('env_kwargs')!r}: {exc}") from exc
