# Residual-torque PPO on the task obstacles-simultaneous (no robot-robot collision), made fair: the same relative
# reward as the reference runs, the residual ramped over the env step, the PPC's own
# state in the observation. tau = tau_PPC + 0.2 tau_max a.
#   formation train --config training/configs/suite/res_obstacles_simultaneous.yaml --out runs/suite/res_obstacles_simultaneous-s0 --seed 0
name: res_obstacles_simultaneous
seed: 0
env:
  scenario: obstacles-simultaneous
  scenario_overrides:
    action.residual_hold: linear
    observation.neighbors: true
    observation.controller_state: true
    reward.relative: true
    reward.distance_scale: 0.03
    reward.bearing_scale: 1.0
    reward.w_smooth: 2.0
    reward.w_cost: 10.0            # per violated constraint and follower step
    termination.on_collision: false
  action_mode: residual
  controller: ppc
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
ppo:
  n_steps: 128                # rollout = 64 x F x 128 follower-steps
  batch_size: 4096
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
policy:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -1.5          # exploration std 0.22 of the action range
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is the inner controller exactly
train:
  total_timesteps: 4915200    # ~10-15 min on the 2 cores (docs/results.md has each run's wall time)
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
