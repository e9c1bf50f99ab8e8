"""Per-robot DDPG agent of fl-swarm: observation, reward, learner, the robot side of the four
training strategies, and the agent node (LaserScan + Pose in, Twist out)."""
