"""The errors of the learning stack: all ``ValueError`` subclasses with messages that say what to do.

:class:`agents.config.ConfigError` (a hyperparameter, command line or run-folder config that cannot
be used) lives beside the config code; these two are about loading what a run produced.
"""

from __future__ import annotations


class ModelLoadError(ValueError):
    """A model, statistics or run-folder file that is missing or cannot be read."""


class ScenarioMismatchError(ModelLoadError):
    """A policy asked to fly a scenario other than the one (or the family) it was trained on.

    The message names the scenario, what the policy was trained on and what differs.
    """
