# The baseline ladder of the task suite: the non-learned policies every task is evaluated
# with beside the learned runs (`python -m training.suite evaluate`; training/suite/ladder.py).
#   - the PPC and its registered variants (every name of formation_env.registry.controller_names()
#     matching one of `controllers`, fnmatch patterns: entry-point plugins included), zero action;
#   - the PPC with the constant reference offset of the joint search (`offset`) and with
#     the integral loop on the reference (`pi-loop`), each calibrated on training seeds by
#     `formation calibrate` into training/models/ladder_<kind>_<task>.json when missing,
#     in the interface of the task's reference-shaping config (rate limits; the pi-loop
#     also its offset band, with the increment command).
# Budgets: candidates evaluated (at least the coarse grid's: offset 360, pi-loop 80), each on
# `episodes` training episodes; objective: auto (success rate, then slot error, when the
# evaluation rows have them; else collisions, connectivity, funnel violations, distance
# error) or score; max_torque_ratio (optional) penalises torque variation above R x the
# PPC's on the same training episodes.
tasks: all          # every task of formation_env.tasks.TASKS, or a list of names
controllers: ["ppc*"]
# max_torque_ratio 1.1: the learned policies' target allows at most 1.1x the PPC's torque
# variation, so the baselines are held to it too (a high-gain loop buys accuracy with it).
calibrated:
  offset: {budget: 420, episodes: 16, objective: auto, max_torque_ratio: 1.1}
  pi-loop: {budget: 120, episodes: 16, objective: auto, max_torque_ratio: 1.1}
# The ceiling (training/suite/planner.py, privileged: it sees the whole simulator), on the tasks
# where coordination decides; its search starts at the task's calibrated offset rung (a
# candidate of every replan) in that rung's interface; ~40 s per episode on 2 cores.
# On `large` it tracks with `ppc-deep` (the strongest rung there; the PPC's own chains
# collide in every episode) and starts from no offset (`large`'s offset rung is calibrated
# for the PPC and collides in every episode): ~150 s per episode.
planner:
  tasks: [faults-heavy, obstacle-behind, obstacles-simultaneous, large]
  seed_rung: offset
  settings: {}
  per_task:
    large: {seed_rung: null, settings: {controller: ppc-deep}}
