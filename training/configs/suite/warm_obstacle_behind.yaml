# Reference-shaping PPO on the task obstacle-behind, warm-started at the calibrated constant
# offset: the commanded offsets start at training/models/offset_obstacle_behind.json's
# actions (action.reference_start, from training.evaluation.offset_policy.start_pairs), so the fresh
# policy (zero increments) IS that baseline, and the relative reward's twin holds it too:
# the reward is the improvement over the baseline the policy has to beat. Otherwise the
# settings of ref_obstacle_behind.yaml.
#   formation train --config training/configs/suite/warm_obstacle_behind.yaml --out runs/suite/warm_obstacle_behind-s0 --seed 0
name: warm_obstacle_behind
seed: 0
env:
  scenario: obstacle-behind
  scenario_overrides:
    action.reference_command: increment  # a moves the commanded offsets (a = 0 holds them)
    action.reference_start: [[-1.0, 0.2], [0.9125, -0.2], [-0.0875, 0.0]]  # the offset's actions
    action.reference_distance_rate: 0.1  # twice the default: the followers must separate
                                         #   by ~1 m within ~10 s (funnels hold at 0.1 here)
    observation.neighbors: true      # the nearest other robots (only tree edges are
    observation.controller_state: true #   protected by the funnels)
    # the training task: the reward relative to the PPC alone on the same seed (faults
    # and disturbance cancel out of the advantage), a distance scale at the PPC's error
    # level, a nearly flat bearing term (its error includes the obstacle detour), costs
    # (collisions, disconnection) penalised, every event counted
    reward.relative: true
    reward.distance_scale: 0.03
    reward.bearing_scale: 1.0
    reward.w_smooth: 2.0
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
  gamma: 0.995                # the manoeuvre starts ~10 s (200 steps) before the collision
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
  use_sde: true               # exploration noise held over 1 s (20 steps): a low-passed
  sde_sample_freq: 20         #   reference does not answer per-step noise
policy:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0          # gSDE: the noise is latent . theta, std ~0.5 of the action range
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is the inner controller exactly
train:
  total_timesteps: 5898240    # ~15-25 min on the 2 cores (docs/results.md has each run's wall time)
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
