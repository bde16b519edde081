# A curriculum from staggered to simultaneous encounters on obstacles-simultaneous:
# lagc_obstacles_simultaneous with one change, the curriculum section. The second obstacle
# is met 8 s after the first for the first 20 % of the budget (one follower avoids at a
# time, as the method's pairwise protection expects), 4 s and 2 s later in the next two
# fifths, and at the task's own times (both at once, where the swings collide) for the
# last 40 %. Evaluated on the task only (training.learning.curriculum; the sidecar holds the task).
#   python -m training.suite run --out runs/suite --only lagc_cur_
name: lagc_cur_obstacles_simultaneous
seed: 0
env:
  scenario: obstacles-simultaneous
  scenario_overrides:
    action.reference_distance_rate: 0.1  # the base's interface
    observation.neighbors: true      # the nearest other robots (only tree edges are
    observation.controller_state: true #   protected by the funnels)
    reward.w_track: 0.0
    reward.w_slot: 1.0             # exp(-(slot error / 1 m)^2): 1 m is the success bound
    reward.slot_scale: 1.0
    reward.w_smooth: 2.0
    reward.w_cost: 0.0             # priced by the multiplier, through the cost critic
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  base_policy: training/models/ladder_offset_obstacles_simultaneous.json
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
constraint:
  lagrangian: true
  cost_limit: 0.0            # violation-steps per follower-episode: none allowed
  multiplier_init: 100.0     # where lag_obstacle_behind's price had risen to by mid-run
  multiplier_lr: 5.0
  multiplier_max: 500.0
  cost_critic: true          # the price enters through a cost critic's advantages
  cost_critic_lr: 1.0e-3
  cost_critic_epochs: 5
curriculum:                  # from staggered to simultaneous encounters
  stages:
    - {until: 0.2, overrides: {obstacles.stagger: 8.0}}   # one avoidance at a time
    - {until: 0.4, overrides: {obstacles.stagger: 4.0}}
    - {until: 0.6, overrides: {obstacles.stagger: 2.0}}   # then the task's own (0 s)
ppo:
  n_steps: 128                # rollout = 64 x F x 128 follower-steps
  batch_size: 4096
  n_epochs: 5
  learning_rate: 1.0e-4      # small steps: the start is already the best rung
  gamma: 0.995                # the manoeuvre starts ~10 s (200 steps) before the encounters
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.01
policy:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -3.0          # white noise of std 0.05 of the action range, smoothed by the
                              #   reference lag (0.5 s): exploration that keeps the rung safe
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is the base offset exactly
train:
  total_timesteps: 3932160
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
