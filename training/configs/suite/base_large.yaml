# A learned policy on the strongest rung of large (16 followers, two chains of 8), in the
# interface of its ceiling: the action is the commanded reference offset (distance,
# bearing) of each follower, tracked by ppc-deep, so the fresh policy (zero-initialised
# action mean, no base policy) IS ppc-deep, the best rung there (slot RMS 1.42 m, robot
# collisions in 17/32 test episodes). The ceiling plans offsets in this same interface and
# halves the slot error (training/configs/suite/ladder.yaml). A torque residual on ppc-deep
# (+-0.2 tau_max) was tried first and stayed at ppc-deep to three digits after 3M
# follower-steps. The reward is relative to ppc-deep alone on the same seed (its large
# torque variation cancels out of the advantage), the slot term at the task's 0.25 m
# success bound, costs per violated constraint and follower-step.
#   formation train --config training/configs/suite/base_large.yaml --out runs/suite/base_large-s0 --seed 0
name: base_large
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
    reward.w_cost: 10.0            # per violated constraint and follower step
    termination.on_collision: false
  action_mode: reference
  controller: ppc-deep
  num_envs: 32
  seed: 1000000
normalize: {reward: true}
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
  total_timesteps: 3932160
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
