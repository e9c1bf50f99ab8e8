"""A fake robot for tests of the agent node: its lidar, localiser and goal on the ROS graph, and
a record of the Twists the agent commands it with. A test helper, not part of a shipped package.

One test node in the robot's namespace publishes the three inputs an agent decides on, all with
one stamp (goal, then pose, then scan: the scan that triggers a decision finds its pose), as
the hardware path sees them (``lockstep:=false``). Open space by default (every beam +inf, REP
117), the robot at the origin facing +x and the goal 3 m ahead, so episodes time out; a test
changes :attr:`FakeRobot.ranges`, :attr:`FakeRobot.xy` or :attr:`FakeRobot.quaternion` to
corrupt or move what it sends.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.executors import Executor
from rclpy.node import Node
from sensor_msgs.msg import LaserScan

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.qos import COMMAND_QOS, LATEST_STATE_QOS, SENSOR_QOS

from graph_wait import wait_for_subscribers, wait_until

BEAMS = 360
GOAL_X = 3.0
"""The goal's x [m]: 3 m ahead of the robot at the origin."""
FEED_PERIOD_S = 0.05
"""The sensors' period while a test spins: 20 Hz."""

Command = tuple[float, float, float]
"""A Twist the agent sent: (its arrival by time.monotonic() [s], v [m/s], ω [rad/s])."""


class FakeRobot:
    """Scan, pose and goal of the robot whose namespace ``node`` is in; commands recorded."""

    def __init__(self, node: Node, executor: Executor) -> None:
        self.node = node
        self.executor = executor
        self.scan_pub = node.create_publisher(LaserScan, topics.SCAN, SENSOR_QOS)
        self.pose_pub = node.create_publisher(PoseStamped, topics.POSE, SENSOR_QOS)
        self.goal_pub = node.create_publisher(PoseStamped, topics.GOAL, LATEST_STATE_QOS)
        self.commands: list[Command] = []
        node.create_subscription(Twist, topics.CMD_VEL, self._on_command, COMMAND_QOS)
        executor.add_node(node)
        self.ranges = np.full(BEAMS, np.inf, dtype=np.float32)
        """The next scans' ranges [m]."""
        self.xy = (0.0, 0.0)
        """The next poses' position [m]."""
        self.quaternion = (0.0, 0.0, 0.0, 1.0)
        """The next poses' orientation (x, y, z, w)."""
        self.last_scan = self.last_pose = -math.inf
        """When the last scan / pose was published (time.monotonic() [s])."""
        self._next_feed = -math.inf

    def _on_command(self, twist: Twist) -> None:
        self.commands.append((time.monotonic(), twist.linear.x, twist.angular.z))

    def wait_matched(self) -> None:
        """Until the agent subscribes to scan and pose (a sample published before is lost)."""
        wait_for_subscribers(self.scan_pub)
        wait_for_subscribers(self.pose_pub)

    def publish(self, scan: bool = True, pose: bool = True) -> None:
        """The goal and, unless switched off, a pose and a scan, all stamped now."""
        stamp = self.node.get_clock().now().to_msg()
        goal = PoseStamped()
        goal.header.stamp = stamp
        goal.pose.position.x = GOAL_X
        self.goal_pub.publish(goal)
        if pose:
            msg = PoseStamped()
            msg.header.stamp = stamp
            msg.pose.position.x, msg.pose.position.y = self.xy
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = self.quaternion
            self.pose_pub.publish(msg)
            self.last_pose = time.monotonic()
        if scan:
            msg = LaserScan()
            msg.header.stamp = stamp
            msg.angle_min, msg.angle_increment = 0.0, 2 * math.pi / BEAMS
            msg.range_min, msg.range_max = 0.12, 3.5
            msg.ranges = self.ranges.tolist()
            self.scan_pub.publish(msg)
            self.last_scan = time.monotonic()

    def feed(self, scan: bool = True, pose: bool = True) -> None:
        """:meth:`publish` (the switched-on streams) if a sensor period has passed since the
        last feed."""
        now = time.monotonic()
        if now >= self._next_feed:
            self._next_feed = now + FEED_PERIOD_S
            self.publish(scan, pose)

    def run(
        self, seconds: float, scan: bool = True, pose: bool = True, period: float = FEED_PERIOD_S
    ) -> list[Command]:
        """Spin for ``seconds`` publishing every ``period`` (the switched-on streams; nothing
        with both off); the commands received meanwhile."""
        first = len(self.commands)
        deadline = time.monotonic() + seconds
        next_publish = time.monotonic()
        while time.monotonic() < deadline:
            if (scan or pose) and time.monotonic() >= next_publish:
                self.publish(scan, pose)
                next_publish += period
            self.executor.spin_once(timeout_sec=0.005)
        return self.commands[first:]

    def spin_until(
        self,
        condition: Callable[[], bool],
        what: str,
        timeout_s: float = 20.0,
        scan: bool = True,
        pose: bool = True,
    ) -> None:
        """Spin, feeding the switched-on sensors at 20 Hz, until ``condition()`` (checked after
        every callback); TimeoutError naming ``what`` after ``timeout_s``."""

        def spin(timeout: float) -> None:
            self.feed(scan, pose)
            self.executor.spin_once(timeout_sec=min(timeout, 0.01))

        wait_until(condition, timeout_s, what, spin)
