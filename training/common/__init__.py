"""Shared helpers of the training tools: errors (one-line user errors), JSON and atomic
file writing, provenance (the git commit), run locks, interrupts, formatting, figure style
and run-config differences.
"""
