"""Learning: ``formation train`` (SB3 PPO and its run configs, callbacks, checkpoints and
resumption, PPO-Lagrangian with a cost critic, the episode curriculum), the RLlib backend,
the BenchMARL route (``python -m training.learning.marl``) and learning curves.
"""
