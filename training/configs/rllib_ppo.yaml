# Residual multi-agent PPO on RLlib: the paper's PPC inner loop plus a learned residual,
# one policy shared by every follower, on the fault-heavy preset. Sized for this 2-core
# machine: the driver runs the learner, one env-runner actor samples. On a cluster raise
# resources.num_env_runners (each runner is one Ray actor with num_cpus_per_env_runner CPUs)
# and pass --address.
#   formation train --backend rllib --config training/configs/rllib_ppo.yaml --out runs/rllib_ppo
name: rllib_ppo
seed: 1000000                 # env runner k's first episode: seed 1000000 + k, away from eval seeds
env:
  scenario: faults-heavy
  scenario_overrides: {reward.distance_scale: 0.1, reward.bearing_scale: 0.15, reward.w_smooth: 0.2}
  action_mode: residual
  controller: ppc
resources:
  num_cpus: 2                 # local Ray instance (ignored with --address)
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
  iterations: 100
  checkpoint_every: 5
  rollout_fragment_length: auto
init:
  zero_action_mean: true      # the fresh policy's action is exactly 0: training starts at the PPC
