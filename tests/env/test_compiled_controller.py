"""A second compiled inner controller, built from the public compiled layer alone.

This is the recipe for a controller with a fused env step (docs/architecture.md): its
numpy ``step`` on the :class:`~formation_env.sensing.Sensing` record, the same law as a
compiled tick on the sensing buffers (named by the layout constants of
``formation_env.compiled.sensing``), registered with the engine
(``formation_env.compiled.env_step.register_tick``), whose loop runs it: the mechanism of
the PPC, with no copy of the loop. Nothing private of the simulator is imported. The
test holds the fused episode to the tick-by-tick numpy one.
"""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any, NamedTuple

import numpy as np
import pytest
from conftest import short

from formation_env.compiled import jit
from formation_env.compiled.env_step import env_step_loop, register_tick
from formation_env.compiled.jit import JIT_OPTIONS, njit, wrap
from formation_env.compiled.sensing import (
    FLOAT_BEARING,
    FLOAT_DESIRED_BEARING,
    FLOAT_DESIRED_DISTANCE,
    FLOAT_DISTANCE,
    FLOAT_DISTANCE_OFFSET,
    SensingBuffers,
)
from formation_env.core import FormationSim
from formation_env.geometry import wrap_angle

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba missing or switched off")


class ExampleState(NamedTuple):
    """The controller's state as its kernels take it: gains (3,) and the integral (B, F)."""

    gains: np.ndarray
    integral: np.ndarray


@njit(**JIT_OPTIONS)
def example_tick(
    lo: int, hi: int, dt: float, buffers: SensingBuffers, state: ExampleState, torque: np.ndarray
) -> None:
    """PI on the distance error, P on the bearing error, into wheel torques [N m]."""
    fl = buffers.floats
    kp, ki, kb = state.gains[0], state.gains[1], state.gains[2]
    for b in range(lo, hi):
        for f in range(torque.shape[1]):
            e_d = fl[FLOAT_DISTANCE, b, f] - (
                fl[FLOAT_DESIRED_DISTANCE, b, f] + fl[FLOAT_DISTANCE_OFFSET, b, f]
            )
            e_p = wrap(fl[FLOAT_BEARING, b, f] - fl[FLOAT_DESIRED_BEARING, b, f])
            state.integral[b, f] += e_d * dt
            u = kp * e_d + ki * state.integral[b, f]
            r = kb * e_p
            torque[b, f, 0] = u + r
            torque[b, f, 1] = u - r


EXAMPLE_ENV_STEP = register_tick(ExampleState, example_tick)
"""The engine's env step with example_tick: the loop is the PPC's, not a copy."""


class ExampleController:
    """The InnerController protocol, with the optional compiled env step."""

    def __init__(
        self, gains: tuple[float, float, float] = (8.0, 2.0, 6.0), compiled: bool = True
    ) -> None:
        self.gains = np.array(gains)
        self.compiled = compiled
        self.integral = np.zeros((0, 0))
        self.funnel_violation = np.zeros((0, 0), dtype=bool)

    def reset(self, mask: np.ndarray, sensing: Any) -> None:
        if self.integral.shape != sensing.distance.shape:
            self.integral = np.zeros(sensing.distance.shape)
            self.funnel_violation = np.zeros(sensing.distance.shape, dtype=bool)
        self.integral[mask] = 0.0

    def step(self, sensing: Any, dt: float) -> np.ndarray:
        kp, ki, kb = self.gains
        e_d = sensing.distance - (sensing.desired_distance + sensing.distance_offset)
        e_p = wrap_angle(sensing.bearing - sensing.desired_bearing)
        self.integral = self.integral + e_d * dt
        u = kp * e_d + ki * self.integral
        r = kb * e_p
        return np.stack([u + r, u - r], axis=-1)

    def compiled_env_step(self) -> tuple[Any, ExampleState] | None:
        if not self.compiled:
            return None
        return EXAMPLE_ENV_STEP, ExampleState(self.gains, np.array(self.integral, order="C"))

    def compiled_done(self, state: ExampleState, torque: np.ndarray) -> None:
        self.integral = state.integral


@pytest.mark.parametrize("mode", ["residual", "reference"])
def test_fused_episode_of_a_second_controller_matches_its_numpy_ticks(mode: str) -> None:
    cfg = short("obstacles", **{"action.mode": mode, "sim.duration": 3.0})
    fused = FormationSim(cfg, batch_size=3, controller=ExampleController(), fast=True)
    ticks = FormationSim(cfg, batch_size=3, controller=ExampleController(compiled=False), fast=True)
    rng = np.random.default_rng(4)
    for sim in (fused, ticks):
        sim.reset([5, 6, 7])
    for k in range(cfg.sim.max_steps):
        action = rng.uniform(-1, 1, (3, 3, 2))
        a, b = fused.step(action), ticks.step(action)
        np.testing.assert_allclose(a.observation, b.observation, atol=1e-5, err_msg=str(k))
        np.testing.assert_array_equal(a.cost, b.cost)
    sa, sb = fused.require_state(), ticks.require_state()
    np.testing.assert_allclose(sa.followers, sb.followers, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(
        fused.controller.integral, ticks.controller.integral, rtol=1e-9, atol=1e-12
    )
    assert np.abs(sa.inner_torque).max() > 0.1  # the controller did act


def test_the_engine_runs_the_registered_tick_of_each_state_record() -> None:
    from baselines import ppc_kernel

    loops = [EXAMPLE_ENV_STEP, ppc_kernel.ENV_STEP]
    assert EXAMPLE_ENV_STEP is not ppc_kernel.ENV_STEP  # one compiled copy each ...
    for loop in loops:  # ... of the one loop
        assert getattr(loop, "py_func", loop).__code__.co_code == env_step_loop.__code__.co_code
    with pytest.raises(TypeError, match="NamedTuple class"):
        register_tick(dict, example_tick)
    with pytest.raises(TypeError, match="compiled function"):
        register_tick(ExampleState, "example_tick")  # type: ignore[arg-type]

    def local() -> None:
        class Local(NamedTuple):
            x: np.ndarray

        register_tick(Local, example_tick)

    with pytest.raises(TypeError, match="top level"):
        local()


PPC_STEP = """
import numpy as np
from formation_env.compiled import jit
from formation_env.core import FormationSim
from formation_env.presets import get_preset
assert jit.AVAILABLE
cfg = get_preset("default", **{"action.mode": "residual"})
sim = FormationSim(cfg, batch_size=2, controller="ppc", fast=True)
sim.reset([0, 1])
assert sim.controller.compiled_env_step() is not None
sim.step(np.zeros((2, sim.num_followers, 2)))
print("stepped")
"""


@pytest.mark.skipif(not jit.AVAILABLE, reason="needs numba")
def test_a_process_without_the_second_controller_loads_the_ppc_step() -> None:
    """Each registration caches its loop in its own index: a process that never imports
    this module (so cannot unpickle ExampleState) still loads and runs the PPC's cached
    env step. One shared index failed here with ModuleNotFoundError."""
    cfg = short("default", **{"action.mode": "residual"})
    ppc = FormationSim(cfg, batch_size=2, controller="ppc", fast=True)
    example = FormationSim(cfg, batch_size=2, controller=ExampleController(), fast=True)
    for sim in (ppc, example):  # both loops compiled (and cached) here
        assert sim.controller.compiled_env_step() is not None
        sim.reset([0, 1])
        sim.step(np.zeros((2, 3, 2)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run(
        [sys.executable, "-c", PPC_STEP], capture_output=True, text=True, env=env, timeout=600
    )
    assert out.returncode == 0 and "stepped" in out.stdout, out.stderr[-2000:]
