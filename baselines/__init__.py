"""Reference methods of Lee & Cochran (1997) and the one evaluation harness.

Imports ``orbit_env`` only: never ``agents``, torch or stable-baselines3.
"""
