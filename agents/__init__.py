"""Residual reinforcement-learning agents on top of the baselines."""
