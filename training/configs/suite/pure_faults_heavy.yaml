# Pure PPO (torque mode, no inner loop) on the task faults-heavy: wheel torques
# tau = tau_max a from the same observations (with the nearest robots), the same reward
# scales and cost weight as the other runs; episodes run their full length.
#   formation train --config training/configs/suite/pure_faults_heavy.yaml --out runs/suite/pure_faults_heavy-s0 --seed 0
name: pure_faults_heavy
seed: 0
env:
  scenario: faults-heavy
  scenario_overrides:
    observation.neighbors: true
    # episodes run their full length, as every task is judged: with termination on
    # collision and a per-step reward that starts negative, crashing early is optimal
    termination.on_collision: false
    reward.distance_scale: 0.1
    reward.bearing_scale: 1.0
    reward.w_smooth: 10.0          # torque variation: the task allows at most 1.1x the PPC's
    reward.w_cost: 10.0            # per violated constraint and follower step
  action_mode: torque
  controller: null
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
  log_std_init: -0.5          # std 0.6 of tau_max
  ortho_init: true
  zero_init_action_mean: false
train:
  total_timesteps: 4915200    # ~10-15 min on the 2 cores (docs/results.md has each run's wall time)
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
