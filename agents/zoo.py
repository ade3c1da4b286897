"""The shipped recipes in rl-baselines3-zoo's hyperparameter format, derived from ``ppo.yml``.

``agents/hyperparams/ppo.yml`` is the one home of the recipes; ``agents/hyperparams/zoo/ppo.yml``
is written from it by ``python -m agents.zoo`` (``--check`` says whether the committed file is
current; a test runs it), in the zoo's own keys: ``policy_kwargs`` and ``normalize`` as the
strings the zoo evaluates, the linear schedule as ``lin_<rate>``, the shaping and the error
features as ``env_wrapper`` entries (the zoo wraps each copy in a Monitor first, as train.py does).
What the zoo takes on its command line instead, ``--env-kwargs``, is in each entry's comment and
in :func:`zoo_command`. Train with the zoo (``pip install -e ".[zoo]"``)::

    python -m rl_zoo3.train --algo ppo --env orbit_env/PaperGEO-v0 --gym-packages orbit_env \\
        --conf-file agents/hyperparams/zoo/ppo.yml --env-kwargs control_step:1.0 terminal_weight:0.1

Keys of ``ppo.yml`` the zoo has no counterpart for are left out and listed in the file's header:
``checkpoint_freq`` (the zoo's ``--save-freq``), ``vec_env`` (the zoo builds its own copies) and
the start curriculum ``start_part_way`` / ``start_along`` (drawn by the batched environment).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agents.config import DEFAULT_HYPERPARAMS, ConfigError, load_config

ZOO_FILE = DEFAULT_HYPERPARAMS.parent / "zoo" / "ppo.yml"
#: ppo.yml keys passed to the zoo unchanged (SB3's PPO keywords).
PPO_KEYS = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef", "vf_coef",
            "max_grad_norm", "use_sde", "sde_sample_freq")
#: ppo.yml keys the zoo file does not carry (the zoo's own options do their work).
NOT_CARRIED = ("checkpoint_freq", "vec_env", "start_part_way", "start_along")


def zoo_entry(config: dict[str, Any]) -> dict[str, Any]:
    """One environment's zoo hyperparameters from its ``ppo.yml`` entry."""
    entry: dict[str, Any] = {"n_envs": int(config.get("n_envs", 1)), "n_timesteps": float(config["n_timesteps"]),
                             "policy": str(config.get("policy", "MlpPolicy"))}
    rate = float(config.get("learning_rate", 3e-4))
    entry["learning_rate"] = f"lin_{rate!r}" if config.get("learning_rate_schedule") == "linear" else rate
    entry.update({key: config[key] for key in PPO_KEYS if key in config})
    if isinstance(config.get("log_std_init"), list):
        raise ConfigError(f"log_std_init {config['log_std_init']!r}: rl-baselines3-zoo's policy_kwargs take one "
                          "log_std_init for every output; give one number for a zoo entry")
    entry["policy_kwargs"] = (f"dict(net_arch={list(config.get('net_arch', [64, 64]))}, "
                              f"log_std_init={float(config.get('log_std_init', 0.0))!r})")
    norm_obs, norm_reward = bool(config.get("normalize_observations")), bool(config.get("normalize_rewards"))
    if norm_obs or norm_reward:
        entry["normalize"] = f"{{'norm_obs': {norm_obs}, 'norm_reward': {norm_reward}}}"
    wrappers: list[Any] = []
    if float(config.get("shaping_weight", 0.0)):
        wrappers.append({"agents.wrappers.TargetDistanceShaping": {
            "weight": float(config["shaping_weight"]), "gamma": float(config.get("gamma", 0.99)),
            "towards": str(config.get("shaping_towards", "target")),
            **({"scale": str(config["shaping_scale"])} if config.get("shaping_scale", "linear") != "linear" else {})}})
    if config.get("error_features"):
        features = {"predicted": bool(config.get("predicted_miss_features"))}
        if config.get("plan_miss_features"):
            features["plan"] = True
        wrappers.append({"agents.features.ErrorFeatures": features})
    action_mode = config.get("action_mode", "cartesian")
    if action_mode == "throttle_steering":
        wrappers.append("agents.wrappers.ThrottleSteeringActions")
    elif action_mode == "floor_residual":
        # (The zoo starts from SB3's own initialization, not train.py's zeroed output layer.)
        from agents.wrappers import residual_options

        wrappers.append({"agents.wrappers.FloorResidualActions": residual_options(config)})
    elif float(config.get("action_deadzone", 0.0)):
        wrappers.append({"agents.wrappers.DeadzoneActions": {"deadzone": float(config["action_deadzone"])}})
    if wrappers:
        entry["env_wrapper"] = wrappers
    return entry


def env_kwargs_argument(config: dict[str, Any]) -> list[str]:
    """The zoo's ``--env-kwargs`` values for an entry (``key:value`` each)."""
    return [f"{key}:{value!r}" for key, value in dict(config.get("env_kwargs", {})).items()]


def zoo_command(env_id: str, config: dict[str, Any], zoo_file: Path = ZOO_FILE) -> list[str]:
    """The command line that trains ``env_id`` with the zoo on the recipe."""
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", env_id, "--gym-packages",
               "orbit_env", "--conf-file", str(zoo_file)]
    kwargs = env_kwargs_argument(config)
    return command + (["--env-kwargs", *kwargs] if kwargs else [])


def render(source: Path = DEFAULT_HYPERPARAMS) -> str:
    """The zoo file's text for every entry of ``source``."""
    import yaml

    document = yaml.safe_load(source.read_text())
    if not isinstance(document, dict):
        raise ConfigError(f"{source}: must be a mapping of Gymnasium ids to hyperparameters")
    lines = [f"# Written by `python -m agents.zoo` from {source.name}; do not edit (edit {source.name}, then rerun).",
             "# rl-baselines3-zoo's format. Not carried: " + ", ".join(NOT_CARRIED) + " (the zoo's own options).",
             "# Train: python -m rl_zoo3.train --algo ppo --env ID --gym-packages orbit_env "
             "--conf-file agents/hyperparams/zoo/ppo.yml --env-kwargs (the entry's line below)", ""]
    for env_id in document:
        config = load_config(env_id, source)
        kwargs = env_kwargs_argument(config)
        lines.append(f"# --env-kwargs {' '.join(kwargs)}" if kwargs else "# no --env-kwargs")
        lines.append(yaml.safe_dump({env_id: zoo_entry(config)}, sort_keys=False).rstrip())
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.zoo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the committed zoo file is not current")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = ZOO_FILE.is_file() and ZOO_FILE.read_text() == text
        print(f"{ZOO_FILE}: {'current' if current else 'out of date: run python -m agents.zoo'}")
        return 0 if current else 1
    ZOO_FILE.parent.mkdir(parents=True, exist_ok=True)
    ZOO_FILE.write_text(text)
    print(f"wrote {ZOO_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
