# lagc_obstacle_behind with one change: the residual sits on the task's integral loop rung
# (training/models/ladder_pi_loop_obstacle_behind.json) instead of its constant-offset rung. The
# loop has the lowest slot error of every non-privileged rung on this task but collides
# (robots, and on obstacles-simultaneous obstacles too); the offset rung is safe but far
# from the slots. The cost critic removed obstacle grazing on top of the offset rung; here
# it is asked to remove the loop's collisions while the loop keeps the slot error low.
# The loop's interface (increment command, offset band) comes with its policy file; every
# other setting is lagc_obstacle_behind's, unchanged. Chosen before any result of it was seen.
#   python -m training.suite run --out runs/suite --only lagc_loop_
name: lagc_loop_obstacle_behind
seed: 0
env:
  scenario: obstacle-behind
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
  base_policy: training/models/ladder_pi_loop_obstacle_behind.json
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
ppo:
  n_steps: 128                # rollout = 64 x F x 128 follower-steps
  batch_size: 4096
  n_epochs: 5
  learning_rate: 1.0e-4      # small steps: the start is already the best rung
  gamma: 0.995                # the manoeuvre starts ~10 s (200 steps) before the encounter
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
