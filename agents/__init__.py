"""Learning agents (PPO with stable-baselines3). Every torch / SB3 import of the project lives here.

``agents.load(run)`` returns ``(model, vec_env)``: a run's or a shipped model with the environment
stack it was trained in, for plain stable-baselines3 use (see :mod:`agents.loading`). Importing
``agents`` itself loads neither torch nor stable-baselines3.
"""


def load(run, **options):
    """``(model, vec_env)`` for a run folder or a scenario / Gymnasium id (:func:`agents.loading.load`)."""
    from agents.loading import load as _load

    return _load(run, **options)
