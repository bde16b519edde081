# Tiny RLlib run for tests and smoke checks (about 20 s on 2 cores): residual PPO with one
# policy shared by the 3 followers, 2-second episodes, 2 iterations of 200 env steps
# (600 follower steps) each, sampling in the driver (num_env_runners: 0).
#   formation train --backend rllib --config training/configs/rllib_tiny.yaml --out runs/rllib_tiny
#   formation eval --policy runs/rllib_tiny/checkpoint --scenario default --episodes 4 --set sim.duration=2
name: rllib_tiny
seed: 1000000
env:
  scenario: default
  scenario_overrides: {sim.duration: 2.0}
  action_mode: residual
  controller: ppc
resources:
  num_cpus: 2
  num_env_runners: 0
  num_envs_per_env_runner: 1
  num_cpus_per_env_runner: 1
  torch_threads: 1
ppo:
  train_batch_size_per_learner: 200   # env steps per iteration
  minibatch_size: 100
  num_epochs: 2
  lr: 3.0e-4
  gamma: 0.99
  lambda_: 0.95
  clip_param: 0.2
  entropy_coeff: 0.0
  vf_loss_coeff: 0.5
  grad_clip: 0.5
model:
  fcnet_hiddens: [32, 32]
  fcnet_activation: tanh
  vf_share_layers: false
train:
  iterations: 2
  checkpoint_every: 1
  rollout_fragment_length: auto
init:
  zero_action_mean: true      # the fresh policy's action is exactly 0: training starts at the PPC
