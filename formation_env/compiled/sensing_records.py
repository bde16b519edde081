"""The records of the compiled sensing (:mod:`formation_env.compiled.sensing`): what
:func:`~formation_env.compiled.sensing.sense_block` reads of the scenario and of the held
measurement, and the buffers it writes (layouts: the ``FLOAT_*``, ``FLAG_*``,
``OBSTACLE_*`` and ``NEIGHBOR_*`` indices of that module)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class SenseArgs(NamedTuple):
    """The sensing's scenario inputs (:func:`sense_block`): params (N_PARAM,), formation,
    parents (F,) int64, obstacles (B, K, 3), episode seeds and physics ticks (B,) int64."""

    params: np.ndarray
    formation: np.ndarray
    parents: np.ndarray
    obstacles: np.ndarray
    seeds: np.ndarray
    ticks: np.ndarray


class HeldArrays(NamedTuple):
    """The held measurement (B, F): the last in-range relative pose [m, rad, rad]."""

    distance: np.ndarray
    bearing: np.ndarray
    heading_diff: np.ndarray


class SensingBuffers(NamedTuple):
    """The output buffers of :func:`sense_block` (layouts in the module docstring)."""

    floats: np.ndarray  # (NUM_FLOAT, B, F) float64, FLOAT_*
    flags: np.ndarray  # (NUM_FLAG, B, F) bool, FLAG_*
    obstacles: np.ndarray  # (NUM_OBSTACLE, B, F, K) float64, OBSTACLE_*
    obstacle_masks: np.ndarray  # (NUM_OBSTACLE_MASK, B, F, K) bool, OBSTACLE_MASK*
    neighbors: np.ndarray  # (NUM_NEIGHBOR, B, F, Kn) float64, NEIGHBOR_*
    neighbor_mask: np.ndarray  # (B, F, Kn) bool


__all__ = ["HeldArrays", "SenseArgs", "SensingBuffers"]
