"""Sensor faults on the hardware path (lockstep:=false): stopped streams, NaN/inf, pose jumps.

The agent node runs in this process on the isolated domain, fed by a test node that can stop
either stream and corrupt what it sends; every command the agent publishes is recorded.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan

from fl_swarm_agent.agent_node import AgentNode
from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.qos import COMMAND_QOS, LATEST_STATE_QOS, SENSOR_QOS

from graph_wait import wait_for_subscribers

pytestmark = pytest.mark.ros

TINY = ["network.hidden_sizes=[16,16]", "ddpg.batch_size=8", "ddpg.learning_starts=8"]
MAX_AGE_S = 0.3
WATCHDOG_S = 0.05
GOAL_X = 3.0


class Robot:
    """Scan, pose and goal of robot 0 at 20 Hz, each stream switchable; commands recorded."""

    def __init__(self, make_node, executor):
        self.node = make_node("faulty_robot", namespace="/robot_0")
        self.scan_pub = self.node.create_publisher(LaserScan, topics.SCAN, SENSOR_QOS)
        self.pose_pub = self.node.create_publisher(PoseStamped, topics.POSE, SENSOR_QOS)
        self.goal_pub = self.node.create_publisher(PoseStamped, topics.GOAL, LATEST_STATE_QOS)
        self.commands: list[tuple[float, float, float]] = []
        self.node.create_subscription(
            Twist,
            topics.CMD_VEL,
            lambda m: self.commands.append((time.monotonic(), m.linear.x, m.angular.z)),
            COMMAND_QOS,
        )
        self.executor = executor
        executor.add_node(self.node)
        self.ranges = np.full(360, np.inf, dtype=np.float32)
        self.xy = (0.0, 0.0)
        self.quaternion = (0.0, 0.0, 0.0, 1.0)
        self.last_scan = self.last_pose = -math.inf

    def publish(self, scan=True, pose=True):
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
            msg.angle_min, msg.angle_increment = 0.0, 2 * math.pi / 360
            msg.range_min, msg.range_max = 0.12, 3.5
            msg.ranges = self.ranges.tolist()
            self.scan_pub.publish(msg)
            self.last_scan = time.monotonic()

    def run(self, seconds, scan=True, pose=True, period=0.05):
        """Publish for ``seconds``; the commands received meanwhile."""
        first = len(self.commands)
        deadline = time.monotonic() + seconds
        next_publish = time.monotonic()
        while time.monotonic() < deadline:
            if (scan or pose) and time.monotonic() >= next_publish:
                self.publish(scan, pose)
                next_publish += period
            self.executor.spin_once(timeout_sec=0.005)
        return self.commands[first:]


@pytest.fixture
def robot(rclpy_context, make_node):
    executor = SingleThreadedExecutor(context=rclpy_context)
    nodes = []

    def start(**params):
        values = {
            "lockstep": False,
            "overrides": TINY,
            "max_sensor_age_s": MAX_AGE_S,
            "watchdog_period_s": WATCHDOG_S,
            **params,
        }
        node = AgentNode(
            context=rclpy_context,
            namespace="/robot_0",
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
        )
        nodes.append(node)
        executor.add_node(node)
        feeder = Robot(make_node, executor)
        wait_for_subscribers(feeder.scan_pub)
        wait_for_subscribers(feeder.pose_pub)
        return node, feeder

    yield start
    for node in nodes:
        node.destroy_node()
    executor.shutdown()


def moving(commands):
    return [c for c in commands if c[1] != 0.0 or c[2] != 0.0]


def all_finite(commands):
    return all(math.isfinite(v) and math.isfinite(w) for _, v, w in commands)


def replay_goal_distances(node):
    arrays = node.controller.agent.replay.added_since(0)
    return np.concatenate([arrays["obs"][:, -2], arrays["next_obs"][:, -2]])


# ---------------------------------------------------------------------------------------------


def test_a_stopped_scan_or_pose_stream_stops_the_robot_within_the_sensor_age(robot):
    # Prepare
    _node, feeder = robot()
    latencies: dict[str, list[float]] = {"both": [], "scan": [], "pose": []}
    # Execute: 12 trials, each stream stopped 4 times and both together 4 times.
    for trial in range(12):
        which = ("both", "scan", "pose")[trial % 3]
        assert moving(feeder.run(0.4)), "the agent did not drive before the stop"
        stopped = feeder.last_scan if which != "pose" else feeder.last_pose
        after = feeder.run(0.6, scan=which == "pose", pose=which == "scan")
        # Assert: a zero Twist within the age plus a watchdog period, and nothing else after it.
        zeros = [i for i, (_, v, w) in enumerate(after) if v == 0.0 and w == 0.0]
        assert zeros, f"trial {trial} ({which} stopped): no zero Twist"
        latency = after[zeros[0]][0] - stopped
        latencies[which].append(latency)
        late_moves = [c for c in moving(after[zeros[0] :]) if c[0] - stopped > MAX_AGE_S]
        assert not late_moves, f"trial {trial} ({which} stopped): moved after the stop"
    every = [x for values in latencies.values() for x in values]
    print(
        "zero-Twist latency after the last sample [s]: "
        + ", ".join(
            f"{k} stopped: min {min(v):.3f} median {statistics.median(v):.3f} max {max(v):.3f}"
            for k, v in latencies.items()
        )
        + f"; all {len(every)}: mean {statistics.mean(every):.3f}"
    )
    assert max(every) <= MAX_AGE_S + WATCHDOG_S + 0.1
    assert min(every) >= MAX_AGE_S - 0.06  # never a false stop (one 20 Hz period early)


@pytest.mark.parametrize(
    "fault",
    ["all_nan", "all_below_range_min", "bad_geometry"],
)
def test_a_scan_without_a_usable_beam_stops_the_robot_and_teaches_nothing(robot, fault):
    # Prepare
    node, feeder = robot()
    assert moving(feeder.run(0.6))
    added = node.controller.agent.replay.total_added
    # Execute
    if fault == "all_nan":
        feeder.ranges[:] = np.nan
    elif fault == "all_below_range_min":
        feeder.ranges[:] = 0.0  # how an RPLidar driver reports "no return" on every beam
    original = feeder.scan_pub.publish
    if fault == "bad_geometry":

        def corrupt(msg):
            msg.angle_increment = math.nan
            original(msg)

        feeder.scan_pub.publish = corrupt
    faulty = feeder.run(0.6)
    # Assert: zero commands only (after the one in flight), counted, no transition learnt.
    assert faulty and all(v == 0.0 and w == 0.0 for _, v, w in faulty[1:])
    expected = "scan_bad_geometry" if fault == "bad_geometry" else "scan_no_valid_beam"
    assert node.sensor_faults[expected] >= 5
    assert node.controller.agent.replay.total_added <= added + 1
    # The sensors recover: the robot drives and learns again, without a transition across.
    if fault == "bad_geometry":
        feeder.scan_pub.publish = original
    feeder.ranges[:] = np.inf
    assert moving(feeder.run(0.6))
    assert node.controller.agent.replay.total_added > added + 1
    assert node.controller.interrupted_transitions >= 1
    assert all_finite(feeder.commands)


def test_all_inf_and_mixed_scans_are_valid_and_commands_stay_finite(robot):
    # Prepare
    node, feeder = robot()
    rng = np.random.default_rng(3)
    # Execute: all +inf (nothing in range, REP 117), then a mix of NaN, +inf, 0 (below
    # range_min: invalid) and ranges. (-inf is "too close": a collision, not a fault.)
    all_inf = feeder.run(0.6)
    mixed = np.full(360, np.inf, dtype=np.float32)
    mixed[rng.choice(360, 120, replace=False)] = np.nan
    mixed[rng.choice(360, 20, replace=False)] = 0.0
    mixed[rng.choice(360, 60, replace=False)] = rng.uniform(0.5, 3.0, 60)
    feeder.ranges = mixed
    mixed_commands = feeder.run(0.6)
    # Assert
    assert moving(all_inf) and moving(mixed_commands)
    assert all_finite(feeder.commands)
    assert not node.sensor_faults
    values = node.controller.agent.replay.added_since(0)
    assert all(np.isfinite(array).all() for array in values.values())


@pytest.mark.parametrize("field", ["x", "quaternion", "inf"])
def test_a_non_finite_pose_stops_the_robot_and_teaches_nothing(robot, field):
    node, feeder = robot()
    assert moving(feeder.run(0.6))
    added = node.controller.agent.replay.total_added
    if field == "x":
        feeder.xy = (math.nan, 0.0)
    elif field == "quaternion":
        feeder.quaternion = (0.0, 0.0, math.nan, math.nan)
    else:
        feeder.xy = (0.0, math.inf)
    faulty = feeder.run(0.6)
    assert faulty and all(v == 0.0 and w == 0.0 for _, v, w in faulty[1:])
    assert node.sensor_faults["pose_non_finite"] >= 5
    assert node.controller.agent.replay.total_added <= added + 1
    feeder.xy, feeder.quaternion = (0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    assert moving(feeder.run(0.6))
    assert all_finite(feeder.commands)
    assert np.isfinite(replay_goal_distances(node)).all()


def test_a_jumping_pose_stops_the_robot_until_poses_agree_again(robot):
    # Prepare: the robot 3 m from its goal; max_pose_jump_m 0.5.
    node, feeder = robot(max_pose_jump_m=0.5)
    assert moving(feeder.run(0.6))
    added = node.controller.agent.replay.total_added
    # Execute: the localiser flips between the true pose and one 2.5 m away (0.5 m from the
    # goal) at every sample, then settles again.
    jumping: list = []
    for index in range(12):
        feeder.xy = (2.5, 0.0) if index % 2 == 0 else (0.0, 0.0)
        jumping += feeder.run(0.05)
    skipped = node.skipped_decisions
    feeder.xy = (0.0, 0.0)
    recovered = feeder.run(0.8)
    # Assert: stopped while jumping, counted, and no transition saw the bogus pose.
    assert jumping and all(v == 0.0 and w == 0.0 for _, v, w in jumping[1:])
    assert node.sensor_faults["pose_jump"] >= 10
    assert skipped >= 8
    assert moving(recovered)
    assert node.controller.agent.replay.total_added > added
    assert node.controller.interrupted_transitions >= 1
    assert replay_goal_distances(node).min() > 2.9  # 0.5 m would mean the bogus pose got in
    assert all_finite(feeder.commands)


def test_pose_jumps_are_not_checked_with_max_pose_jump_zero(robot):
    node, feeder = robot(max_pose_jump_m=0.0)
    feeder.run(0.3)
    feeder.xy = (2.5, 0.0)
    assert moving(feeder.run(0.5))
    assert not node.sensor_faults
