"""Third-party RL libraries take the envs unchanged (the ``integrations`` extra; each test
skips when its library is not installed).

- TorchRL: ``PettingZooWrapper`` over the parallel env passes ``check_env_specs`` and
  rolls out, at both info levels, with the infos as tensors. It builds its info specs from
  the reset's infos, so the env is built with ``episode_statistics=False`` (no
  ``"episode"`` dict at episode ends; docs/infos.md).
- Gymnasium's vector wrappers over the batched vector env:
  tests/env/test_vector_autoreset.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHORT

import formation_env


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
@pytest.mark.parametrize("level", ["full", "minimal"])
def test_torchrl_pettingzoo_wrapper(level):
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    par = formation_env.parallel_env(
        "obstacles",
        controller="ppc",
        info_level=level,
        episode_statistics=False,
        **{**SHORT, "sim.duration": 1.0},
    )  # 20-step episodes
    env = PettingZooWrapper(env=par, use_mask=False, seed=0)
    check_env_specs(env)
    td = env.rollout(45, break_when_any_done=False)  # two episode ends, auto-reset between
    assert td.batch_size == torch.Size([45])
    group = td["next", "follower"]
    assert group["observation"].shape == (45, 3, par.sim.obs_size)
    info = group["info"]
    keys = formation_env.adapters.info.info_keys(level)
    assert set(info.keys()) == set(keys)
    assert torch.isfinite(info["distance_error"]).all()
    assert int(td["next", "done"].sum()) == 2
    if level == "full":
        assert info["pose"].shape == (45, 3, 3)
        np.testing.assert_array_equal(info["leader"][0].numpy(), par.config.formation.parents)


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
def test_torchrl_pettingzoo_wrapper_on_the_aec_env():
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    aec = formation_env.env("default", controller=None, episode_statistics=False, **SHORT)
    env = PettingZooWrapper(env=aec, use_mask=True, seed=0)
    check_env_specs(env)
    td = env.rollout(6)  # AEC: one group per agent, one agent acting per step
    obs = td["next", "follower_0", "observation"]
    assert obs.shape[0] == 6 and obs.shape[-1] == aec.observation_space("follower_0").shape[0]
    assert td["next", "follower_0", "info", "cost"].shape[0] == 6
