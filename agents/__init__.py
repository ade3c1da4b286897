"""Learning agents (PPO with stable-baselines3). Every torch / SB3 import of the project lives here."""
