# base_faults_heavy with one change: the fixed price of 10 per violated constraint and
# follower-step is replaced by the cost critic of the obstacle tasks (the constraint block of
# lagc_obstacle_behind, unchanged). What the integral loop this residual starts as leaves to
# win on faults-heavy is a rare obstacle contact: 4 of the first 256 training episodes (seeds
# 1,000,000..), none of the 16 validation seeds, where the ceiling and the offset rungs have
# none; on obstacle-behind the cost critic stopped the grazing in four seeds of five. Every
# other setting is base_faults_heavy's. Chosen before any result of it was seen.
#   python -m training.suite run --out runs/suite --only lagc_faults_heavy
name: lagc_faults_heavy
seed: 0
env:
  scenario: faults-heavy
  scenario_overrides:
    observation.controller_state: true
    # the reward relative to the PPC alone on the same seed (faults and disturbance
    # cancel out of the advantage); a distance scale at the loop's error level; the
    # slot term (the headline); torque variation and costs penalised
    reward.relative: true
    reward.distance_scale: 0.01
    reward.bearing_scale: 0.3
    reward.w_slot: 1.0
    reward.slot_scale: 1.0
    reward.w_smooth: 10.0          # torque variation: the task allows at most 1.1x the PPC's
    reward.w_cost: 0.0             # priced by the multiplier, through the cost critic
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  base_policy: training/models/ladder_pi_loop_faults_heavy.json
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
constraint:                  # lagc_obstacle_behind's block, unchanged
  lagrangian: true
  cost_limit: 0.0            # violation-steps per follower-episode: none allowed
  multiplier_init: 100.0
  multiplier_lr: 5.0
  multiplier_max: 500.0
  cost_critic: true          # the price enters through a cost critic's advantages
  cost_critic_lr: 1.0e-3
  cost_critic_epochs: 5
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
  log_std_init: -2.0          # exploration std 0.14 of the increment range
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is the base loop exactly
train:
  total_timesteps: 3932160
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
