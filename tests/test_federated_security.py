"""Authenticated and hostile federated traffic against a real agent node and aggregator node.

Both nodes run in this process on the session's isolated domain, spun by one executor with a
fake robot (its scan, pose and goal: :mod:`fake_robot`) and an intruder node that publishes on
every federated topic. Every wait is on a condition.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import UInt8MultiArray

from fl_swarm_agent.agent_node import AgentNode
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_aggregator.aggregator_node import AggregatorNode
from fl_swarm_msgs_py import topics, wire
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

from fake_robot import FakeRobot
from graph_wait import wait_for_subscribers

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hostile import FEDERATED_TOPICS, global_model, hostile_payloads, resolve, upload

pytestmark = pytest.mark.ros

LEARNING = [
    "network.hidden_sizes=[16,16]",
    "ddpg.batch_size=8",
    "ddpg.learning_starts=8",
    "training.steps_per_episode=5",
    "training.episodes=1000",
    "federated.strategy=flddpg",
    "federated.sync_period=1",
    "federated.budget_bytes=0",
]
WAIT_S = 30.0


def write_key(path: Path, key: bytes) -> Path:
    path.write_bytes(key)
    path.chmod(0o600)
    return path


class Swarm:
    """Agent node (robot 0), aggregator node, fake robot and intruder on one executor."""

    def __init__(self, context: Any, make_node: Any, learning: list[str], **keys: str) -> None:
        self.config: AgentConfig = apply_overrides(AgentConfig(), learning)
        self.executor = SingleThreadedExecutor(context=context)
        self.aggregator = AggregatorNode(
            context=context,
            parameter_overrides=[
                Parameter("overrides", Parameter.Type.STRING_ARRAY, learning),
                Parameter("swarm_key_file", value=keys.get("aggregator_key", "")),
            ],
        )
        self.agent = AgentNode(
            context=context,
            namespace=topics.robot_namespace(0),
            parameter_overrides=[
                Parameter("lockstep", value=False),
                Parameter("overrides", Parameter.Type.STRING_ARRAY, learning),
                Parameter("swarm_key_file", value=keys.get("agent_key", "")),
            ],
        )
        self.intruder = make_node("intruder")
        self.pubs = {
            topic: self.intruder.create_publisher(
                UInt8MultiArray, topic, FEDERATED_TOPIC_QOS[topic]
            )
            for topic in FEDERATED_TOPICS
        }
        self.wire: dict[str, list[bytes]] = {topic: [] for topic in FEDERATED_TOPICS}
        for topic in FEDERATED_TOPICS:
            self.intruder.create_subscription(
                UInt8MultiArray,
                topic,
                lambda msg, topic=topic: self.wire[topic].append(from_ros(msg)),
                FEDERATED_TOPIC_QOS[topic],
            )
        for node in (self.aggregator, self.agent, self.intruder):
            self.executor.add_node(node)
        self.robot = FakeRobot(
            make_node("feeder", namespace=topics.robot_namespace(0)), self.executor
        )
        self.robot.wait_matched()
        for publisher in self.pubs.values():
            wait_for_subscribers(publisher)

    def spin_until(self, condition: Callable[[], bool], what: str, timeout_s: float = WAIT_S):
        self.robot.spin_until(condition, what, timeout_s)

    def send(self, topic: str, payload: bytes) -> None:
        self.pubs[topic].publish(to_ros(payload))

    @property
    def applied_round(self) -> int:
        return self.agent.controller.strategy.last_applied_round

    def close(self) -> None:
        for node in (self.agent, self.aggregator):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def swarm(rclpy_context: Any, make_node: Any) -> Iterator[Callable[..., Swarm]]:
    started: list[Swarm] = []

    def start(learning: list[str], **keys: str) -> Swarm:
        started.append(Swarm(rclpy_context, make_node, learning, **keys))
        return started[-1]

    yield start
    for harness in started:
        harness.close()


# ---------------------------------------------------------------------------------------------


def test_without_the_swarm_key_nothing_gets_into_agent_or_aggregator(swarm, tmp_path):
    # Prepare: two robots, a quorum of two and a long timeout, so round 1 stays open while the
    # real robot 0 waits for its download; the intruder plays robot 1 and the aggregator.
    key = write_key(tmp_path / "swarm.key", b"k" * 32)
    learning = [
        *LEARNING,
        "training.num_robots=2",
        "federated.min_participants=2",
        "federated.round_timeout_s=600",
    ]
    harness = swarm(learning, agent_key=str(key), aggregator_key=str(key))
    config, agent, aggregator = harness.config, harness.agent, harness.aggregator
    harness.spin_until(
        lambda: agent.controller.strategy.last_sent_round == 1, "robot 0's first upload"
    )
    harness.spin_until(
        lambda: aggregator.strategy.collector.payloads.keys() == {0}, "robot 0's upload accepted"
    )
    weights_before = {k: v.copy() for k, v in agent.controller.agent.get_weights().items()}
    forged = {
        "untagged": None,
        "wrong key": b"w" * 32,
    }
    # Execute: forged downloads to the agent, forged uploads of robot 1 to the aggregator, one
    # at a time (the global model topic keeps only the latest sample).
    for count, auth_key in enumerate(forged.values(), start=1):
        harness.send(
            topics.GLOBAL_MODEL, wire.encode(global_model(config, 1, 0.5), auth_key=auth_key)
        )
        harness.send(topics.MODEL_UPLOAD, wire.encode(upload(config, 1, 1, 0.5), auth_key=auth_key))
        harness.spin_until(
            lambda count=count: (
                agent.rejected["auth_failed"] == count
                and aggregator.rejected().get("wire_auth_failed", 0) == count
            ),
            f"forgery {count} rejected on both sides",
        )
    # Assert: rejected as auth_failed, and without effect on either side.
    assert agent.controller.phase == "awaiting_sync"
    assert harness.applied_round == 0
    weights_after = agent.controller.agent.get_weights()
    assert all(np.array_equal(weights_before[k], weights_after[k]) for k in weights_before)
    assert aggregator.strategy.collector.payloads.keys() == {0}
    assert aggregator.strategy.history == []
    # Control: the same upload tagged with the key is robot 1's; the round closes and the real
    # robot merges the real download, both tagged, charged at their tagged size.
    genuine = wire.encode(upload(config, 1, 1, 0.5), auth_key=key.read_bytes())
    harness.send(topics.MODEL_UPLOAD, genuine)
    harness.spin_until(lambda: harness.applied_round == 1, "round 1 merged by robot 0")

    def genuine_downloads() -> list[bytes]:
        # The recorder also saw the forgeries on this topic: keep what the key authenticates.
        found = []
        for payload in harness.wire[topics.GLOBAL_MODEL]:
            try:
                wire.decode(payload, auth_key=key.read_bytes())
            except wire.WireFormatError:
                continue
            found.append(payload)
        return found

    harness.spin_until(genuine_downloads, "the genuine global model on the wire")
    download = genuine_downloads()[-1]
    assert wire.decode(download, auth_key=key.read_bytes()).round == 1
    with pytest.raises(wire.WireFormatError) as failure:
        wire.decode(download, auth_key=b"w" * 32)
    assert failure.value.reason is wire.RejectReason.AUTH_FAILED
    own_upload = next(
        p
        for p in harness.wire[topics.MODEL_UPLOAD]
        if (wire.peek_header(p).robot_id, wire.peek_header(p).round) == (0, 1)
    )
    rows = [r for r in agent.controller.ledger.rows() if r["round"] == 1]
    assert [(r["direction"], r["bytes"]) for r in rows] == [
        ("up", len(own_upload)),
        ("down", len(download)),
    ]
    server_rows = [(r["robot_id"], r["direction"], r["bytes"]) for r in aggregator.ledger.rows()]
    assert (0, "up", len(own_upload)) in server_rows and (0, "down", len(download)) in server_rows


# ---------------------------------------------------------------------------------------------


def test_a_flood_of_hostile_messages_is_counted_and_training_goes_on(swarm):
    # Prepare: robot 0 and a silent robot 1, rounds closing 2 s after robot 0's upload (so
    # robot 1 is a known robot the intruder can impersonate); record a real round off the wire.
    # Robot 0 waits only twice the round timeout for each download: with 0.5 s it merged no
    # round in the 30 s after the flood on a machine loaded by two CI runs and a loaded check.
    learning = [
        *LEARNING,
        "training.num_robots=2",
        "federated.min_participants=1",
        "federated.round_timeout_s=2.0",
    ]
    harness = swarm(learning)
    config, agent, aggregator = harness.config, harness.agent, harness.aggregator

    def recorded(topic: str) -> bool:
        return any(wire.peek_header(p).round == 1 for p in harness.wire[topic])

    harness.spin_until(
        lambda: (
            harness.applied_round >= 1
            and all(map(recorded, (topics.MODEL_UPLOAD, topics.GLOBAL_MODEL, topics.ROUND_STATUS)))
        ),
        "round 1 merged and recorded",
    )
    genuine = {
        topics.MODEL_UPLOAD: next(
            p for p in harness.wire[topics.MODEL_UPLOAD] if wire.peek_header(p).round == 1
        ),
        topics.GLOBAL_MODEL: next(
            p for p in harness.wire[topics.GLOBAL_MODEL] if wire.peek_header(p).round == 1
        ),
        topics.ROUND_STATUS: harness.wire[topics.ROUND_STATUS][0],
    }
    catalogue = hostile_payloads(
        config,
        np.random.default_rng(7),
        lambda: aggregator.strategy.collector.current_round,
        genuine,
    )
    steps_before, round_before = agent.controller.agent.steps, harness.applied_round
    # Execute: 200 bad messages/s for 4 s, cycling over every kind and topic, while it trains.
    sent: Counter[str] = Counter()
    started = time.monotonic()
    rate, duration = 200.0, 4.0
    while (elapsed := time.monotonic() - started) < duration:
        while sum(sent.values()) < elapsed * rate:
            topic, what, payload = catalogue[sum(sent.values()) % len(catalogue)]
            harness.send(topic, resolve(payload))
            sent[f"{topic} {what}"] += 1
        harness.robot.feed()
        harness.executor.spin_once(timeout_sec=0.002)
    flood_round = harness.applied_round
    closed_at_flood_end = len(aggregator.strategy.history)
    # A valid round still completes afterwards.
    harness.spin_until(lambda: harness.applied_round > flood_round, "a round after the flood")
    harness.spin_until(
        lambda: (
            len(aggregator.strategy.history) > closed_at_flood_end
            and sum(aggregator.received.values())
            == aggregator.strategy.collector.counts["accepted"]
            + sum(aggregator.rejected().values())
            + aggregator.repeats.total()
            and all(
                agent.received[t]
                == agent.applied[t] + agent.rejected_by_topic[t] + agent.repeats[t]
                for t in (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD)
            )
            and harness.applied_round == aggregator.strategy.history[-1].round
        ),
        "every message accounted for and the agent up to date",
        timeout_s=10.0,
    )
    # Assert: no crash (a raising callback would have ended spin_once), every received message
    # of the aggregator accepted or counted, every download to the agent merged or counted.
    print(f"sent {sum(sent.values())} hostile messages: {dict(sent)}")
    print(f"aggregator received {dict(aggregator.received)}, rejected {aggregator.rejected()}")
    print(f"agent received {dict(agent.received)}, rejected {dict(agent.rejected)}")
    assert sum(sent.values()) >= 0.95 * rate * duration
    rejected = aggregator.rejected()
    for reason in (
        "wire_bad_magic",
        "wire_truncated",
        "wire_unexpected_kind",
        "late",
        "unknown_robot",
        "bad_tensors",
        "wrong_kind",
    ):
        assert rejected.get(reason, 0) > 0, f"aggregator counted no {reason}"
    for reason in ("bad_magic", "truncated", "unexpected_kind", "tensor_mismatch", "wrong_round"):
        assert agent.rejected[reason] > 0, f"agent counted no {reason}"
    # The bad messages that reached the nodes are a large part of what was sent.
    uploads_sent = sum(n for k, n in sent.items() if k.startswith(topics.MODEL_UPLOAD))
    assert aggregator.received[topics.MODEL_UPLOAD] >= 0.5 * uploads_sent
    # Training went on with only genuine merges: one per round the server closed, every round.
    assert agent.controller.agent.steps > steps_before
    assert harness.applied_round > round_before
    # A download the flood still pushed out of the queue is a round the robot gave up on.
    print(
        f"rounds closed {len(aggregator.strategy.history)}, merged "
        f"{agent.applied[topics.GLOBAL_MODEL]}, given up {agent.controller.sync_timeouts}"
    )
    assert agent.applied[topics.GLOBAL_MODEL] + agent.controller.sync_timeouts == len(
        aggregator.strategy.history
    )
    assert agent.controller.strategy.last_applied_round == aggregator.strategy.history[-1].round
    replay = agent.controller.agent.replay.added_since(0)
    assert all(np.isfinite(values).all() for values in replay.values())


def test_an_upload_and_a_download_lost_on_the_way_are_sent_again(swarm, monkeypatch):
    # Prepare: one robot, so its upload closes each round; it repeats after 0.2 s. The first
    # upload the aggregator takes and the first global model the agent takes are lost, as a
    # flood pushing them out of a 16-deep reader would lose them.
    harness = swarm([*LEARNING, "training.num_robots=1", "federated.resend_period_s=0.2"])
    agent, aggregator = harness.agent, harness.aggregator
    lost: Counter[str] = Counter()
    process_upload, take_download = aggregator._process_upload, agent._take_download

    def lose_first_upload(topic: str, payload: bytes, now: float) -> None:
        if not lost["upload"]:
            lost["upload"] += 1
            return
        process_upload(topic, payload, now)

    def lose_first_model(topic: str, payload: bytes) -> Any:
        if topic == topics.GLOBAL_MODEL and not lost["download"]:
            lost["download"] += 1
            return None
        return take_download(topic, payload)

    monkeypatch.setattr(aggregator, "_process_upload", lose_first_upload)
    monkeypatch.setattr(agent, "_take_download", lose_first_model)

    # Execute
    harness.spin_until(lambda: harness.applied_round >= 1, "round 1 merged")

    # Assert: both losses happened and were repaired by repeats, without the robot giving up.
    assert lost == {"upload": 1, "download": 1}
    assert [c.contributors for c in aggregator.strategy.history[:1]] == [(0,)]
    assert agent.uploads_resent >= 2  # the lost upload, then the ask for the lost download
    assert aggregator.repeats[topics.MODEL_UPLOAD] >= 1
    assert aggregator.answered_repeats["download"] >= 1
    assert agent.controller.sync_timeouts == 0
    assert aggregator.rejected() == {}  # a repeat is neither offered again nor journaled
    # The robot was charged its upload and its download once each.
    assert [(row["direction"], row["round"]) for row in agent.controller.ledger.rows()][:2] == [
        ("up", 1),
        ("down", 1),
    ]
