# Reference-shaping PPO on the task faults-heavy (tracking accuracy under faults): the policy offsets the
# desired distance and bearing that the paper's PPC tracks (rate-limited, bounded).
#   formation train --config training/configs/suite/ref_faults_heavy.yaml --out runs/suite/ref_faults_heavy-s0 --seed 0
name: ref_faults_heavy
seed: 0
env:
  scenario: faults-heavy
  scenario_overrides:
    action.reference_command: increment  # a moves the commanded offsets (a = 0 holds them)
    action.reference_distance: 0.2   # the offset band: +-0.2 m, +-0.1 rad (the policy interface,
    action.reference_bearing: 0.1    #   imposed again at evaluation through the sidecar)
    observation.controller_state: true
    # the training task: the reward relative to the PPC alone on the same seed (faults
    # and disturbance cancel out of the advantage), a distance scale at the PPC's error
    # level, a nearly flat bearing term (its error includes the obstacle detour), costs
    # (collisions, disconnection) penalised, every event counted
    reward.relative: true
    reward.distance_scale: 0.03
    reward.bearing_scale: 1.0
    reward.w_smooth: 10.0          # torque variation: the task allows at most 1.1x the PPC's
    reward.w_cost: 10.0            # per violated constraint and follower step
    termination.on_collision: false
  action_mode: reference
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
