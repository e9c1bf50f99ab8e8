# agent_node on a Turtlebot2 (Kobuki base, RPLidar A2 on top, pose from the overhead camera):
#
#   ros2 launch fl_swarm_bringup robot.launch.py namespace:=robot_0
#
# or, without launch:
#
#   ros2 run fl_swarm_agent agent_node --ros-args -r __ns:=/robot_0 \
#     --params-file $(ros2 pkg prefix --share fl_swarm_bringup)/config/turtlebot2.yaml \
#     -p robot_id:=0 -r cmd_vel:=commands/velocity
#
# The namespace (/robot_<i>) and robot_id must agree: the localiser publishes /robot_<i>/pose.
# Kobuki's driver (kobuki_node) listens on <namespace>/commands/velocity, hence the remap; the
# RPLidar driver publishes `scan`, which is the agent's topic already when it runs in the same
# namespace. The two paths below are placeholders the bring-up guide (docs/hardware.md,
# "3. Each robot") says how to fill; override them with -p after --params-file.
# Every value is checked by the node (AgentNodeConfig.validate) and keeps its parameter's type
# (write 1.0, not 1, for a double), and fl_swarm_bringup/test/test_turtlebot2_profile.py does both.
/**:
  ros__parameters:
    mode: eval                  # run `policy` greedily, learn nothing; -p mode:=train to learn
    policy: /etc/fl_swarm/policy   # a checkpoint directory copied from a training run
    lockstep: false             # free-running on the lidar's 10 Hz, with the watchdog below
    # Speeds: the actor outputs v in (0, 0.25) m/s and |w| < pi/2 rad/s, and in training the
    # Burger's 0.22 m/s clamp applied. Keep what the policy was trained with: the Kobuki could
    # do 0.7 m/s, but the policy never saw those dynamics. pi/2 rad/s (90 deg/s) is the actor's
    # own bound and stays below the 110 deg/s above which the Kobuki's gyro degrades.
    max_linear_speed: 0.22
    max_angular_speed: 1.5708
    # Watchdog: zero Twist when scan or pose is older than 0.3 s (3 lidar periods; the pose
    # comes over Wi-Fi from the camera PC at its frame rate). At 0.22 m/s that is <= 8 cm
    # driven blind. The Kobuki driver also stops by itself 0.6 s after the last command
    # (its cmd_vel_timeout_sec).
    max_sensor_age_s: 0.3
    watchdog_period_s: 0.05
    max_pose_jump_m: 0.5        # a marker pose jumping farther between frames is a fault
    # No forward motion while any beam reads < 0.30 m: the Kobuki's body edge is ~0.18 m from
    # the lidar axis, plus ~5 cm driven in one 0.1 s step and the command latency at
    # 0.22 m/s, plus margin. Turning is still allowed.
    safety_stop_distance: 0.30
    # The Burger's 0.15 m collision distance is inside the Kobuki and below the RPLidar's
    # range_min, whose readings are ignored: count an obstacle within 0.25 m as a collision.
    overrides: ["reward.collision_distance=0.25"]
    # Federated traffic over the robots' radio: HMAC-tagged (issue 7: on for hardware) and
    # sent as acknowledged chunks. Every node of the swarm must use the same key and transport.
    swarm_key_file: /etc/fl_swarm/swarm.key
    transport: chunked
    transfer_deadline_s: 60.0
    checkpoint_every: 10
