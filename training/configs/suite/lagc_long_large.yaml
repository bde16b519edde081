# lagc_large with four times the budget (15.7 M follower-steps, about 20 min a run two at a
# time on this 2-core machine), nothing else changed: on the validation seeds lagc_large
# had fewer robot-collision episodes than base_large in every seed (3-7 of 16 against
# 6-12) at a lower slot error (1.15-1.32 m against 1.34-1.71 m); this asks whether the
# same learner keeps improving with more samples.
#   python -m training.suite run --out runs/suite --only lagc_long_large
name: lagc_long_large
seed: 0
env:
  scenario: large
  scenario_overrides:
    observation.neighbors: true      # the nearest other robots: the chains collide
    observation.controller_state: true
    reward.relative: true
    reward.w_track: 0.0
    reward.w_slot: 1.0             # exp(-(slot error / 0.25 m)^2): the success bound
    reward.slot_scale: 0.25
    reward.w_smooth: 0.05
    reward.w_cost: 0.0             # priced by the multiplier, through the cost critic
    termination.on_collision: false
  action_mode: reference
  controller: ppc-deep
  num_envs: 32
  seed: 1000000
normalize: {reward: true}
constraint:
  lagrangian: true
  cost_limit: 0.0            # violation-steps per follower-episode: none allowed
  multiplier_init: 100.0
  multiplier_lr: 5.0
  multiplier_max: 500.0
  cost_critic: true          # the price enters through a cost critic's advantages
  cost_critic_lr: 1.0e-3
  cost_critic_epochs: 5
ppo:
  n_steps: 128                # rollout = 32 x 16 x 128 follower-steps
  batch_size: 4096
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.02
policy:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0          # std 0.14 of the offset range, smoothed by the reference lag
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is ppc-deep exactly
train:
  total_timesteps: 15728640
  checkpoint_every: 3932160
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
