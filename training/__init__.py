"""Evaluation, comparison and stable-baselines3 training for formation_env."""
