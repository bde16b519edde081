# PPO-Lagrangian on obstacle-behind: base_obstacle_behind (a residual on the joint-search
# offset rung) with the constant cost weight replaced by a learned price (training/learning/lagrangian.py).
# With reward.w_cost 10 fixed, three of five seeds learned to graze the obstacle: a graze of a
# few steps costs less reward than the slot error it saves. Here the price starts at the same
# 10 per violation-step and rises by 2 x (mean violation-steps per follower-episode) after every
# rollout in which episodes end, for as long as any episode violates a constraint (limit 0).
#   formation train --config training/configs/suite/lag_obstacle_behind.yaml --out runs/suite/lag_obstacle_behind-s0 --seed 0
name: lag_obstacle_behind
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
    reward.w_cost: 0.0             # priced by the multiplier (constraint:)
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  base_policy: training/models/ladder_offset_obstacle_behind.json
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
constraint:
  lagrangian: true
  cost_limit: 0.0            # violation-steps per follower-episode: none allowed
  multiplier_init: 10.0      # the base config's fixed weight
  multiplier_lr: 2.0
  multiplier_max: 500.0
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
