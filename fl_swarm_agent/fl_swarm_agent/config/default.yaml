# fl-swarm learning configuration. GENERATED from fl_swarm_agent/config.py:
#   python -m fl_swarm_agent.config --write-default
# Edit the dataclasses, not this file (a test checks the two are equal).

# Base seed; robot i uses seed + i.
seed: 0

# Actor and critic sizes and action bounds.
network:
  # Observation size: 24 laser sectors + goal distance + goal angle.
  obs_dim: 26
  # Action size: [v, ω] for navigation.
  action_dim: 2
  # Widths of the two hidden layers of actor and critic (the paper: 512, 512).
  hidden_sizes: [512, 512]
  # Lower action bound per dimension: v > 0 m/s, ω > -π/2 rad/s.
  action_low: [0.0, -1.5707963267948966]
  # Upper action bound per dimension: v < 0.25 m/s, ω < π/2 rad/s.
  action_high: [0.25, 1.5707963267948966]
  # Squashing per action dimension before scaling to the bounds: sigmoid for v, tanh for ω.
  head: [sigmoid, tanh]

# Learner hyper-parameters.
ddpg:
  # 'ddpg' (paper) or 'td3': twin critics, min target, smoothed target action, delayed actor.
  algorithm: ddpg
  # Discount factor γ (paper table).
  gamma: 0.99
  # Adam learning rate of the actor (authors' code).
  actor_lr: 0.001
  # Adam learning rate of the critic (authors' code).
  critic_lr: 0.001
  # Transitions per gradient step, l in the paper's algorithm (authors' code: 512).
  batch_size: 512
  # t_train: one training step every this many environment steps (authors' code: 5).
  train_every: 5
  # Gradient steps per training step.
  gradient_steps: 1
  # 'hard': copy online to target every t_target steps (paper); 'polyak': soft update.
  target_update: hard
  # t_target: target update every this many environment steps (authors' code: 5).
  target_update_every: 5
  # Weight of the online network in a Polyak target update (only with target_update=polyak).
  polyak_tau: 0.005
  # No training before the replay buffer holds this many transitions.
  learning_starts: 512
  # c in the actor loss -Q + c·mean(pre²) (paper: 0): keeps the sigmoid/tanh heads live.
  actor_preactivation_penalty: 0.0
  # 'chain': dQ/da through the heads (paper); 'inverting': head slope → room to the bound.
  actor_gradient: chain
  # TD3 target smoothing: std of the noise on π'(s') as a fraction of half the action range.
  target_noise: 0.2
  # TD3: that noise is clipped to ± this fraction of half the action range.
  target_noise_clip: 0.5
  # TD3: one actor step (and Polyak target step) every this many critic steps.
  policy_delay: 2
  # Training matmuls: 'auto' = bfloat16 on CPUs with bf16 units, else float32 (emulated=slow).
  precision: auto

# Local replay memory.
replay:
  # Transitions kept per robot (authors: 10k-30k): 20k = the last ~20 episodes of T=1024.
  capacity: 20000

# Exploration while training.
exploration:
  # 'random_action' (authors' scheme), 'gaussian', 'ornstein_uhlenbeck' or 'none'.
  kind: random_action
  # Initial probability of a uniformly random action (authors' scheme).
  random_action_start: 0.9
  # Multiplier of the random-action probability after every explored step.
  random_action_decay: 0.99997
  # Floor of the random-action probability.
  random_action_min: 0.0
  # Noise scale as a fraction of half the action range (gaussian and OU).
  sigma: 0.1
  # Multiplier of sigma after every explored step (1.0 = constant).
  sigma_decay: 1.0
  # Floor of sigma.
  sigma_min: 0.0
  # Mean-reversion rate θ of the Ornstein-Uhlenbeck process.
  ou_theta: 0.15
  # Time step dt of the Ornstein-Uhlenbeck process.
  ou_dt: 0.01

# Observation features.
observation:
  # Laser sectors; each reads the minimum valid range of its beams.
  num_sectors: 24
  # Ranges are clipped at this distance [m] before normalising (sensor reaches 3.5 m).
  clip_range: 0.8
  # Start angle of the first sector [rad] in the scan frame.
  sector_angle_min: -3.141592653589793
  # End angle of the last sector [rad] in the scan frame.
  sector_angle_max: 3.141592653589793
  # Sector scans in the observation, newest first (paper: 1; k > 1 stacks the last k).
  history: 1
  # Append the previous step's command [v, ω] (zeros at an episode's start; paper: no).
  previous_action: false

# Reward terms.
reward:
  # 'paper': the terms below; 'fl4sr_code': the authors' code's 40·Δd, +100 goal, -10 crash.
  kind: paper
  # R_g, given when the goal is reached.
  goal_reward: 100.0
  # R_c, given on collision.
  collision_penalty: -100.0
  # a: r_p = a·d with d the reduction of goal distance over the step [m].
  progress_factor: 4.0
  # λ: r_a = -exp(λ·max(s_laser)) when any inverted laser reading is > 0.
  approach_lambda: 0.6931471805599453
  # Multiplier of r_a (paper: 1; docs/experiments.md, "Beyond the paper": why less helps).
  approach_scale: 1.0
  # r_a's reach [m], at most observation.clip_range (0: clip_range, as in the paper).
  approach_range: 0.0
  # Subtracted from every step's reward, either kind (paper: 0): time spent is not free.
  step_cost: 0.0
  # Goal reached when the goal distance is below this [m] (paper silent; ROBOTIS value).
  goal_radius: 0.2
  # Collision below this nearest range [m]; > 0.137, what a blocked Burger's lidar reads.
  collision_distance: 0.15

# Episode structure.
training:
  # M: episodes per training instance.
  episodes: 120
  # T: control steps per episode (time limit; reaching it is truncation, not terminal).
  steps_per_episode: 1024
  # N: robots in the swarm.
  num_robots: 4
  # Seconds between two control steps (authors' code: 10 Hz).
  control_period: 0.1
  # torch.set_num_threads for the learner process.
  torch_threads: 1
  # Goal-distance curriculum: near goals first, farther as the robot succeeds (paper: no).
  curriculum: false
  # Curriculum: the farthest a goal may first be from its start [m] (the room's minimum 1 m).
  curriculum_start_m: 1.5
  # Curriculum: how much farther goals may be each time the robot is promoted [m].
  curriculum_step_m: 0.5
  # Curriculum: the robot's last this many training episodes decide its promotion.
  curriculum_window: 10
  # Curriculum: success rate over the window that promotes (and restarts the window).
  curriculum_success: 0.6

# Training strategy and communication.
federated:
  # 'iddpg', 'snddpg', 'seddpg' or 'flddpg'.
  strategy: flddpg
  # τ of the soft weight update θ_i ← τθ_i + (1-τ)θ_avg (paper: 0.5; 0 = hard FedAvg).
  soft_update_tau: 0.5
  # Episodes between syncs (T_wa for FLDDPG); 0 = the smallest period the budget affords.
  sync_period: 0
  # Weight each robot's model by its local sample count (paper: plain mean).
  weighted_by_samples: false
  # Targets after a merge: the same soft update, a copy of the merged online net, or keep.
  target_merge: soft_update
  # Partial participation: after round_timeout_s a round closes once this many uploaded.
  min_participants: 1
  # Wall-clock seconds a round waits for every robot after its first upload [s].
  round_timeout_s: 30.0
  # DDS transport: a robot resends an upload unconfirmed this long (redelivery) [s].
  resend_period_s: 1.0
  # Communication budget in bytes (paper: 132 MB, 1 MB = 10^6 B); 0 = unlimited.
  budget_bytes: 132000000
  # 'per_robot': each robot's link has the budget (the paper's sizes are per robot).
  budget_scope: per_robot
  # Tensor encoding of federated messages on the wire.
  encoding: float32
  # SE/SN: transitions uploaded per sync; 0 = all gathered since the last sync.
  experience_per_sync: 0
  # SE/SN: transitions kept by the server's shared memory (N x the local capacity).
  shared_memory_capacity: 80000
