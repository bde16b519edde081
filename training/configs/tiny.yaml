# Tiny run for tests and smoke checks: 2-second episodes, 4 formations x 3 followers,
# 384 timesteps per rollout. `formation train --config training/configs/tiny.yaml`
name: tiny
seed: 0
env:
  scenario: default
  scenario_overrides: {sim.duration: 2.0}
  action_mode: residual
  controller: ppc
  num_envs: 4
  seed: 1000000
normalize: {reward: true}
ppo:
  n_steps: 32          # per sub-env: rollout = 4 x 3 x 32 = 384 timesteps
  batch_size: 128
  n_epochs: 2
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
policy:
  net_arch: {pi: [32, 32], vf: [32, 32]}
  activation_fn: tanh
  log_std_init: -1.0
  ortho_init: true
  zero_init_action_mean: true
train:
  total_timesteps: 1536
  checkpoint_every: 384
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
