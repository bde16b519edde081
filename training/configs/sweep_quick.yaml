# A small sweep for a first run and the tests' shape: 3 policies x 2 scenarios, 8 episodes
# each in cells of 4 (12 Ray tasks), 5-second episodes. About 15 s on 2 cores (Ray start included).
#   formation sweep --config training/configs/sweep_quick.yaml --out sweeps/quick
name: quick
batch_size: null          # all episodes of a cell in one batch (results do not depend on it)
cpus_per_task: 1
grid:
  policies: [ppc, classical, zero]
  scenarios: [default, obstacles]
  overrides:
    short: {sim.duration: 5.0}
  seed: 0
  episodes: 8
  episodes_per_cell: 4
