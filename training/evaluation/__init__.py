"""Evaluation: ``formation eval`` and what it reads and writes. Policies by name or file
(:mod:`~training.evaluation.policies`: controllers, SB3 models, offset and integral-loop
rungs, BenchMARL exports, residuals on a base), episodes and their per-episode rows,
statistics and intervals, result documents, tables and figures of one episode.
"""
