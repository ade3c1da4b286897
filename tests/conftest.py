"""Shared test set-up: the ``slow`` marker, and episodes that several modules fly.

The default run (``python -m pytest``, the README's test command) leaves out the tests marked
``slow`` (pyproject.toml's ``-m "not slow"``); each covers a behaviour a faster default test
covers too, at a size that only confirms a speed target. ``python -m pytest -m slow`` runs them,
``python -m pytest -m "slow or not slow"`` everything.
"""

from __future__ import annotations

import functools

import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a long confirmation of a behaviour the default tests cover "
                                       "(left out by default; pytest -m slow runs them)")


@functools.lru_cache(maxsize=None)
def _episode(method: str, scenario_id: str, protocol: str):
    from baselines.evaluate import evaluate_method
    from orbit_env import SCENARIOS

    return evaluate_method(method, SCENARIOS[scenario_id], protocol)


@pytest.fixture(scope="session")
def paper_episode():
    """``paper_episode(method, scenario_id, protocol)``: that method's :class:`MethodResult` on a
    paper scenario, flown once per test session whichever modules ask (treat it as read-only)."""
    return _episode
