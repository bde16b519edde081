# Reference-shaping PPO on faults-heavy: the policy offsets the desired distance and
# bearing that the paper's PPC tracks (action.mode reference); the PPC keeps tracking
# whatever (rate-limited) reference it is given. One policy shared by every follower.
#   formation train --config training/configs/reference_ppo_faults_heavy.yaml --out runs/ref_fh
name: reference_ppo_faults_heavy
seed: 0
env:
  scenario: faults-heavy
  scenario_overrides:
    # the policy's interface (imposed again at evaluation): a = +-1 is +-0.2 m / +-0.3 rad
    action.reference_distance: 0.2
    action.reference_bearing: 0.3
    observation.controller_state: true
    # the training task: the reward relative to the PPC on the same seed (the seed's
    # faults and disturbance cancel out of the advantage), a distance scale at the PPC's
    # error level, the bearing term nearly flat (its error includes the deliberate
    # obstacle detour), costs penalised, every event counted
    reward.relative: true
    reward.distance_scale: 0.03
    reward.bearing_scale: 1.0
    reward.w_smooth: 0.2
    reward.w_cost: 2.0
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
ppo:
  n_steps: 128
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
  log_std_init: -1.5
  ortho_init: true
  zero_init_action_mean: true
train:
  total_timesteps: 9830400
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
