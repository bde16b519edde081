# Reference controllers x scenarios x fault levels x 32 seeds, in cells of 8 episodes
# (2 x 2 x 2 x 4 = 32 Ray tasks, full-length episodes). The sweep of docs/scaleout.md's
# speed-up measurement.
#   formation sweep --config training/configs/sweep_faults.yaml                 # local Ray
#   ray start --head --num-cpus 2 && formation sweep --config ... --address auto # a cluster
name: faults
batch_size: null
cpus_per_task: 1
grid:
  policies: [ppc, classical]
  scenarios: [default, faults-heavy]
  overrides:
    preset: {}                                   # the scenario's own fault model
    weak-wheels:                                 # random faults, effectiveness 0.2-0.6
      faults.kind: random
      faults.effectiveness_floor: 0.2
      faults.effectiveness_ceiling: 0.6
  seed: 0
  episodes: 32
  episodes_per_cell: 8
