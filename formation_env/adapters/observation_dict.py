"""Dict observations (``observation_format="dict"``) of the PettingZoo and Gymnasium
adapters: the flat observation cut into the named groups of
:func:`formation_env.observation_names.observation_groups`.

A follower's flat observation (obs,) becomes ``{group: (n_group,)}``; the centralised
Gymnasium observation (F * obs,) becomes ``{group: (F, n_group)}`` (row k = follower k).
Every value is a float32 copy of the flat observation's slice (bit for bit), and the space
is a ``gymnasium.spaces.Dict`` of Boxes whose bounds are the same slices of the flat
Box's bounds, in layout order (``sort_keys=False``: ``gymnasium.spaces.flatten`` of a
follower's dict is its flat observation).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces


def dict_space(box: spaces.Box, groups: Mapping[str, slice]) -> spaces.Dict:
    """The Dict space of ``box`` (shape (..., obs), the last axis the features) cut into
    ``groups`` (group -> slice of the last axis): one Box (..., n_group) per group with
    ``box``'s dtype and the bounds ``box.low[..., s]``, ``box.high[..., s]``."""
    # a sequence of pairs keeps the groups' order in every gymnasium (a mapping is sorted
    # by key before 1.3, and 1.3+ needs sort_keys=False, which older versions take for a
    # space named "sort_keys")
    return spaces.Dict(
        [
            (name, spaces.Box(box.low[..., s], box.high[..., s], dtype=box.dtype))  # type: ignore[arg-type]
            for name, s in groups.items()
        ]
    )


def dict_observation(obs: np.ndarray, groups: Mapping[str, slice]) -> dict[str, np.ndarray]:
    """``obs`` (..., obs) cut into ``groups``: ``{group: copy of obs[..., s]}``, each
    value contiguous and sharing memory with nothing else."""
    return {name: np.array(obs[..., s]) for name, s in groups.items()}


__all__ = ["dict_observation", "dict_space"]
