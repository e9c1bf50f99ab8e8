"""The agent node with ``transport:=chunked`` on an isolated, localhost ROS graph.

A test node plays the aggregator's side of the chunked transfer: a ReliableReceiver on the
upload topic, a ReliableSender on the robot's own download topic.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from fl_swarm_agent.agent_node import AgentNode
from fl_swarm_agent.agent_params import ParameterError
from fl_swarm_agent.robot import Phase
from fl_swarm_msgs_py import topics, transfer, wire
from fl_swarm_msgs_py.transfer_ros import ReliableReceiver, ReliableSender

from fake_robot import FakeRobot
from graph_wait import wait_for_subscribers

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
FLDDPG_EVERY_EPISODE = [
    "network.hidden_sizes=[16,16]",
    "ddpg.batch_size=8",
    "ddpg.learning_starts=8",
    "training.steps_per_episode=5",
    "federated.strategy=flddpg",
    "federated.sync_period=1",
    "federated.budget_bytes=0",
    "federated.soft_update_tau=0.0",  # the merged weights are exactly the global model's
]


@pytest.fixture
def swarm(rclpy_context, make_node):
    """``swarm(**params)``: a chunked agent for robot 0 and its fake robot, on one executor."""
    executor = SingleThreadedExecutor(context=rclpy_context)
    agents: list[AgentNode] = []

    def start(**params):
        values = {
            "lockstep": False,
            "transport": "chunked",
            "overrides": FLDDPG_EVERY_EPISODE,
            **params,
        }
        node = AgentNode(
            context=rclpy_context,
            namespace="/robot_0",
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
        )
        agents.append(node)
        executor.add_node(node)
        robot = FakeRobot(make_node("sensors", namespace="/robot_0"), executor)
        wait_for_subscribers(robot.scan_pub)
        return node, robot

    yield start
    for node in agents:
        node.destroy_node()
    executor.shutdown()


def test_upload_goes_as_chunks_and_the_global_model_comes_back_on_the_robots_topic(
    swarm, make_node
):
    # Prepare: the aggregator's side of the chunked transfer, in a test node.
    node, robot = swarm()
    server = make_node("server_side")
    robot.executor.add_node(server)
    uploads: list[bytes] = []
    ReliableReceiver(server, topics.MODEL_UPLOAD, uploads.append)
    download = ReliableSender(server, topics.robot_download_topic(0, topics.GLOBAL_MODEL))
    robot.spin_until(download.matched, "the robot's download receiver")

    # Execute: the robot ends its first episode and uploads; the server answers round 1.
    robot.spin_until(lambda: uploads, "robot 0's upload, reassembled from chunks")
    robot.spin_until(lambda: node.transfers["delivered"] == 1, "the upload acknowledged")
    upload = wire.decode(uploads[0], expected_kind=wire.Kind.MODEL_UPLOAD)
    waiting = node.controller.phase
    average = {name: tensor + 0.25 for name, tensor in upload.tensors.items()}
    model = wire.GlobalModel(round=1, strategy="flddpg", tensors=average, contributors=(0,))
    outcomes: list[transfer.Outcome] = []
    download.send(wire.encode(model), deadline_s=10.0, on_result=outcomes.append)
    robot.spin_until(lambda: node.applied[topics.GLOBAL_MODEL] == 1, "the model merged")
    robot.spin_until(lambda: outcomes, "the download's outcome")

    # Assert: only chunk topics carried it, the robot merged exactly the global model and went on.
    assert (upload.robot_id, upload.round) == (0, 1)
    assert waiting is Phase.AWAITING_SYNC
    assert outcomes == [transfer.Outcome.DELIVERED]
    weights = node.controller.agent.get_weights()
    for name, tensor in average.items():
        np.testing.assert_array_equal(weights[name], tensor)
    assert node.controller.phase is not Phase.AWAITING_SYNC
    assert node.received[topics.GLOBAL_MODEL] == 1 and not node.rejected
    assert server.count_publishers(topics.MODEL_UPLOAD) == 0
    assert server.count_publishers(topics.chunks_topic(topics.MODEL_UPLOAD)) == 1
    assert server.count_subscribers(topics.GLOBAL_MODEL) == 0


def test_a_failed_upload_does_not_stop_the_robot(swarm):
    # Prepare: nobody receives uploads; a round timeout of 1 s gives the robot 2 s of patience.
    node, robot = swarm(
        overrides=[*FLDDPG_EVERY_EPISODE, "federated.round_timeout_s=1.0"],
        transfer_deadline_s=0.5,
    )

    # Execute
    robot.spin_until(
        lambda: node.controller.episodes_done >= 2 and node.transfers["failed"] >= 1,
        "a failed upload, then another episode",
    )

    # Assert: the upload was reported failed, the round given up, and the robot learnt on.
    assert node.transfers["delivered"] == 0
    assert node.controller.sync_timeouts >= 1
    assert node.controller.strategy.last_applied_round == 0


def test_bad_transport_parameters_are_refused_with_their_name(rclpy_context):
    with pytest.raises(ParameterError, match="'transport' must be one of"):
        AgentNode(context=rclpy_context, parameter_overrides=[Parameter("transport", value="udp")])
    with pytest.raises(ParameterError, match="'transfer_deadline_s' must be a finite number > 0"):
        AgentNode(
            context=rclpy_context,
            parameter_overrides=[Parameter("transfer_deadline_s", value=0.0)],
        )


@pytest.mark.slow
def test_the_process_exits_2_naming_a_bad_transport(tmp_path):
    env = dict(os.environ)  # the isolated domain
    packages = ("fl_swarm_msgs_py", "fl_swarm_agent")
    env["PYTHONPATH"] = os.pathsep.join(
        [*(str(REPO / p) for p in packages), env.get("PYTHONPATH", "")]
    )
    env["ROS_LOG_DIR"] = str(tmp_path)
    command = [sys.executable, "-m", "fl_swarm_agent.agent_node", "--ros-args"]

    result = subprocess.run(
        [*command, "-p", "transport:=carrier_pigeon"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )

    assert result.returncode == 2, result.stdout + result.stderr
    assert "parameter 'transport' must be one of ('dds', 'chunked')" in result.stderr
    assert "Traceback" not in result.stderr
