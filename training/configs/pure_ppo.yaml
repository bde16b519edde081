# Pure PPO: the policy outputs normalised wheel torques directly (tau = tau_max * a),
# no inner loop; one policy shared by every follower, on the fault-heavy preset.
#   formation train --config training/configs/pure_ppo.yaml --out runs/pure_ppo
name: pure_ppo
seed: 0                       # PPO: torch / numpy / python RNGs
env:
  scenario: faults-heavy
  scenario_overrides:
    # episodes run their full length, as every task is judged: with termination on
    # collision and a per-step reward that starts negative, crashing early is optimal
    termination.on_collision: false
  action_mode: torque
  controller: null            # no inner loop in torque mode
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
  log_std_init: -0.5          # std 0.6 of tau_max
  ortho_init: true
  zero_init_action_mean: false
train:
  total_timesteps: 10000000   # ~30 min at ~6000 timesteps/s on 2 cores
  checkpoint_every: 245760    # every 5 rollouts
  progress_bar: true
  device: cpu
  torch_threads: 1             # 2 threads oversubscribe the 2 cores with numpy: 2.5x slower
  log_interval: 1
