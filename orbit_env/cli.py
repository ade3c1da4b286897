"""The ``orbit-env`` command line.

The core package owns the entry point but not every command: each command is an entry point of
the group ``orbit_env.commands`` (pyproject.toml), registered by the layer that implements it
(``evaluate`` by baselines, ``train`` by agents, ``benchmark`` by benchmarks), and imported only when
it runs; so the core names no upper module and importing ``orbit_env`` imports none of them.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import PackageNotFoundError, entry_points, version

#: One-line help of the known commands (the entry points say where each lives).
HELP: dict[str, str] = {
    "benchmark": "measure the speed of stepping, batched stepping, Lambert, controllers and PPO",
    "evaluate": "run the reference methods on the paper's scenarios and print the table",
    "scenarios": "list the registered scenarios and Gymnasium ids",
    "train": "train PPO on a scenario (the same as python train.py)",
}
#: Which extra each command needs beyond the core, for the message when it is missing.
EXTRAS = {"evaluate": "baselines", "train": "rl", "benchmark": "rl"}


def commands() -> dict:
    """The installed commands: name -> entry point."""
    return {entry.name: entry for entry in entry_points(group="orbit_env.commands")}


def provenance(argv: list[str] | None = None) -> dict:
    """What made a results file: the package version, the git commit of the tree it ran from (None
    outside a checkout, "+dirty" when it has uncommitted changes) and the command line."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    commit = None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=10)
            commit = head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return {"package": "orbit-env", "version": package_version(), "commit": commit,
            "command": " ".join(sys.argv if argv is None else argv)}


def int_in_range(low: int, high: int, noun: str = "an integer"):
    """An argparse type: an integer of ASCII digits in [``low``, ``high``] (``int()`` alone also takes
    '1_0', '٣' and 400-digit strings); ``noun`` names it in the message ("a whole number", ...)."""
    import re

    def parse(text: str) -> int:
        if len(text) > 30 or not re.fullmatch(r"[+-]?[0-9]+", text):
            shown = text if len(text) <= 30 else text[:30] + "..."
            raise argparse.ArgumentTypeError(f"expected {noun} in [{low}, {high}], got {shown!r}")
        value = int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected {noun} in [{low}, {high}], got {value}")
        return value

    return parse


def check_output_argument(parser: argparse.ArgumentParser, option: str, path: str | None) -> None:
    """Exit 2 (``parser.error``) before any work when ``path`` cannot be written as a regular file
    (:func:`orbit_env.files.check_output_file`: a device, FIFO or directory refused, a link followed)."""
    from orbit_env.files import check_output_file

    if path is None:
        return
    try:
        check_output_file(path, option)
    except ValueError as exc:
        parser.error(str(exc))


def write_results_json(path: str, document: dict, option: str = "--json") -> None:
    """Write a results file: ``document`` stamped with :func:`provenance` (``generated_by``), as JSON,
    atomically (:func:`orbit_env.files.write_text_atomically`; its refusal is a FileError)."""
    import json

    from orbit_env.files import write_text_atomically

    write_text_atomically(path, json.dumps({**document, "generated_by": provenance()}, indent=2, default=float),
                          option)


def _installed(distribution: str) -> bool:
    """Whether the distribution ``distribution`` (a requirement's project name) is installed."""
    from importlib.metadata import distribution as find

    try:
        find(distribution)
    except PackageNotFoundError:
        return False
    return True


def missing_extras(entry) -> dict[str, list[str]]:
    """Each extra the entry point ``entry`` names (an entry point ``NAME = "MODULE:FUNCTION [rl]"``) whose
    requirements are not all installed, with the missing projects; {} when nothing is missing."""
    import re
    from importlib.metadata import requires

    try:
        requirements = requires("orbit-env") or []
    except PackageNotFoundError:
        return {}
    missing: dict[str, list[str]] = {}
    for extra in entry.extras:
        for requirement in requirements:
            if re.search(rf"extra\s*==\s*['\"]{re.escape(extra)}['\"]", requirement):
                project = re.match(r"[A-Za-z0-9._-]+", requirement).group(0)
                if not _installed(project):
                    missing.setdefault(extra, []).append(project)
    return missing


def package_version() -> str:
    """The installed orbit-env's version (``"unknown"`` when run from a tree that is not installed)."""
    try:
        return version("orbit-env")
    except PackageNotFoundError:
        return "unknown"


def list_scenarios(argv: list[str]) -> int:
    """Print each registered scenario with its Gymnasium id, reference and impulsive delta-V."""
    argparse.ArgumentParser(prog="orbit-env scenarios", description=HELP["scenarios"]).parse_args(argv)
    import math

    from orbit_env import ENV_IDS, SCENARIOS, Scenario

    for name, scenario in SCENARIOS.items():
        print(f"{name:12s} {ENV_IDS[name]:26s} {scenario.description}")
        if not isinstance(scenario, Scenario):
            continue
        print(f"{'':12s} t_f = {scenario.t_f:.4f} s, |u| <= {scenario.thrust_limit * 1e3:.5f} m/s^2, "
              f"control step {scenario.control_step} s, reference: {scenario.reference}")
        sol = scenario.reference_trajectory.lambert_solution
        if sol is not None:
            print(f"{'':12s} Lambert orbit: a = {sol.a:.4f} km, e = {sol.e:.6f}, "
                  f"nu1 = {math.degrees(sol.nu1):.4f} deg, nu2 = {math.degrees(sol.nu2):.4f} deg "
                  f"({f'{sol.revolutions} whole revolutions, ' if sol.revolutions else ''}"
                  f"{sol.branch} branch, {sol.iterations} iterations)")
        print(f"{'':12s} impulsive delta-V: {scenario.reference_trajectory.impulsive_delta_v:.6f} km/s")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    available = commands()
    parser = argparse.ArgumentParser(
        prog="orbit-env",
        description="orbit-env: thrust-bounded orbital maneuvers after Lee & Cochran (1997).",
        epilog="Run 'orbit-env COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"orbit-env {package_version()}")
    parser.add_argument("command", choices=sorted(available),
                        help="; ".join(f"{name}: {HELP.get(name, '')}" for name in sorted(available)))
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    if argv[0] == "--version":
        parser.parse_args(argv[:1])  # prints the version and exits 0
    args = parser.parse_args(argv[:1])
    missing = missing_extras(available[args.command])
    if missing:
        extra, projects = next(iter(missing.items()))
        print(f"orbit-env {args.command}: needs the {extra!r} extra ({', '.join(projects)} not installed): "
              f"pip install 'orbit-env[{extra}]'", file=sys.stderr)
        return 2
    try:
        function = available[args.command].load()
    except ImportError as exc:
        extra = EXTRAS.get(args.command)
        hint = f": pip install 'orbit-env[{extra}]'" if extra else ""
        print(f"orbit-env {args.command}: needs a package that is not installed ({exc}){hint}", file=sys.stderr)
        return 2
    return int(function(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
