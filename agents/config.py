"""Training configuration: YAML keyed by environment id, validated, with command-line overrides.

Plain mappings only (``yaml.safe_load``): nothing in a config is evaluated as code.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

DEFAULT_HYPERPARAMS = Path(__file__).with_name("hyperparams") / "ppo.yml"

#: Every key a config may hold, with its type. Anything else is rejected with a clear error.
ALLOWED_KEYS: dict[str, type | tuple[type, ...]] = {
    "n_timesteps": (int, float),
    "n_envs": int,
    "policy": str,
    "net_arch": list,
    "learning_rate": (int, float),
    "learning_rate_schedule": str,
    "n_steps": int,
    "batch_size": int,
    "n_epochs": int,
    "gamma": (int, float),
    "gae_lambda": (int, float),
    "clip_range": (int, float),
    "ent_coef": (int, float),
    "vf_coef": (int, float),
    "max_grad_norm": (int, float),
    "normalize_observations": bool,
    "normalize_rewards": bool,
    "checkpoint_freq": int,
    "env_kwargs": dict,
    "shaping_weight": (int, float),
    "shaping_towards": str,
    "error_features": bool,
    "predicted_miss_features": bool,
    "log_std_init": (int, float),
    "use_sde": bool,
    "sde_sample_freq": int,
    "action_mode": str,
}


def _choices() -> dict[str, tuple[str, ...]]:
    from agents.wrappers import ACTION_MODES, SHAPING_TARGETS

    return {"action_mode": ACTION_MODES, "shaping_towards": SHAPING_TARGETS,
            "learning_rate_schedule": ("constant", "linear")}


class ConfigError(ValueError):
    """A config file or override that cannot be used; the message says which key and why."""


def _check(config: dict[str, Any], where: str) -> dict[str, Any]:
    for key, value in config.items():
        if key not in ALLOWED_KEYS:
            raise ConfigError(f"{where}: unknown key {key!r}; allowed: {sorted(ALLOWED_KEYS)}")
        expected = ALLOWED_KEYS[key]
        if isinstance(value, bool) and expected is not bool and bool not in (expected if isinstance(expected, tuple) else (expected,)):
            raise ConfigError(f"{where}: {key} must be {expected}, got a boolean")
        if not isinstance(value, expected):
            raise ConfigError(f"{where}: {key} must be of type {expected}, got {value!r}")
    choices = _choices()
    for key, allowed in choices.items():
        if key in config and config[key] not in allowed:
            raise ConfigError(f"{where}: {key} must be one of {allowed}, got {config[key]!r}")
    if config.get("predicted_miss_features") and not config.get("error_features"):
        raise ConfigError(f"{where}: predicted_miss_features needs error_features: true")
    return config


def load_config(env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The hyperparameters for ``env_id`` from the YAML file at ``path`` (default: ours)."""
    import yaml

    path = Path(path) if path else DEFAULT_HYPERPARAMS
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read hyperparameters from {path}: {exc}") from exc
    if not isinstance(document, dict) or env_id not in document:
        known = sorted(document) if isinstance(document, dict) else []
        raise ConfigError(f"{path}: no entry for {env_id!r}; entries: {known}")
    entry = document[env_id]
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: the entry for {env_id!r} must be a mapping")
    return _check(dict(entry), f"{path} [{env_id}]")


def apply_overrides(config: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``key=value`` strings (values parsed as YAML scalars/lists) applied over ``config``."""
    import yaml

    out = dict(config)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ConfigError(f"override {item!r} is not of the form key=value")
        out[key.strip()] = yaml.safe_load(raw)
    return _check(out, "--hyperparams")
