"""pybullet stand-in for the fl-swarm arena: differential-drive robots, vectorised lidar, YAML
layouts, rendering, and the lockstep sim node."""
