"""The agent node on a real (isolated, localhost) ROS graph, fed by a fake robot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import UInt8MultiArray

from fl_swarm_agent.agent_node import AgentNode
from fl_swarm_agent.agent_params import ParameterError
from fl_swarm_msgs_py import topics, wire
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import to_ros

from fake_robot import FakeRobot
from graph_wait import wait_for_subscribers, wait_until

pytestmark = pytest.mark.ros

TINY = ["network.hidden_sizes=[16,16]", "ddpg.batch_size=8", "ddpg.learning_starts=8"]


def agent(context, **params):
    values = {"lockstep": False, "overrides": TINY, "max_sensor_age_s": 0.3, **params}
    return AgentNode(
        context=context,
        namespace="/robot_0",
        parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
    )


class Feeder(FakeRobot):
    """Robot 0's fake sensors, and a publisher of global models to it."""

    def __init__(self, make_node, executor):
        super().__init__(make_node("feeder", namespace="/robot_0"), executor)
        self.model_pub = self.node.create_publisher(
            UInt8MultiArray, topics.GLOBAL_MODEL, FEDERATED_TOPIC_QOS[topics.GLOBAL_MODEL]
        )


@pytest.fixture
def graph(rclpy_context, make_node):
    executor = SingleThreadedExecutor(context=rclpy_context)
    nodes = []

    def start(**params):
        node = agent(rclpy_context, **params)
        nodes.append(node)
        executor.add_node(node)
        feeder = Feeder(make_node, executor)
        wait_for_subscribers(feeder.scan_pub)
        wait_for_subscribers(feeder.model_pub)
        return node, feeder

    yield start
    for node in nodes:
        node.destroy_node()


def moving(commands):
    return [c for c in commands if c[1] != 0.0 or c[2] != 0.0]


def test_the_agent_acts_on_scans_and_stops_when_they_stop(graph):
    # Prepare: a sensor age far above any scheduling stall of this thread, so a stop below is
    # the stopped sensors' and not a late feed's. How soon it comes with the Turtlebot2
    # profile's age is measured in benchmarks/bench_watchdog.py, not here.
    _node, feeder = graph(max_sensor_age_s=1.0)
    feeder.spin_until(lambda: len(moving(feeder.commands)) >= 5, "5 driving commands")
    assert all(0.0 <= v <= 0.25 and abs(w) <= math.pi / 2 for _, v, w in moving(feeder.commands))

    # Execute: the sensors go quiet.
    quiet = len(feeder.commands)
    wait_until(
        lambda: any(v == w == 0.0 for _, v, w in feeder.commands[quiet:]),
        timeout_s=20,
        what="a zero Twist after the sensors stopped",
        spin_once=lambda t: feeder.executor.spin_once(timeout_sec=t),
    )
    feeder.run(0.5, scan=False, pose=False)

    # Assert: once stopped, the robot stays stopped (nothing moves it without a new scan).
    after = feeder.commands[quiet:]
    first_zero = next(i for i, (_, v, w) in enumerate(after) if v == w == 0.0)
    assert not moving(after[first_zero:]), after


def test_the_safety_stop_forbids_driving_into_a_near_obstacle(graph):
    _node, feeder = graph(safety_stop_distance=0.5, mode="train")
    feeder.ranges[:] = np.inf
    feeder.ranges[90] = 0.4  # an obstacle at 0.4 m, inside the 0.5 m stop distance
    feeder.spin_until(lambda: len(feeder.commands) >= 20, "20 commands")
    assert all(v == 0.0 for _, v, _ in feeder.commands)


def test_a_garbage_global_model_is_counted_and_learning_goes_on(graph):
    node, feeder = graph()
    feeder.spin_until(lambda: moving(feeder.commands), "a driving command")
    garbage = UInt8MultiArray()
    garbage.data = b"not a model at all" * 10
    feeder.model_pub.publish(garbage)
    feeder.spin_until(lambda: sum(node.rejected.values()) >= 1, "the garbage model refused")
    before = node.controller.agent.steps
    feeder.spin_until(lambda: node.controller.agent.steps > before, "a gradient step after it")
    assert sum(node.rejected.values()) == 1


def test_a_global_model_above_max_payload_bytes_is_refused_as_oversize(graph):
    # Prepare: the robot's own weights as a valid global model, larger than the cap.
    node, feeder = graph(max_payload_bytes=1000)
    weights = node.controller.agent.get_weights()
    payload = wire.encode(
        wire.GlobalModel(round=1, strategy="flddpg", tensors=weights, contributors=(0,))
    )

    # Execute
    feeder.model_pub.publish(to_ros(payload))
    feeder.spin_until(lambda: node.rejected, "the model refused")

    # Assert
    assert len(payload) > 1000 and node.params.max_payload_bytes == 1000
    assert dict(node.rejected) == {"oversize": 1}
    assert not node.applied


def test_bad_parameters_are_refused_with_their_name(rclpy_context):
    with pytest.raises(ParameterError, match="mode"):
        agent(rclpy_context, mode="fly")
    with pytest.raises(ParameterError, match="policy"):
        agent(rclpy_context, mode="eval")
    with pytest.raises(ParameterError, match="no_such_key"):
        agent(rclpy_context, overrides=["ddpg.no_such_key=1"])
    with pytest.raises(ParameterError, match="'max_payload_bytes' must be >= 1"):
        agent(rclpy_context, max_payload_bytes=0)


def test_the_agent_leaves_the_robot_stopped_when_it_shuts_down(rclpy_context, make_node):
    # Prepare: an agent driving the robot (its last command so far is not a stop).
    executor = SingleThreadedExecutor(context=rclpy_context)
    node = agent(rclpy_context)
    executor.add_node(node)
    feeder = FakeRobot(make_node("feeder", namespace="/robot_0"), executor)
    wait_for_subscribers(feeder.scan_pub)
    feeder.spin_until(  # scans every 50 ms: never stale, so no stop for old sensors
        lambda: feeder.commands and feeder.commands[-1][1:] != (0.0, 0.0),
        "a driving command as the last one",
    )
    received = len(feeder.commands)
    # Execute: the node shuts down (as run_node does after Ctrl-C or SIGTERM).
    executor.remove_node(node)
    node.destroy_node()
    # Assert: a zero Twist arrives after the last driving command, and nothing after it.
    wait_until(
        lambda: feeder.commands[-1][1:] == (0.0, 0.0),
        timeout_s=5,
        what="a zero Twist after shutdown",
        spin_once=lambda t: executor.spin_once(timeout_sec=t),
    )
    assert len(feeder.commands) > received
    feeder.run(0.5, scan=False, pose=False)
    assert feeder.commands[-1][1:] == (0.0, 0.0)


def test_a_lockstep_answer_waits_for_the_sims_subscription_instead_of_being_lost(
    rclpy_context, make_node
):
    # Prepare: a lockstep agent, and a fake sim whose command subscription is not there yet
    # (discovery can show the sim the agent's publisher before the agent sees the sim's reader).
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from sensor_msgs.msg import LaserScan

    from fl_swarm_msgs_py.qos import COMMAND_QOS, LATEST_STATE_QOS, sensor_qos

    executor = SingleThreadedExecutor(context=rclpy_context)
    node = agent(rclpy_context, lockstep=True)
    executor.add_node(node)
    sim = make_node("fake_sim", namespace="/robot_0")
    executor.add_node(sim)
    scan_pub = sim.create_publisher(LaserScan, topics.SCAN, sensor_qos(True))
    pose_pub = sim.create_publisher(PoseStamped, topics.POSE, sensor_qos(True))
    goal_pub = sim.create_publisher(PoseStamped, topics.GOAL, LATEST_STATE_QOS)
    for publisher in (scan_pub, pose_pub, goal_pub):
        wait_for_subscribers(publisher)
    spin = lambda t: executor.spin_once(timeout_sec=t)  # noqa: E731

    # Execute: step 1 (goal, pose and scan at 0.1 s of simulated time) before the sim listens.
    goal, pose, scan = PoseStamped(), PoseStamped(), LaserScan()
    goal.pose.position.x = 2.0
    pose.pose.orientation.w = 1.0
    for msg in (goal, pose, scan):
        msg.header.stamp.nanosec = 100_000_000
    scan.angle_increment, scan.range_min, scan.range_max = 2 * math.pi / 360, 0.12, 3.5
    scan.ranges = [math.inf] * 360
    goal_pub.publish(goal)
    pose_pub.publish(pose)
    scan_pub.publish(scan)
    wait_until(lambda: node.answers_held == 1, 20, "the answer to step 1, held", spin)
    answers = []
    sim.create_subscription(TwistStamped, topics.CMD_VEL_STAMPED, answers.append, COMMAND_QOS)

    # Assert: the held answer arrives once the sim's reader is matched, stamped for step 1.
    wait_until(lambda: answers, 20, "the answer to step 1", spin)
    assert [a.header.stamp.nanosec for a in answers] == [100_000_000]
    node.destroy_node()
