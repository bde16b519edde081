# Reference-shaping multi-agent PPO on RLlib, on the task faults-heavy: the same env as
# training/configs/suite/ref_faults_heavy.yaml (the policy offsets the references the PPC
# tracks), one policy shared by every follower through RLlib's own PettingZoo wrapper.
#   formation train --backend rllib --config training/configs/rllib_ref_faults_heavy.yaml --out runs/rllib_ref_fh
name: rllib_ref_faults_heavy
seed: 1000000                 # env runner k's first episode: seed 1000000 + k, away from eval seeds
env:
  scenario: faults-heavy
  scenario_overrides:
    action.reference_command: increment
    action.reference_distance: 0.2
    action.reference_bearing: 0.1
    observation.controller_state: true
    reward.relative: true
    reward.distance_scale: 0.03
    reward.bearing_scale: 1.0
    reward.w_smooth: 10.0
    reward.w_cost: 10.0
    termination.on_collision: false
  action_mode: reference
  controller: ppc
resources:
  num_cpus: 2
  num_env_runners: 1
  num_envs_per_env_runner: 1
  num_cpus_per_env_runner: 1
  torch_threads: 1
ppo:
  train_batch_size_per_learner: 4000   # env steps (x 3 followers) per iteration
  minibatch_size: 500
  num_epochs: 5
  lr: 3.0e-4
  gamma: 0.99
  lambda_: 0.95
  clip_param: 0.2
  entropy_coeff: 0.0
  vf_loss_coeff: 0.5
  grad_clip: 0.5
model:
  fcnet_hiddens: [64, 64]
  fcnet_activation: tanh
  vf_share_layers: false
train:
  iterations: 80
  checkpoint_every: 10
  rollout_fragment_length: auto
init:
  zero_action_mean: true      # the fresh policy's action is exactly 0: training starts at the PPC
