# lagc_loop_obstacle_behind with a larger step and more exploration: learning rate 3e-4
# (was 1e-4), initial log-std -2 (std 0.14 of the action range, was -3: 0.05) and a KL
# target of 0.03 (was 0.01), the values of the faults-heavy residuals. It tests the
# hypothesis that the residual on the loop stayed at the loop because its steps and its
# exploration were too small to find the manoeuvres that avoid the rare robot-robot
# encounters. Every other setting is lagc_loop_obstacle_behind's. Chosen before any result
# of it was seen; judged on the validation seeds first (ship), then once on the test split.
#   python -m training.suite run --out runs/suite --only lagc_loop_explore_
name: lagc_loop_explore_obstacle_behind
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
    reward.w_cost: 0.0             # priced by the multiplier, through the cost critic
    termination.on_collision: false
  action_mode: reference
  controller: ppc
  base_policy: training/models/ladder_pi_loop_obstacle_behind.json
  num_envs: 64
  seed: 1000000
normalize: {reward: true}
constraint:
  lagrangian: true
  cost_limit: 0.0            # violation-steps per follower-episode: none allowed
  multiplier_init: 100.0     # where lag_obstacle_behind's price had risen to by mid-run
  multiplier_lr: 5.0
  multiplier_max: 500.0
  cost_critic: true          # the price enters through a cost critic's advantages
  cost_critic_lr: 1.0e-3
  cost_critic_epochs: 5
ppo:
  n_steps: 128                # rollout = 64 x F x 128 follower-steps
  batch_size: 4096
  n_epochs: 5
  learning_rate: 3.0e-4      # was 1e-4
  gamma: 0.995                # the manoeuvre starts ~10 s (200 steps) before the encounter
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03            # was 0.01
policy:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0          # std 0.14 of the action range (was -3: 0.05)
  ortho_init: true
  zero_init_action_mean: true # the fresh policy is the base offset exactly
train:
  total_timesteps: 3932160
  checkpoint_every: 983040
  progress_bar: false
  device: cpu
  torch_threads: 1
  log_interval: 1
