# The paper's reference numbers, the one place they are written down. Read once by
# fl_swarm_bringup.experiment.paper; an unknown key, a missing field or a value of the wrong
# type is an error naming this file.

# Every configuration is trained with three random seeds (Section IV).
seeds: 3
# Evaluation episodes per robot and layout (the paper: 20 runs of each of the four models).
evaluation_episodes: 20

# What the paper's text reports for each strategy; null: only in a figure, or not at all.
# Section V-B gives N_ci and N_fa over the three seeds, V-C the success rate in the simulated
# training arenas (20 runs × 4 agents). Completion time: the text gives SEDDPG's 30.53 s (the
# second shortest) and FLDDPG's as "approximately 60 %" of it (0.6 × 30.53 s = 18.318 s); the
# others are only in a figure.
results:
  iddpg:
    success_rate: 0.11
    catastrophic_interference: 0.33
    failed_agents: 1.2
    completion_time_s: null
  seddpg:
    success_rate: 0.05
    catastrophic_interference: 2.0
    failed_agents: 2.0
    completion_time_s: 30.53
  snddpg:
    success_rate: 0.10
    catastrophic_interference: 5.33
    failed_agents: 0.0
    completion_time_s: null
  flddpg:
    success_rate: 0.26
    catastrophic_interference: 0.33
    failed_agents: 0.0
    completion_time_s: 18.318
