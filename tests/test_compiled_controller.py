"""A second compiled inner controller, built from the public compiled layer alone.

This is the recipe for a controller with a fused env step (docs/architecture.md): its
numpy ``step`` on the :class:`~formation_env.sensing.Sensing` record, the same law as a
compiled tick on the sensing buffers (named by the layout constants of
``formation_env.compiled.sensing``), and an env step written with the pieces of
``formation_env.compiled.env_step``. Nothing private of the simulator is imported. The
test holds the fused episode to the tick-by-tick numpy one.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pytest
from conftest import short

from formation_env.compiled import jit
from formation_env.compiled.env_step import (
    command_into,
    env_step_record,
    group_size,
    reference_into,
    sense_into,
)
from formation_env.compiled.jit import JIT_OPTIONS, njit, wrap
from formation_env.compiled.physics import advance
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


@njit(**JIT_OPTIONS)
def example_env_step(lo: int, hi: int, args_tuple: Any, state_tuple: Any) -> None:
    """The env step of the recipe in compiled.env_step's docstring, with example_tick; the
    records arrive as plain tuples and are rebuilt by name."""
    args = env_step_record(args_tuple)
    state = ExampleState(*state_tuple)
    group = group_size(args.inner.shape[1])
    for g_lo in range(lo, hi, group):
        g_hi = min(hi, g_lo + group)
        for k in range(args.n_ticks):
            if k == 0:
                reference_into(g_lo, g_hi, k, args.n_ticks, args.dt, args.reference, args.prev)
                example_tick(g_lo, g_hi, args.dt, args.prev, state, args.inner)
            else:
                # the tick reads no neighbours: skip them (the final record has them)
                sense_into(g_lo, g_hi, args.robot, args.sense, args.held, args.cur, False)
                reference_into(g_lo, g_hi, k, args.n_ticks, args.dt, args.reference, args.cur)
                example_tick(g_lo, g_hi, args.dt, args.cur, state, args.inner)
            command_into(
                g_lo,
                g_hi,
                args.residual,
                args.inner,
                args.command,
                args.saturate,
                args.tau_max,
                (k + 1) / args.n_ticks,
            )
            advance(g_lo, g_hi, args.block, args.physics, args.command)
        sense_into(g_lo, g_hi, args.robot, args.sense, args.held, args.cur, True)
        reference_into(g_lo, g_hi, args.n_ticks, args.n_ticks, args.dt, args.reference, args.cur)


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
        return example_env_step, ExampleState(self.gains, np.array(self.integral, order="C"))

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
