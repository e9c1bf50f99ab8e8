"""What a restarted agent relies on: a final checkpoint, and its first upload reaching the
aggregator, whatever the rounds did and however soon after its start it uploads."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import UInt8MultiArray

from fl_swarm_agent.agent_node import AgentNode
from fl_swarm_agent.robot import CONTROLLER_STATE_FILE, Phase
from fl_swarm_agent.run_artifacts import latest_checkpoint
from fl_swarm_msgs_py import topics, wire
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

from fake_robot import FakeRobot
from graph_wait import wait_for_publishers, wait_for_subscribers

pytestmark = pytest.mark.ros

LEARNING = [
    "network.hidden_sizes=[16,16]",
    "ddpg.batch_size=8",
    "ddpg.learning_starts=8",
    "training.steps_per_episode=5",
    "training.episodes=1",
    "training.num_robots=2",
    "federated.strategy=flddpg",
    "federated.sync_period=1",
    "federated.budget_bytes=0",
    "federated.round_timeout_s=0.5",
]


class Robot:
    """Agent node 0 (no aggregator) with a fake robot for its sensors and a fake round status."""

    def __init__(self, context, make_node, run_dir: Path, learning: list[str]) -> None:
        self.executor = SingleThreadedExecutor(context=context)
        self.agent = AgentNode(
            context=context,
            namespace=topics.robot_namespace(0),
            parameter_overrides=[
                Parameter("lockstep", value=False),
                Parameter("overrides", Parameter.Type.STRING_ARRAY, learning),
                Parameter("run_dir", value=str(run_dir)),
            ],
        )
        self.executor.add_node(self.agent)
        self.sensors = FakeRobot(
            make_node("feeder", namespace=topics.robot_namespace(0)), self.executor
        )
        self.status_pub = self.sensors.node.create_publisher(
            UInt8MultiArray, topics.ROUND_STATUS, FEDERATED_TOPIC_QOS[topics.ROUND_STATUS]
        )
        for publisher in (self.sensors.scan_pub, self.sensors.pose_pub, self.sensors.goal_pub):
            wait_for_subscribers(publisher)
        wait_for_subscribers(self.status_pub)
        self.run_dir = run_dir

    def run_until(self, condition, what: str, timeout_s: float = 20.0) -> None:
        self.sensors.spin_until(condition, what, timeout_s)

    def checkpointed_episodes(self) -> int:
        latest = latest_checkpoint(self.run_dir, 0)
        if latest is None:
            return 0
        return int(json.loads((latest / CONTROLLER_STATE_FILE).read_text())["episodes_done"])

    def close(self) -> None:
        self.executor.remove_node(self.agent)
        self.agent.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def robot(rclpy_context, make_node, tmp_path, request):
    """Robot 0 with ``LEARNING`` plus the overrides the test is parametrised with."""
    extra = getattr(request, "param", [])
    harness = Robot(rclpy_context, make_node, tmp_path, [*LEARNING, *extra])
    yield harness
    harness.close()


@pytest.mark.parametrize("ending", ["given_up", "closed_without_it"])
def test_the_last_episode_is_checkpointed_when_its_round_ends_without_a_download(robot, ending):
    # Prepare: the robot's only episode ends and its upload goes out; no aggregator answers.
    controller = robot.agent.controller
    robot.run_until(lambda: controller.phase is Phase.AWAITING_SYNC, "the upload of round 1")
    # Execute: the robot gives up after its patience, or hears round 1 closed without it.
    if ending == "closed_without_it":
        status = wire.RoundStatus(round=1, state="aggregated", expected=(0, 1), received=(1,))
        robot.status_pub.publish(to_ros(wire.encode(status)))
    robot.run_until(lambda: controller.phase is Phase.FINISHED, "the robot finished")
    # Assert: it finished for the reason given, and its final state is on disk.
    assert controller.sync_timeouts == (1 if ending == "given_up" else 0)
    assert controller.strategy.last_applied_round == 0
    assert robot.checkpointed_episodes() == 1, "no final checkpoint"


@pytest.mark.parametrize("robot", [["federated.round_timeout_s=2.0"]], indirect=True)
def test_an_upload_published_before_the_aggregator_matched_still_reaches_it(robot, make_node):
    # Prepare: the robot's only episode ends and its upload goes out while nobody listens.
    controller = robot.agent.controller
    robot.run_until(lambda: controller.phase is Phase.AWAITING_SYNC, "the upload of round 1")
    # Execute: the aggregator's subscription comes up (a stand-in with the aggregator's QoS).
    received: list[bytes] = []
    listener = make_node("aggregator_stand_in")
    subscription = listener.create_subscription(
        UInt8MultiArray,
        topics.MODEL_UPLOAD,
        lambda msg: received.append(from_ros(msg)),
        FEDERATED_TOPIC_QOS[topics.MODEL_UPLOAD],
    )
    robot.executor.add_node(listener)
    wait_for_publishers(subscription)
    robot.run_until(
        lambda: bool(received) or controller.phase is not Phase.AWAITING_SYNC,
        "the upload, or the robot giving up its round",
    )
    # Assert: the upload arrived while the robot still waited for its round.
    assert [wire.peek_header(payload).round for payload in received] == [1]
