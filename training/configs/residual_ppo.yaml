# Residual PPO: the paper's PPC inner loop + a learned residual torque,
#   tau = tau_PPC + residual_scale * tau_max * a,  a in [-1, 1]^2 (0.2 * 30 N m = 6 N m max),
# one policy shared by every follower (parameter sharing), on the fault-heavy preset
# (random intermittent faults + obstacles). The action-mean layer starts at exactly
# zero, so the untrained deterministic policy IS the PPC and training starts there.
#   formation train --config training/configs/residual_ppo.yaml --out runs/residual_ppo
name: residual_ppo
seed: 0                       # PPO: torch / numpy / python RNGs
env:
  scenario: faults-heavy
  # Reward shaping of the training task only (the evaluation ignores it). The preset's
  # scales (0.5 m, 0.3 rad) are flat at the PPC's errors (~0.02 m, ~0.2 rad): with them
  # the reward cannot tell a better residual from the PPC. Tighter scales + a larger
  # smoothness weight aim the residual at what it should improve over the PPC (distance
  # error, torque TV).
  scenario_overrides: {reward.distance_scale: 0.1, reward.bearing_scale: 0.15, reward.w_smooth: 0.2}
  action_mode: residual
  controller: ppc
  num_envs: 64                # 64 formations x 3 followers = 192 SB3 sub-envs
  seed: 1000000               # training episodes use seeds 1000000, 1000001, ...
normalize: {reward: true}
ppo:
  n_steps: 256                # per sub-env: rollout = 192 x 256 = 49152 timesteps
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
  log_std_init: -1.5          # exploration std 0.22 -> ~1.3 N m of residual noise
  ortho_init: true
  zero_init_action_mean: true # start exactly at the PPC (see training/learning/ppo.py)
train:
  total_timesteps: 4915200    # 100 rollouts, ~25 min on the shared 2 cores; extend with --resume
  checkpoint_every: 245760    # every 5 rollouts
  progress_bar: true
  device: cpu
  torch_threads: 1             # 2 threads oversubscribe the 2 cores with numpy: 2.5x slower
  log_interval: 1
