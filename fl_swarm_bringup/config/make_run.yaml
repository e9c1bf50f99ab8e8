# `make run`: FLDDPG with 4 robots at a scale that trains and evaluates within 15 minutes on a
# 2-core machine through the full ROS graph. The paper's networks (512-512), reward and soft
# weight update (τ = 0.5) are kept; what changes is the run length and what depends on it:
# - 50 episodes of at most 250 steps (25 s) instead of 120 × 1024;
# - batch 256 instead of 512, so each update costs half;
# - the random-action probability decays from 0.9 to ~0.05 over the run (×0.99968 per step)
#   instead of over the paper's 120k steps (×0.99997), or the policy would hardly ever act.
# The sync period follows from the 132 MB budget (sync_period: 0).
training:
  num_robots: 4
  episodes: 50
  steps_per_episode: 250
ddpg:
  batch_size: 256
exploration:
  random_action_decay: 0.99968
federated:
  strategy: flddpg
  sync_period: 0
sim:
  layout: train_4x4
