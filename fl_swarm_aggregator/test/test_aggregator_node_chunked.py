"""The aggregator node with ``transport:=chunked`` on the test's isolated, localhost domain.

A test node plays the robots: a ReliableSender per robot on the upload topic, a ReliableReceiver
on each robot's own download topic, and a DDS subscription to the round status.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fl_swarm_agent.budget import model_tensors
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_msgs_py import topics, transfer, wire

from graph_wait import wait_until

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
TWO_ROBOTS = [
    "network.hidden_sizes=[16, 16]",
    "training.num_robots=2",
    "federated.strategy=flddpg",
    "federated.budget_bytes=0",
]
WAIT_S = 20.0


def upload(config: AgentConfig, robot_id: int, round_: int, fill: float) -> bytes:
    tensors = {
        name: np.full(a.shape, fill, np.float32) for name, a in model_tensors(config).items()
    }
    message = wire.ModelUpload(
        robot_id=robot_id,
        round=round_,
        strategy="flddpg",
        tensors=tensors,
        num_samples=10,
        metrics={},
    )
    return wire.encode(message)


class ChunkedRobots:
    """Robots 0 and 1 on the chunked transport, in one test node; ``listening``: whose download
    topic has a receiver."""

    def __init__(self, make_node: Any, context: Any, listening: tuple[int, ...]) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import UInt8MultiArray

        from fl_swarm_msgs_py.qos import FEDERATED_READER_QOS
        from fl_swarm_msgs_py.ros_bridge import from_ros
        from fl_swarm_msgs_py.transfer_ros import ReliableReceiver, ReliableSender

        self.context = context
        self.node = make_node("chunked_robots")
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.senders = {robot: ReliableSender(self.node, topics.MODEL_UPLOAD) for robot in (0, 1)}
        self.outcomes: dict[int, list[transfer.Outcome]] = {0: [], 1: []}
        self.models: dict[int, list[wire.GlobalModel]] = {robot: [] for robot in listening}
        self.receivers = [
            ReliableReceiver(
                self.node,
                topics.robot_download_topic(robot, topics.GLOBAL_MODEL),
                lambda payload, robot=robot: self.models[robot].append(wire.decode(payload)),
            )
            for robot in listening
        ]
        self.statuses: list[wire.RoundStatus] = []
        self.node.create_subscription(
            UInt8MultiArray,
            topics.ROUND_STATUS,
            lambda msg: self.statuses.append(wire.decode(from_ros(msg))),
            FEDERATED_READER_QOS[topics.ROUND_STATUS],
        )
        self.aggregator: Any = None

    def start(self, **params: Any) -> Any:
        from rclpy.parameter import Parameter

        from fl_swarm_aggregator.aggregator_node import AggregatorNode

        overrides = [
            Parameter(name, Parameter.Type.STRING_ARRAY, value)
            if name == "overrides"
            else Parameter(name, value=value)
            for name, value in {"transport": "chunked", **params}.items()
        ]
        self.aggregator = AggregatorNode(context=self.context, parameter_overrides=overrides)
        self.executor.add_node(self.aggregator)
        for sender in self.senders.values():
            self.spin_until(sender.matched, "the aggregator's upload receiver")
        return self.aggregator

    def send(self, robot: int, payload: bytes) -> None:
        self.senders[robot].send(payload, deadline_s=10.0, on_result=self.outcomes[robot].append)

    def spin_until(self, condition: Any, what: str) -> None:
        wait_until(condition, WAIT_S, what, lambda t: self.executor.spin_once(timeout_sec=t))

    def close(self) -> None:
        if self.aggregator is not None:
            self.executor.remove_node(self.aggregator)
            self.aggregator.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def robots(make_node: Any, rclpy_context: Any) -> Iterator[Any]:
    harnesses: list[ChunkedRobots] = []

    def make(listening: tuple[int, ...] = (0, 1)) -> ChunkedRobots:
        harness = ChunkedRobots(make_node, rclpy_context, listening)
        harnesses.append(harness)
        return harness

    yield make
    for harness in harnesses:
        harness.close()


def test_chunked_uploads_make_a_round_and_each_robot_gets_the_average(robots, tmp_path):
    # Prepare
    config = apply_overrides(AgentConfig(), TWO_ROBOTS)
    harness = robots()
    node = harness.start(overrides=TWO_ROBOTS, run_dir=str(tmp_path))
    payloads = [upload(config, 0, 1, 1.0), upload(config, 1, 1, -0.5)]

    # Execute
    for robot, payload in enumerate(payloads):
        harness.send(robot, payload)
    harness.spin_until(lambda: all(harness.models.values()), "the global model on both topics")
    harness.spin_until(lambda: node.downloads["delivered"] == 2, "both downloads acknowledged")

    # Assert: the usual round (decode, ledger, average), carried by chunks only.
    assert harness.outcomes == {0: [transfer.Outcome.DELIVERED], 1: [transfer.Outcome.DELIVERED]}
    for robot in (0, 1):
        (model,) = harness.models[robot]
        assert model.round == 1 and model.contributors == (0, 1)
        assert all(np.all(t == 0.25) for t in model.tensors.values())
    assert any(s.state == "aggregated" and s.round == 1 for s in harness.statuses)
    assert node.received[topics.MODEL_UPLOAD] == 2 and node.rejected() == {}
    assert node.rx_bytes[topics.MODEL_UPLOAD] == sum(len(p) for p in payloads)
    rows = (tmp_path / "server_ledger.csv").read_text().splitlines()[1:]
    assert len(rows) == 4  # two uploads and two downloads charged
    assert "chunked downloads delivered 2, failed 0" in node.status_line()
    assert harness.node.count_subscribers(topics.MODEL_UPLOAD) == 0
    assert harness.node.count_publishers(topics.GLOBAL_MODEL) == 0


def test_downloads_go_to_contributors_only_and_a_failed_one_is_counted(robots):
    # Prepare: robot 1 has no download receiver; round 2 closes by timeout with robot 0 alone.
    config = apply_overrides(AgentConfig(), TWO_ROBOTS)
    harness = robots(listening=(0,))
    overrides = [*TWO_ROBOTS, "federated.min_participants=1", "federated.round_timeout_s=1.0"]
    node = harness.start(overrides=overrides, poll_period_s=0.05, transfer_deadline_s=1.0)
    to_robot_1 = node._download_senders[topics.GLOBAL_MODEL, 1]

    # Execute
    harness.send(0, upload(config, 0, 1, 1.0))
    harness.send(1, upload(config, 1, 1, 3.0))
    harness.spin_until(lambda: node.downloads["failed"] == 1, "robot 1's download failing")
    harness.send(0, upload(config, 0, 2, 2.0))
    harness.spin_until(lambda: len(harness.models[0]) == 2, "round 2's model for robot 0")
    harness.spin_until(lambda: node.downloads["delivered"] == 2, "both of robot 0's acknowledged")

    # Assert: robot 1 was sent round 1 (failed) but not round 2, which it did not contribute to.
    assert [m.round for m in harness.models[0]] == [1, 2]
    assert harness.models[0][1].contributors == (0,)
    assert node.downloads == {"delivered": 2, "failed": 1}
    assert to_robot_1.sender.active == 0 and len(to_robot_1.results) == 1
    assert "chunked downloads delivered 2, failed 1" in node.status_line()


def test_bad_transport_parameters_are_refused_with_their_name(robots):
    from fl_swarm_aggregator.aggregator_config import AggregatorConfigError

    harness = robots()
    with pytest.raises(AggregatorConfigError, match="'transport' must be one of"):
        harness.start(transport="radio")
    with pytest.raises(AggregatorConfigError, match="'transfer_deadline_s' must be a finite"):
        harness.start(transfer_deadline_s=-1.0)


@pytest.mark.slow
def test_the_process_exits_2_naming_a_bad_transport(tmp_path):
    env = dict(os.environ)  # the isolated domain
    packages = ("fl_swarm_msgs_py", "fl_swarm_agent", "fl_swarm_aggregator")
    env["PYTHONPATH"] = os.pathsep.join(
        [*(str(REPO / p) for p in packages), env.get("PYTHONPATH", "")]
    )
    env["ROS_LOG_DIR"] = str(tmp_path)
    command = [sys.executable, "-m", "fl_swarm_aggregator.aggregator_node", "--ros-args"]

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
