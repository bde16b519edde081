# A learned residual on the strongest rung of faults-heavy: the policy's action is added
# to the calibrated integral loop's (env.base_policy: training/models/ladder_pi_loop_faults_heavy.json,
# training.evaluation.base_policy), so the fresh policy (zero-initialised action mean) IS that loop,
# and the loop's feedback keeps pulling the distance back while the policy learns. The
# interface (offset band +-0.2 m / +-0.1 rad, increment command) is the loop's own. What
# the loop leaves to win: its one obstacle hit (31/32 success on the validation seeds),
# its torque variation (1.11x the PPC's; the target is at most 1.1x) and the slot error
# of the obstacle detour.
#   formation train --config training/configs/suite/base_faults_heavy.yaml --out runs/suite/base_faults_heavy-s0 --seed 0
name: base_faults_heavy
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
    reward.w_cost: 10.0            # per violated constraint and follower step
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  base_policy: training/models/ladder_pi_loop_faults_heavy.json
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
