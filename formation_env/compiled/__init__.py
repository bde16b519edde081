"""The compiled layer: numba kernels of the simulator, by domain, and the pieces a compiled
inner controller builds its env step from.

Every kernel here mirrors a numpy reference path of the simulator (the same formulas in the
same order of operations; parity tests hold each pair together) and computes one
environment at a time, so results never depend on batch size or threads. This package
imports neither the simulator core nor any controller.

Modules (each: records as ``typing.NamedTuple`` of arrays, compiled functions, and the
Python builders of the records):

- :mod:`~formation_env.compiled.jit`: ``AVAILABLE``, ``njit`` with ``JIT_OPTIONS``, scalar
  ``wrap``/``clip``, ``contiguous``, ``run_split``/``run_runs`` (thread splitting, over
  the batch or over the runs of an active mask, ``active_ranges``);
- :mod:`~formation_env.compiled.leader`: the root leader's ``leader_velocity(b, t, LeaderArrays)``;
- :mod:`~formation_env.compiled.dynamics`: eq. (1)-(2) and RK4 of one robot;
- :mod:`~formation_env.compiled.faults`: eq. (3)-(4) per wheel (``wheel_fault``,
  ``fault_state``);
- :mod:`~formation_env.compiled.events`: collisions, clearance, lambda_2;
- :mod:`~formation_env.compiled.formation`: the desired shape (``FormationArrays``);
- :mod:`~formation_env.compiled.geometry`: the true distance and bearing and the wrapped
  poses the step's infos report;
- :mod:`~formation_env.compiled.physics`: ``advance(lo, hi, n_sub, PhysicsArgs, command)``,
  the physics sub-steps under a held command;
- :mod:`~formation_env.compiled.sensing`: ``sense_block`` into ``SensingBuffers`` (their
  layout: the ``FLOAT_*``, ``FLAG_*``, ``OBSTACLE_*``, ``NEIGHBOR_*`` constants) and the
  ``record`` view of them as a :class:`~formation_env.sensing.Sensing`;
- :mod:`~formation_env.compiled.observation`: the observation's base layout;
- :mod:`~formation_env.compiled.env_step`: ``EnvStepArgs``, the pieces of a fused env
  step (``sense_into``, ``reference_into``, ``command_into``, ``group_size``), the one
  env-step loop (``env_step_loop``), ``register_tick`` and ``run``.

A compiled inner controller needs: its tick as an ``njit(**JIT_OPTIONS)`` function reading
``SensingBuffers`` (by the layout constants) and its own state record (a NamedTuple), and
one line, ``ENV_STEP = register_tick(StateClass, tick)``: the engine compiles its loop with
that tick. See ``baselines/ppc_kernel.py`` and ``tests/env/test_compiled_controller.py``.
"""

from formation_env.compiled.jit import AVAILABLE

__all__ = ["AVAILABLE"]
