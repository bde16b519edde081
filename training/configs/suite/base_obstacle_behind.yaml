# A learned residual on the strongest non-learned rung of obstacle-behind: the policy's action is
# added to the joint-search constant offset's (env.base_policy:
# training/models/ladder_offset_obstacle_behind.json, training.evaluation.base_policy), so the fresh policy
# (zero-initialised action mean) IS that offset. The offset command (the action is the
# commanded offset, smoothed and rate-limited by the env) keeps the policy's noise and
# any small bias from integrating away from the safe offset, which the increment command
# of warm_obstacle_behind did. The interface (rate limit 0.1 m/s) is the offset's own.
# The reward is the task's headline: the slot term, costs (collisions, disconnection) at
# ten times its largest value per follower-step, and torque variation.
#   formation train --config training/configs/suite/base_obstacle_behind.yaml --out runs/suite/base_obstacle_behind-s0 --seed 0
name: base_obstacle_behind
seed: 0
env:
  scenario: obstacle-behind
  scenario_overrides:
    action.reference_distance_rate: 0.1  # the base's interface
    observation.neighbors: true      # the nearest other robots (only tree edges are
    observation.controller_state: true #   protected by the funnels)
    reward.w_track: 0.0
    reward.w_slot: 1.0             # exp(-(slot error / 1 m)^2): 1 m is the success bound
    reward.slot_scale: 1.0
    reward.w_smooth: 2.0
    reward.w_cost: 10.0            # per violated constraint and follower step
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  base_policy: training/models/ladder_offset_obstacle_behind.json
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
ppo:
  n_steps: 128                # rollout = 64 x F x 128 follower-steps
  batch_size: 4096
  n_epochs: 5
  learning_rate: 1.0e-4      # small steps: the start is already the best rung
  gamma: 0.995                # the manoeuvre starts ~10 s (200 steps) before the encounter
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.01
policy:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -3.0          # white noise of std 0.05 of the action range, smoothed by the
                              #   reference lag (0.5 s): exploration that keeps the rung safe
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is the base offset exactly
train:
  total_timesteps: 3932160
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
