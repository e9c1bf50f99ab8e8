# The experiment's plan as data: the configurations it compares, its scales (how long each run
# is) and its learning recipes. Read once by fl_swarm_bringup.experiment.plan; an unknown key, a
# missing field, a value of the wrong type or an override the learning tree does not know is an
# error naming this file and the entry.

# One line of the paper's comparison each, in the report's order: a strategy, and τ for FLDDPG
# (`default`: the learning tree's federated.soft_update_tau). `{tau:g}` in a label is that τ.
configurations:
  - key: iddpg
    label: IDDPG
    strategy: iddpg
  - key: snddpg
    label: SNDDPG
    strategy: snddpg
  - key: seddpg
    label: SEDDPG
    strategy: seddpg
  - key: flddpg
    label: "FLDDPG (soft, τ = {tau:g})"
    strategy: flddpg
    tau: default
  - key: flddpg_hard
    label: "FLDDPG (hard, τ = 0)"
    strategy: flddpg
    tau: 0.0

# The four strategies of the main comparison (the hard update is the design experiment).
main_comparison: [iddpg, snddpg, seddpg, flddpg]

# How long each run is: a packaged config file (share/fl_swarm_bringup/config) or the learning
# tree's defaults, plus overrides. evaluation_episodes (test episodes per robot and evaluation)
# defaults to the evaluation protocol's 50 (fl_swarm_bringup.evaluation; the paper ran 20).
scales:
  paper:
    description: "the paper's: the learning tree's defaults"
  make_run:
    description: "`make run`'s 15-minute profile (make_run.yaml)"
    config_file: make_run.yaml
  smoke:
    description: "a seconds-long check: tiny networks"
    overrides:
      - training.num_robots=2
      - training.episodes=2
      - training.steps_per_episode=20
      - network.hidden_sizes=[32,32]
      - ddpg.batch_size=16
      - ddpg.learning_starts=16
      - federated.sync_period=1
    evaluation_episodes: 1

# Learning recipes on top of a scale: `paper` is the paper's method as it stands; the others are
# overrides whose effect is measured by ablation (docs/experiments.md, "Beyond the paper"). `extends` puts
# another recipe's overrides before a recipe's own.
recipes:
  paper:
    description: the paper's method as it stands
    overrides: []
  improved:
    description: r_a × 0.1, and a gradient step on 64 samples every control step
    why: >-
      r_a × 0.1: with γ = 0.99 the paper's r_a (-1..-2 per step near anything) makes living on
      near an obstacle worth as little as a collision (-100). A gradient step every control step
      on 64 samples (64 samples per step; the paper's 512 every 5 steps is 102) instead of one
      every 5 steps: 5× the updates, the first thing 50 short episodes lack.
    overrides:
      - reward.approach_scale=0.1
      - ddpg.train_every=1
      - ddpg.batch_size=64
  improved_v_floor:
    description: the improved recipe, and v >= 0.05 m/s
    why: >-
      With v free to reach 0, robots started near a wall learn to stand there for the whole
      episode (measured as stalls); a robot that must creep turns away. Not a cure: 1 of 3
      seeds learned to creep at the floor instead (docs/experiments.md, "Beyond the paper").
    extends: improved
    overrides:
      - network.action_low=[0.05,-1.5707963267948966]
  improved_step_cost:
    description: the improved recipe, and a cost of 0.02 on every control step
    why: >-
      Issue 21's search (benchmarks/bench_robust.py, validation episodes): with `improved` alone
      robots learn to stand still or creep (most failures are timeouts), and a small cost on
      every step was the best single change on seed 0. Not a cure: on five seeds' validation
      episodes one seed still stands still; test results in
      benchmarks/results/robust/test-make_run.json.
    extends: improved
    overrides:
      - reward.step_cost=0.02
  improved_fl4sr_reward:
    description: the improved recipe with the authors' code's reward (40·Δd, +100, -10)
    why: >-
      Issue 21's search (benchmarks/bench_robust.py, validation episodes): the step cost lifted
      good seeds but one of five still stood still; the authors' code reward, the second best
      single change on seed 0, pays progress ten times the paper's and a collision a tenth, so
      standing still earns nothing against moving on. Chosen on five seeds' validation episodes
      (docs/benchmarks.md, "Toward a recipe that learns on every seed"); test results in
      benchmarks/results/robust/test-make_run.json.
    extends: improved
    overrides:
      - reward.kind=fl4sr_code
