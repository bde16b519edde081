"""formation_env beside VMAS: robot-seconds simulated per wall second, same run.

    formation bench --only vmas      (in the report of a run)
    python -m training.benchmarks.vmas_compare [--quick] [--followers 3|16] [--threads N|all]
        [--json FILE]

Needs the optional ``vmas`` extra (``pip install -e ".[vmas]" -c .ci/constraints.txt``);
without it the script says so and measures nothing. Not part of the test run.

Both simulators step the same number of robots at the same physics step on the CPU:

- **ours, physics alone**: ``FormationSim`` in torque mode with zero torques, no inner
  controller (per env step of 50 ms: 10 RK4 sub-steps of 5 ms of the 5-state dynamic
  model (1)-(2) with faults and disturbance, the kinematic leader, collision,
  clearance and connectivity checks at every sub-step, then sensing, observation and
  reward once);
- **ours, physics + PPC**: the same with the paper's PPC as inner loop (residual mode,
  zero residual; sensing and the controller at every 10 ms tick);
- **VMAS**: ``vmas.make_env`` of a scenario with the same number of agents, all with
  VMAS's ``DiffDrive`` dynamics (``integration="rk4"``), colliding, world step
  ``dt`` = 5 ms, one sub-step, no resets; one ``env.step`` per 5 ms. VMAS's differential
  drive computes the displacement of one RK4 step of the kinematic unicycle and turns it
  into a force and a torque; the world then integrates every entity with semi-implicit
  Euler (plus drag and pairwise collision forces). So VMAS integrates a 3-state
  kinematic model with one RK4 stage set per step; we integrate a 5-state dynamic model
  with RK4.

Robots: F followers + the leader for us (F + 1 robots, the leader kinematic), F + 1 VMAS
agents. Episodes do not end on collisions (VMAS's do not either) and no episode ends
inside a timed round. A rate counts every robot: robot-seconds = batch * (F + 1) *
simulated seconds. Each configuration is measured in alternating rounds (ours, VMAS,
ours, VMAS, ...) after a warm-up (compiled kernels loaded, first steps taken); the best
round counts.

Threads: one for both by default (``--threads N`` sets torch's intra-op threads and our
kernel threads alike; ``all``: each library's default, every core). On this shared
2-core machine two torch threads made VMAS slower, not faster: an elementwise op on 4096
values took ~5 ms instead of ~20 us when the second core was busy.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from training.benchmarks.common import log, script_main
from training.benchmarks.repeats import spread

BATCHES = (1, 64, 4096)
PHYSICS_DT = 0.005


def _vmas_scenario(n_agents: int):
    """A VMAS scenario of ``n_agents`` colliding differential-drive agents."""
    import torch
    from vmas.simulator.core import Agent, World
    from vmas.simulator.dynamics.diff_drive import DiffDrive
    from vmas.simulator.scenario import BaseScenario

    class DiffDriveRobots(BaseScenario):
        def make_world(self, batch_dim: int, device: torch.device, **kwargs: Any) -> World:
            world = World(batch_dim, device, dt=PHYSICS_DT, substeps=1)
            for i in range(n_agents):
                world.add_agent(
                    Agent(
                        name=f"robot_{i}",
                        collide=True,
                        u_range=[1.0, 1.0],
                        dynamics=DiffDrive(world, integration="rk4"),
                    )
                )
            return world

        def reset_world_at(self, env_index: int | None = None) -> None:
            for i, agent in enumerate(self.world.agents):  # a row 3 m apart, heading +x
                pos = torch.tensor([3.0 * i, 0.0], device=self.world.device)
                if env_index is None:
                    agent.set_pos(pos.expand(self.world.batch_dim, 2).clone(), batch_index=None)
                else:
                    agent.set_pos(pos, batch_index=env_index)

        def observation(self, agent: Agent) -> torch.Tensor:
            return torch.cat([agent.state.pos, agent.state.vel], dim=-1)

        def reward(self, agent: Agent) -> torch.Tensor:
            return torch.zeros(self.world.batch_dim, device=self.world.device)

    return DiffDriveRobots()


def _time_vmas(env: Any, actions: list, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return time.perf_counter() - t0


def _time_ours(sim: Any, steps: int) -> float:
    action = np.zeros((sim.batch_size, sim.num_followers, 2))
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(action)
    return time.perf_counter() - t0


def _ours(preset: str, batch: int, ppc: bool) -> Any:
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    # episodes run through collisions, as VMAS's do (the large preset's deep chains collide)
    cfg = get_preset(
        preset, **{"termination.on_collision": False, **({} if ppc else {"action.mode": "torque"})}
    )
    sim = FormationSim(cfg, batch_size=batch, controller="ppc" if ppc else None)
    sim.reset(np.arange(batch))
    return sim


def run(quick: bool = False, followers: int = 3, threads: int | None = 1) -> dict[str, Any]:
    """Rates of both simulators at each batch size (see the module doc); ``threads``:
    torch's and our kernels' threads (None: their defaults)."""
    try:
        import torch
        import vmas  # noqa: F401
    except ImportError:
        return {
            "available": False,
            "note": "vmas not installed (optional extra `vmas`; never required)",
        }
    from formation_env.compiled import jit

    saved = torch.get_num_threads(), jit.THREADS
    if threads is not None:
        torch.set_num_threads(threads)
        jit.THREADS = threads  # read by jit.run_split at each call
    try:
        return _run(quick, followers)
    finally:
        torch.set_num_threads(saved[0])
        jit.THREADS = saved[1]


def _run(quick: bool, followers: int) -> dict[str, Any]:
    import torch
    import vmas

    from formation_env.compiled import jit

    preset = {3: "default", 16: "large"}[followers]
    robots = followers + 1
    if jit.AVAILABLE:
        from formation_env.warmup import warm_up

        warm_up()
    budget = 0.4 if quick else 1.5  # seconds per round and simulator
    rounds = 2 if quick else 3
    rows = []
    for b in BATCHES:
        env = vmas.make_env(
            _vmas_scenario(robots), num_envs=b, device="cpu", continuous_actions=True, seed=0
        )
        env.reset()
        actions = [torch.full((b, 2), 0.5) for _ in range(robots)]
        sims = {"physics": _ours(preset, b, ppc=False), "ppc": _ours(preset, b, ppc=True)}
        # warm-up, then a step count that fills about one round (no episode ends inside)
        per_vmas = _time_vmas(env, actions, 3) / 3
        per = {k: _time_ours(s, 2) / 2 for k, s in sims.items()}
        n_vmas = max(3, int(budget / max(per_vmas, 1e-6)))
        n_ours = {k: max(2, min(int(budget / max(v, 1e-6)), 200)) for k, v in per.items()}
        best = {"vmas": 0.0, "physics": 0.0, "ppc": 0.0}
        env_dt = sims["physics"].config.sim.env_dt
        for _ in range(rounds):
            for kind, sim in sims.items():
                sim.reset(np.arange(b))
                wall = _time_ours(sim, n_ours[kind])
                best[kind] = max(best[kind], b * robots * env_dt * n_ours[kind] / wall)
            wall = _time_vmas(env, actions, n_vmas)
            best["vmas"] = max(best["vmas"], b * robots * PHYSICS_DT * n_vmas / wall)
        row = {
            "batch": b,
            "robots": robots,
            "ours_physics_robot_s_per_s": best["physics"],
            "ours_ppc_robot_s_per_s": best["ppc"],
            "vmas_robot_s_per_s": best["vmas"],
            "physics_over_vmas": best["physics"] / best["vmas"],
            "ppc_over_vmas": best["ppc"] / best["vmas"],
        }
        rows.append(row)
        log(
            f"  vmas_compare B={b}: "
            + ", ".join(f"{k}={v:.3g}" for k, v in row.items() if isinstance(v, float))
        )
        del env, sims
    return {
        "available": True,
        "vmas": getattr(vmas, "__version__", "?"),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "kernel_threads": jit.THREADS if jit.AVAILABLE else None,
        "fast_path": bool(jit.AVAILABLE),
        "followers": followers,
        "preset": preset,
        "physics_dt": PHYSICS_DT,
        "rows": rows,
    }


def target_rows(res: dict[str, Any]) -> list[list[Any]]:
    """Rows of the targets table: physics alone >= 2x VMAS at every batch size."""
    if not res.get("available"):
        return []
    worst = min(r["physics_over_vmas"] for r in res["rows"])
    return [["physics alone over VMAS (worst of B = 1, 64, 4096)", worst, ">= 2", worst >= 2.0]]


def markdown(res: dict[str, Any]) -> str:
    if not res.get("available"):
        return f"VMAS: {res.get('note')}\n"
    head = (
        f"### Beside VMAS {res['vmas']} (CPU, dt = {res['physics_dt'] * 1e3:g} ms, "
        f"{res['followers']} followers + leader = {res['rows'][0]['robots']} robots; "
        f"torch {res['torch']}, torch threads {res['torch_threads']}, kernel threads "
        f"{res['kernel_threads']})"
    )
    lines = [
        head,
        "",
        "Robot-seconds simulated per wall second (best of alternating rounds).",
        "",
        "| B | ours: physics | ours: physics + PPC | VMAS | physics / VMAS "
        "| physics + PPC / VMAS |",
        "|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        cells = [
            spread(r, k, f)
            for k, f in (
                ("ours_physics_robot_s_per_s", ".3g"),
                ("ours_ppc_robot_s_per_s", ".3g"),
                ("vmas_robot_s_per_s", ".3g"),
                ("physics_over_vmas", ".2f"),
                ("ppc_over_vmas", ".2f"),
            )
        ]
        lines.append(f"| {r['batch']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--followers", type=int, choices=(3, 16), default=3)
    p.add_argument(
        "--threads",
        default="1",
        help="torch and kernel threads: a number (default 1) or 'all' (library defaults)",
    )


def _run_kwargs(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    threads = None if args.threads == "all" else int(args.threads)
    if threads is not None and threads < 1:
        p.error(f"--threads must be >= 1 or 'all'; got {args.threads}")
    return {"followers": args.followers, "threads": threads}


def main(argv: list[str] | None = None) -> int:
    return script_main(__doc__, run, markdown, argv, _add_arguments, _run_kwargs)


if __name__ == "__main__":
    sys.exit(main())
