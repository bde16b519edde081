"""Episode overrides (formation_env.scenario.episode_config, FormationSim.set_episode_overrides):
fields that only the sampling at reset reads, changed between episodes (a curriculum)."""

from __future__ import annotations

import numpy as np
import pytest

from formation_env.core import FormationSim
from formation_env.presets import get_preset
from formation_env.scenario import EPISODE_FIELDS, episode_config

SEEDS = [11, 12]


def _sim() -> FormationSim:
    return FormationSim(get_preset("obstacles-simultaneous"), batch_size=2, controller="ppc")


def _obstacles(sim: FormationSim) -> np.ndarray:
    sim.reset(SEEDS)
    return sim.state.episode.obstacles.copy()  # (B, K, 3): x, y, radius


def test_a_stagger_moves_the_later_obstacle_and_an_empty_override_restores_the_task():
    sim = _sim()
    task = _obstacles(sim)
    sim.set_episode_overrides({"obstacles.stagger": 6.0})
    staggered = _obstacles(sim)
    # obstacle k sits where its follower's slot is at the drawn time + stagger * k
    np.testing.assert_array_equal(staggered[:, 0], task[:, 0])
    assert np.all(np.hypot(*(staggered[:, 1, :2] - task[:, 1, :2]).T) > 1.0)
    sim.set_episode_overrides({})
    np.testing.assert_array_equal(_obstacles(sim), task)  # bit for bit the task's episodes
    assert sim.episode_config is sim.config


def test_running_episodes_go_on_and_the_step_reads_the_task_configuration():
    a, b = _sim(), _sim()
    a.reset(SEEDS), b.reset(SEEDS)
    b.set_episode_overrides({"obstacles.stagger": 6.0, "obstacles.lateral_offset": 0.5})
    zero = np.zeros((2, a.num_followers, 2))
    for _ in range(5):
        out_a, out_b = a.step(zero), b.step(zero)
    np.testing.assert_array_equal(out_a.observation, out_b.observation)
    np.testing.assert_array_equal(out_a.reward, out_b.reward)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"sim.duration": 3.0}, "'sim.duration' is not read by the sampling alone"),
        ({"obstacles.radius": 0.4}, "obstacles.stagger"),  # the allowed ones are listed
        ({"obstacles.stagger": -1.0}, "obstacles.stagger"),
        ({"obstacles.encounter_time": (9.0, 3.0)}, "obstacles.encounter_time"),
        ([("obstacles.stagger", 1.0)], "must be a mapping"),
    ],
)
def test_bad_overrides_name_the_field_and_change_nothing(overrides, message):
    sim = _sim()
    sim.set_episode_overrides({"obstacles.stagger": 2.0})
    before = sim.episode_config
    with pytest.raises(ValueError, match=message):
        sim.set_episode_overrides(overrides)
    assert sim.episode_config is before


def test_every_episode_field_is_a_configuration_field():
    cfg = get_preset("obstacles-simultaneous")
    for name in EPISODE_FIELDS:
        section, field = name.split(".")
        value = getattr(getattr(cfg, section), field)
        assert episode_config(cfg, {name: value}) == cfg
