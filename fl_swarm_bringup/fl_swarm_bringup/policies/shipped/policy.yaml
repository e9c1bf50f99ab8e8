format: fl-swarm-policy
version: 1
learning:
  seed: 4
  network:
    obs_dim: 26
    action_dim: 2
    hidden_sizes:
    - 512
    - 512
    action_low:
    - 0.0
    - -1.5707963267948966
    action_high:
    - 0.25
    - 1.5707963267948966
    head:
    - sigmoid
    - tanh
  ddpg:
    algorithm: ddpg
    gamma: 0.99
    actor_lr: 0.001
    critic_lr: 0.001
    batch_size: 64
    train_every: 1
    gradient_steps: 1
    target_update: hard
    target_update_every: 5
    polyak_tau: 0.005
    learning_starts: 512
    actor_preactivation_penalty: 0.0
    actor_gradient: chain
    target_noise: 0.2
    target_noise_clip: 0.5
    policy_delay: 2
    precision: auto
  replay:
    capacity: 20000
  exploration:
    kind: random_action
    random_action_start: 0.9
    random_action_decay: 0.999877
    random_action_min: 0.0
    sigma: 0.1
    sigma_decay: 1.0
    sigma_min: 0.0
    ou_theta: 0.15
    ou_dt: 0.01
  observation:
    num_sectors: 24
    clip_range: 0.8
    sector_angle_min: -3.141592653589793
    sector_angle_max: 3.141592653589793
    history: 1
    previous_action: false
  reward:
    kind: fl4sr_code
    goal_reward: 100.0
    collision_penalty: -100.0
    progress_factor: 4.0
    approach_lambda: 0.6931471805599453
    approach_scale: 0.1
    approach_range: 0.0
    step_cost: 0.0
    goal_radius: 0.2
    collision_distance: 0.15
  training:
    episodes: 120
    steps_per_episode: 250
    num_robots: 4
    control_period: 0.1
    torch_threads: 1
    curriculum: false
    curriculum_start_m: 1.5
    curriculum_step_m: 0.5
    curriculum_window: 10
    curriculum_success: 0.6
  federated:
    strategy: flddpg
    soft_update_tau: 0.5
    sync_period: 0
    weighted_by_samples: false
    target_merge: soft_update
    min_participants: 1
    round_timeout_s: 30.0
    resend_period_s: 1.0
    budget_bytes: 132000000
    budget_scope: per_robot
    encoding: float32
    experience_per_sync: 0
    shared_memory_capacity: 80000
sim:
  num_robots: 4
  layout: train_4x4
  seed: 4
  episode_set: train
  mode: lockstep
  control_rate_hz: 10.0
  physics_rate_hz: 50.0
  step_timeout_s: 1.0
  start_timeout_s: 30.0
  start_subscribers: 1
  command_timeout_s: 0.5
  num_beams: 360
  range_min: 0.12
  range_max: 3.5
  noise_std: 0.0
  goal_radius: 0.2
  min_start_goal_distance: 1.0
  max_episode_steps: 0
  camera: false
  camera_rate_hz: 5.0
  camera_noise_sigma: 2.0
  publish_ground_truth_pose: true
