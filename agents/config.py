"""Training configuration: YAML keyed by environment id, validated, with command-line overrides.

Plain mappings only (``yaml.safe_load``): nothing in a config is evaluated as code. Every key has
a rule (``_rules()``; :func:`allowed_keys` lists them): its type and the values allowed. A value outside them is a
:class:`ConfigError` naming the key, the value and what is allowed, whether it comes from a YAML
file, ``--hyperparams`` or a run folder's ``config.yml``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orbit_env.perturbations import PRESETS

DEFAULT_HYPERPARAMS = Path(__file__).with_name("hyperparams") / "ppo.yml"


class ConfigError(ValueError):
    """A config file or override that cannot be used; the message says which key and why."""


def _shown(value: Any) -> str:
    """``repr(value)`` for a message, short, and safe for an integer of thousands of digits."""
    from orbit_env.errors import describe

    return describe(value).rsplit(" (", 1)[0]


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finite(value: Any) -> bool:
    return _number(value) and math.isfinite(value)


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _whole(value: Any) -> bool:
    """An int, or a float with an integral value (YAML's 1.0e6)."""
    return _integer(value) or (_finite(value) and float(value).is_integer())


@dataclass(frozen=True)
class Rule:
    """What a config key may hold: ``allowed`` says it in words, ``test`` checks it."""

    allowed: str
    test: Callable[[Any], bool]
    numeric: bool = True


def _int_at_least(low: int) -> Rule:
    return Rule(f"an integer >= {low}", lambda v: _integer(v) and v >= low)


def _int_in(low: int, high: int) -> Rule:
    return Rule(f"an integer in [{low}, {high}]", lambda v: _integer(v) and low <= v <= high)


#: Upper limits of the sizes a config may ask for, sized to what this 2-core machine does in
#: hours at most (and to memory: the rollout buffer holds n_steps * n_envs observations).
MAX_TIMESTEPS = 10**10
MAX_ENVS = 4096
MAX_ROLLOUT = 2**22
MAX_LAYERS, MAX_WIDTH = 16, 4096
#: Seeds NumPy, torch and Gymnasium all take (SB3 seeds torch with it: 32 bits).
MAX_SEED = 2**32 - 1


def _in_range(low: float, high: float) -> Rule:
    return Rule(f"a number in [{low}, {high}]", lambda v: _finite(v) and low <= v <= high)


def _log_std(value: Any) -> bool:
    """A log std SB3 can start from: exp() of it is a usable noise scale (e^-20 to e^5 of the bound)."""
    return _finite(value) and -20.0 <= value <= 5.0


_POSITIVE = Rule("a finite number > 0", lambda v: _finite(v) and v > 0)
_NON_NEGATIVE = Rule("a finite number >= 0", lambda v: _finite(v) and v >= 0)
_BOOL = Rule("true or false", lambda v: isinstance(v, bool), numeric=False)


def _choice(*allowed: str) -> Rule:
    return Rule(f"one of {allowed}", lambda v: isinstance(v, str) and v in allowed, numeric=False)


_PRESET_NAMES = tuple(sorted(PRESETS))

#: The keyword arguments of ``gym.make`` an orbit_env id takes from ``env_kwargs``.
ENV_KWARGS_RULES: dict[str, Rule] = {
    "control_step": _POSITIVE,
    "terminal_weight": _NON_NEGATIVE,
    "scenario": Rule("a scenario id (a string)", lambda v: isinstance(v, str), numeric=False),
    # Training under model error (domain randomization): every episode a fresh draw of the preset.
    "perturbations": Rule(f"a perturbation preset ({', '.join(sorted(_PRESET_NAMES))})",
                          lambda v: isinstance(v, str) and v in _PRESET_NAMES, numeric=False),
}


def _env_kwargs_ok(value: Any) -> bool:
    return isinstance(value, dict) and all(k in ENV_KWARGS_RULES and ENV_KWARGS_RULES[k].test(v) for k, v in value.items())


#: How ``train.py`` runs the copies: ``dummy``, a DummyVecEnv of single environments with the
#: per-copy wrappers (agents/wrappers.py, agents/features.py); ``batched``, one
#: agents.vec_env.OrbitVecEnv with the same aids on arrays (agents/batched_wrappers.py).
VEC_ENVS = ("dummy", "batched")
#: Where the part-way starts of ``start_part_way`` lie (agents.curriculum.PartWayStarts).
START_ALONG = ("floor", "reference")


def _rules() -> dict[str, Rule]:
    from agents.wrappers import ACTION_MODES, RESIDUAL_BASES, SHAPING_SCALES, SHAPING_TARGETS

    return {
        "n_timesteps": Rule(f"a whole number in [1, {MAX_TIMESTEPS:.0e}] (e.g. 100000 or 1.0e+5)",
                            lambda v: _whole(v) and 1 <= v <= MAX_TIMESTEPS),
        "n_envs": _int_in(1, MAX_ENVS),
        "policy": _choice("MlpPolicy"),
        "net_arch": Rule(f"a list of 1 to {MAX_LAYERS} integers in [1, {MAX_WIDTH}], e.g. [64, 64]",
                         lambda v: isinstance(v, list) and 1 <= len(v) <= MAX_LAYERS
                         and all(_integer(n) and 1 <= n <= MAX_WIDTH for n in v), numeric=False),
        "learning_rate": Rule("a number in (0, 1]", lambda v: _finite(v) and 0 < v <= 1),
        "learning_rate_schedule": _choice("constant", "linear"),
        "n_steps": _int_in(1, MAX_ROLLOUT),
        "batch_size": _int_in(2, MAX_ROLLOUT),
        "n_epochs": _int_in(1, 1000),
        "gamma": _in_range(0.0, 1.0),
        "gae_lambda": _in_range(0.0, 1.0),
        "clip_range": Rule("a number in (0, 10]", lambda v: _finite(v) and 0 < v <= 10),
        "ent_coef": _in_range(0.0, 100.0),
        "vf_coef": _in_range(0.0, 100.0),
        "max_grad_norm": Rule("a number in (0, 1e6]", lambda v: _finite(v) and 0 < v <= 1e6),
        "normalize_observations": _BOOL,
        "normalize_rewards": _BOOL,
        "checkpoint_freq": _int_in(1, MAX_TIMESTEPS),
        "env_kwargs": Rule(f"a mapping of {sorted(ENV_KWARGS_RULES)} "
                           f"({'; '.join(f'{k}: {r.allowed}' for k, r in ENV_KWARGS_RULES.items())})",
                           _env_kwargs_ok, numeric=False),
        "shaping_weight": _in_range(-1000.0, 1000.0),
        "shaping_towards": _choice(*SHAPING_TARGETS),
        "shaping_scale": _choice(*SHAPING_SCALES),
        "error_features": _BOOL,
        "predicted_miss_features": _BOOL,
        "plan_miss_features": _BOOL,
        "log_std_init": Rule("a number in [-20, 5], or a list of two (one per action dimension: the initial log std "
                             "of each output)", lambda v: _log_std(v) or (isinstance(v, list) and len(v) == 2
                                                                         and all(_log_std(x) for x in v)), numeric=False),
        "use_sde": _BOOL,
        "sde_sample_freq": _int_in(-1, MAX_ROLLOUT),
        "action_mode": _choice(*ACTION_MODES),
        "residual_scale": Rule("a number in (0, 1] (the floor_residual steering correction's authority, a fraction of pi)",
                               lambda v: _finite(v) and 0.0 < v <= 1.0),
        "residual_base": _choice(*RESIDUAL_BASES),
        "action_deadzone": Rule("a number in [0, 0.5) (the cartesian action's magnitude below which it coasts "
                                "exactly)", lambda v: _finite(v) and 0.0 <= v < 0.5),
        "residual_deadzone": Rule("a number in [0, 0.5) (the floor_residual outputs within it of zero fly the base "
                                  "exactly)", lambda v: _finite(v) and 0.0 <= v < 0.5),
        "train_members": Rule("an integer in [1, 100000] (a family's episodes drawn from its first N training members), or "
                              "null (a new member every episode)", lambda v: v is None or (_integer(v) and 1 <= v <= 100_000),
                              numeric=False),
        "vec_env": _choice(*VEC_ENVS),
        "start_part_way": _in_range(0.0, 1.0),
        "start_along": _choice(*START_ALONG),
    }


#: The value each key takes when a config leaves it out (PPO's own defaults for its keys), so
#: that a key left out and a key set to its default compare equal.
DEFAULTS: dict[str, Any] = {
    "n_envs": 1, "policy": "MlpPolicy", "net_arch": [64, 64], "learning_rate": 3e-4,
    "learning_rate_schedule": "constant", "n_steps": 2048, "batch_size": 64, "n_epochs": 10, "gamma": 0.99,
    "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5,
    "normalize_observations": False, "normalize_rewards": False, "checkpoint_freq": 100_000, "env_kwargs": {},
    "shaping_weight": 0.0, "shaping_towards": "target", "shaping_scale": "linear", "error_features": False, "predicted_miss_features": False,
    "plan_miss_features": False,
    "log_std_init": 0.0, "use_sde": False, "sde_sample_freq": -1, "action_mode": "cartesian",
    "residual_scale": 0.1, "residual_base": "plan", "residual_deadzone": 0.0, "action_deadzone": 0.0,
    "train_members": None,
    "vec_env": "dummy", "start_part_way": 0.0, "start_along": "floor",
}


def floor_aids(config: dict) -> list[str]:
    """The hyperparameters of ``config`` that read the floor's plan (its actions, features,
    shaping or starts), as they would be named in a message; empty if none does."""
    asked = (("action_mode 'floor_residual'", config.get("action_mode") == "floor_residual"),
             ("plan_miss_features", bool(config.get("plan_miss_features"))),
             ("shaping_towards 'plan'", bool(config.get("shaping_weight")) and config.get("shaping_towards") == "plan"),
             ("start_along 'floor'", bool(config.get("start_part_way")) and config.get("start_along", "floor") == "floor"))
    return [name for name, used in asked if used]


def uses_floor_plan(config: dict) -> bool:
    """Whether a run with hyperparameters ``config`` flies along the floor (:func:`floor_aids`)."""
    return bool(floor_aids(config))


def allowed_keys() -> list[str]:
    """Every hyperparameter key a config may hold."""
    return sorted(_rules())


#: Strings float() reads that are no number anyone means to type.
_NON_FINITE_WORDS = ("nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity")


def _looks_numeric(value: Any) -> bool:
    if not isinstance(value, str) or value.strip().lower() in _NON_FINITE_WORDS:
        return False
    try:
        float(value)
    except ValueError:
        return False
    return True


def _yaml11_number(text: str) -> str:
    """``text`` (a number YAML 1.1 reads as a string, like 1e5) spelled so that it reads as a number."""
    # YAML 1.1's float needs a decimal point, and a sign on its exponent: 1.0e+5, not 1e5 or 1.0e5.
    mantissa, e, exponent = text.strip().lower().partition("e")
    if not e:
        return repr(float(text))
    if "." not in mantissa:
        mantissa += ".0"
    if exponent[:1] not in ("+", "-"):
        exponent = "+" + exponent
    return f"{mantissa}e{exponent} (or {float(text):.10g})"


def check_config(config: Any, where: str) -> dict[str, Any]:
    """``config`` validated (a :class:`ConfigError` names the first bad key), with whole-number
    ``n_timesteps`` as an int."""
    if not isinstance(config, dict):
        raise ConfigError(f"{where}: hyperparameters must be a mapping of key: value, got {config!r}")
    rules = _rules()
    out = dict(config)
    for key, value in config.items():
        if key not in rules:
            raise ConfigError(f"{where}: unknown key {_shown(key)}; allowed: {sorted(rules)}")
        rule = rules[key]
        if not rule.test(value):
            hint = ""
            if rule.numeric and _looks_numeric(value):
                hint = (f" (this is the string {value!r}: YAML 1.1 reads a number in exponent form as text "
                        f"unless it has a decimal point and a signed exponent; write it as {_yaml11_number(value)})")
            elif rule.numeric and isinstance(value, bool):
                hint = " (a boolean)"
            raise ConfigError(f"{where}: {key} must be {rule.allowed}, got {_shown(value)}{hint}")
    if "n_timesteps" in out:
        out["n_timesteps"] = int(out["n_timesteps"])
    if int(out.get("n_steps", DEFAULTS["n_steps"])) * int(out.get("n_envs", DEFAULTS["n_envs"])) > MAX_ROLLOUT:
        raise ConfigError(f"{where}: n_steps * n_envs (the rollout buffer) must be at most {MAX_ROLLOUT}, got "
                          f"{out.get('n_steps')} * {out.get('n_envs', 1)}")
    if out.get("predicted_miss_features") and not out.get("error_features"):
        raise ConfigError(f"{where}: predicted_miss_features needs error_features: true")
    if out.get("plan_miss_features") and not out.get("error_features"):
        raise ConfigError(f"{where}: plan_miss_features needs error_features: true")
    if out.get("residual_base", "plan") != "plan" and out.get("action_mode") != "floor_residual":
        raise ConfigError(f"{where}: residual_base {out['residual_base']!r} needs action_mode: floor_residual, "
                          f"got action_mode {out.get('action_mode', 'cartesian')!r}")
    if out.get("residual_deadzone", 0.0) and out.get("action_mode") != "floor_residual":
        raise ConfigError(f"{where}: residual_deadzone {out['residual_deadzone']!r} needs action_mode: floor_residual, "
                          f"got action_mode {out.get('action_mode', 'cartesian')!r}")
    if out.get("action_deadzone", 0.0) and out.get("action_mode", "cartesian") != "cartesian":
        raise ConfigError(f"{where}: action_deadzone {out['action_deadzone']!r} needs action_mode: cartesian, "
                          f"got action_mode {out.get('action_mode')!r} (floor_residual has residual_deadzone)")
    if out.get("vec_env") == "batched" and out.get("shaping_weight") and out.get("shaping_towards", "target") == "reference":
        raise ConfigError(f"{where}: shaping_towards 'reference' is not available with vec_env 'batched'; "
                          "allowed with it: 'target', 'coast', 'plan', 'lambert', 'coast_lambert' (or use vec_env: dummy)")
    plan_aids = [name for name in floor_aids(out) if not name.startswith("start_along")]
    if plan_aids and out.get("start_part_way") and out.get("start_along", "floor") == "reference":
        raise ConfigError(f"{where}: {plan_aids[0]} needs episodes on the floor's grid, and start_along 'reference' "
                          "enters between its grid times; use start_along 'floor'")
    if out.get("train_members") and out.get("vec_env", "dummy") != "batched":
        raise ConfigError(f"{where}: train_members needs vec_env: batched (the batched environment draws each "
                          f"episode's member), got vec_env {out.get('vec_env', 'dummy')!r}")
    if out.get("start_part_way") and out.get("vec_env", "dummy") != "batched":
        raise ConfigError(f"{where}: start_part_way needs vec_env: batched (the batched environment draws each "
                          f"episode's start), got vec_env {out.get('vec_env', 'dummy')!r}")
    if out.get("n_steps", 2) * out.get("n_envs", 1) < 2:
        raise ConfigError(f"{where}: n_steps * n_envs must be at least 2 (PPO normalizes advantages over the "
                          f"rollout), got n_steps={out.get('n_steps')} and n_envs={out.get('n_envs', 1)}")
    return out


def _read_yaml(path: Path, what: str) -> Any:
    """A YAML file read as plain data: a regular file of at most 1 MiB, no aliases, bounded nesting
    (orbit_env.files)."""
    from orbit_env.files import parse_yaml, read_text_file

    return parse_yaml(read_text_file(path, what, ConfigError), f"{what} {path}", ConfigError)


def load_config(env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The hyperparameters for ``env_id`` from the YAML file at ``path`` (default: ours)."""
    path = Path(path) if path else DEFAULT_HYPERPARAMS
    document = _read_yaml(path, "hyperparameters")
    if not isinstance(document, dict) or env_id not in document:
        known = sorted(document) if isinstance(document, dict) else []
        raise ConfigError(f"{path}: no entry for {env_id!r}; entries: {known}")
    entry = document[env_id]
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: the entry for {env_id!r} must be a mapping, got {entry!r}")
    return check_config(dict(entry), f"{path} [{env_id}]")


def apply_overrides(config: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``key=value`` strings (values parsed as YAML scalars/lists) applied over ``config``."""
    from orbit_env.files import parse_yaml

    out = dict(config)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override {item!r} is not of the form key=value")
        value = parse_yaml(raw, f"override {key.strip()!r}", ConfigError)
        # On the command line 1e-4 means the number (as in YAML 1.2 and Python), not the string
        # YAML 1.1 reads; in a YAML file it stays an error that says so.
        if _looks_numeric(value):
            value = float(value)
        out[key.strip()] = value
    return check_config(out, "--hyperparams")


#: Entries of a run folder's config.yml besides the hyperparameters.
RUN_KEYS = ("env_id", "seed", "trained_on")


def read_run_config(folder: str | Path) -> dict[str, Any]:
    """A run folder's ``config.yml``, validated: ``env_id`` (str), ``seed`` (int), optionally
    ``trained_on`` (a mapping, read by :mod:`agents.provenance`), and the hyperparameters."""
    path = Path(folder) / "config.yml"
    if not path.is_file():
        raise ConfigError(f"no config.yml in the run folder {Path(folder)}")
    document = _read_yaml(path, "the run config")
    if not isinstance(document, dict):
        raise ConfigError(f"{path}: must be a mapping of key: value, got {document!r}")
    env_id, seed = document.get("env_id"), document.get("seed")
    if not isinstance(env_id, str):
        raise ConfigError(f"{path}: env_id must be a Gymnasium id (a string), got {env_id!r}")
    if not (_integer(seed) and 0 <= seed <= MAX_SEED):
        raise ConfigError(f"{path}: seed must be an integer in [0, {MAX_SEED}], got {_shown(seed)}")
    if "trained_on" in document and not isinstance(document["trained_on"], dict):
        raise ConfigError(f"{path}: trained_on must be a mapping, got {document['trained_on']!r}")
    hyperparams = check_config({k: v for k, v in document.items() if k not in RUN_KEYS}, str(path))
    return {**{k: document[k] for k in RUN_KEYS if k in document}, **hyperparams}


def hyperparameters(run_config: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters of a :func:`read_run_config` result (without env_id, seed, trained_on)."""
    return {k: v for k, v in run_config.items() if k not in RUN_KEYS}
