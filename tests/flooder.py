"""A flooder node for graph tests and benchmarks: records the swarm's genuine federated traffic
and publishes every kind of bad message of :mod:`hostile` on every federated topic, at a rate.

Used by ``tests/test_graph_hostile.py`` (a whole training run under the flood) and
``benchmarks/bench_flood.py`` (the rates a run survives). :func:`held_until` holds the sim node,
which drives every step, until the flood reaches every reader.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
from hostile import FEDERATED_TOPICS, REPLAYED_TOPICS, hostile_payloads, resolve
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from std_msgs.msg import UInt8MultiArray

from fl_swarm_agent.config import AgentConfig
from fl_swarm_bringup.supervisor import ProcessSpec
from fl_swarm_msgs_py import topics, wire
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

from graph_wait import wait_for_subscribers

MATCH_TIMEOUT_S = 60.0
"""How long the flooder may take to match every reader before the test calls it a setup error."""


class Flooder:
    """Records the genuine federated traffic and floods every federated topic with bad input.

    It hears its own publications too; those are recognised by their digest and not recorded.
    Replays start once a genuine upload, global model and round status are on record: the
    latest genuine payload of each such topic is replayed.
    """

    def __init__(self, context: object, config: AgentConfig, rng: np.random.Generator) -> None:
        robots = config.training.num_robots
        self.node = rclpy.create_node("flooder", context=context)
        self.config = config
        self.rng = rng
        self.pubs = {
            topic: self.node.create_publisher(UInt8MultiArray, topic, FEDERATED_TOPIC_QOS[topic])
            for topic in FEDERATED_TOPICS
        }
        self.genuine: dict[str, list[bytes]] = {topic: [] for topic in FEDERATED_TOPICS}
        self.sent: Counter[str] = Counter()
        """Hostile messages published, per "<topic> <what>"."""
        self.sent_matched: Counter[str] = Counter()
        """The same, counting only those published while every reader the graph has on that
        topic was matched (``readers``); before, a volatile message reaches nobody."""
        self.readers = {
            topic: 1 if topic in (topics.MODEL_UPLOAD, topics.EXPERIENCE_UPLOAD) else robots
            for topic in FEDERATED_TOPICS
        }
        self.replays: Counter[str] = Counter()
        """Replays of genuine traffic published, per topic."""
        self.matched_after_s: dict[str, float] = {}
        """Per topic, when (seconds into the flood) every graph reader was first matched."""
        self._started = time.monotonic()
        self.flood_s = 0.0
        """How long the flood lasted."""
        self._replayed_topics: set[str] = set()
        self._mine: set[bytes] = set()
        self._collecting = 1
        for topic in FEDERATED_TOPICS:
            profile = FEDERATED_TOPIC_QOS[topic]
            self.node.create_subscription(
                UInt8MultiArray,
                topic,
                lambda msg, topic=topic: self._record(topic, from_ros(msg)),
                # Deep: the flood comes back to this reader too and must not push genuine
                # traffic out before it is recorded.
                QoSProfile(
                    history=profile.history,
                    depth=1000,
                    reliability=profile.reliability,
                    durability=profile.durability,
                ),
            )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        for publisher in self.pubs.values():
            wait_for_subscribers(publisher)  # its own reader: the graph's come on top
        self.catalogue = hostile_payloads(config, rng, self.current_round)

    def matched_everywhere(self) -> bool:
        """Whether every topic has had all of the graph's readers matched."""
        return len(self.matched_after_s) == len(FEDERATED_TOPICS)

    def current_round(self) -> int:
        """The round the aggregator collects, as its genuine statuses say."""
        return self._collecting

    def _record(self, topic: str, payload: bytes) -> None:
        if hashlib.blake2b(payload).digest() in self._mine:
            return
        self.genuine[topic].append(payload)
        if topic == topics.ROUND_STATUS:
            status = wire.decode(payload)
            assert isinstance(status, wire.RoundStatus)
            after = status.round + 1 if status.state == "aggregated" else status.round
            self._collecting = max(self._collecting, after)

    def _latest(self, topic: str) -> bytes:
        return self.genuine[topic][-1]

    def _send_next(self) -> None:
        available = {t for t in REPLAYED_TOPICS if self.genuine[t]}
        if available != self._replayed_topics:
            # Genuine traffic on record on another topic: from now on replay it as well (each
            # topic as soon as the flooder has seen it: on a loaded machine its reader may match
            # a node's writer only after that node's first messages).
            replays = {t: (lambda t=t: self._latest(t)) for t in available}
            self.catalogue = hostile_payloads(self.config, self.rng, self.current_round, replays)
            self._replayed_topics = available
        topic, what, payload = self.catalogue[self.sent.total() % len(self.catalogue)]
        data = resolve(payload)
        self._mine.add(hashlib.blake2b(data).digest())
        publisher = self.pubs[topic]
        matched = publisher.get_subscription_count() >= 1 + self.readers[topic]
        if matched and topic not in self.matched_after_s:
            self.matched_after_s[topic] = time.monotonic() - self._started
        publisher.publish(to_ros(data))
        self.sent[f"{topic} {what}"] += 1
        self.sent_matched[f"{topic} {what}"] += matched
        if what == "replayed_round":
            self.replays[topic] += 1

    def flood_until(
        self,
        over: Callable[[], bool],
        rate_hz: float,
        timeout_s: float,
        on_matched: Callable[[], None],
    ) -> None:
        """Publish ``rate_hz`` hostile messages per second until ``over()`` (polled at 10 Hz);
        call ``on_matched()`` once, when every reader of the graph is matched."""
        started = self._started = time.monotonic()
        next_poll = started
        told = False
        while True:
            now = time.monotonic()
            assert now - started < timeout_s, f"the run did not end within {timeout_s:.0f} s"
            if now >= next_poll:
                if over():
                    self.flood_s = now - started
                    return
                if not told and self.matched_everywhere():
                    on_matched()
                    told = True
                assert told or now - started < MATCH_TIMEOUT_S, (
                    f"setup: within {MATCH_TIMEOUT_S:.0f} s the flooder matched all readers "
                    f"only on {self.matched_after_s} (seconds into the flood)"
                )
                next_poll = now + 0.1
            # At most 0.1 s at a time, so a rate above what this process reaches (the top rate)
            # still polls and reads.
            publishing_until = time.monotonic() + 0.1
            while (
                self.sent.total() < (now - started) * rate_hz
                and time.monotonic() < publishing_until
            ):
                self._send_next()
            # Read for a while, not one callback: the flood echoes back to this reader at the
            # flood's rate, and one callback per loop let the echoes queue up on a loaded
            # machine until genuine traffic (to replay) was never read.
            reading_until = time.monotonic() + 0.02
            while time.monotonic() < reading_until:
                self.executor.spin_once(timeout_sec=0.002)

    def sent_on(self, topic: str) -> int:
        return sum(n for key, n in self.sent.items() if key.startswith(f"{topic} "))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def held_until(gate: Path) -> Callable[[ProcessSpec], ProcessSpec]:
    """A ``train_graph`` placement that starts the sim node only once ``gate`` exists."""

    def place(spec: ProcessSpec) -> ProcessSpec:
        if spec.name != "sim_node":
            return spec
        wait = 'while [ ! -e "$0" ]; do sleep 0.05; done; exec "$@"'
        return dataclasses.replace(spec, argv=["/bin/sh", "-c", wait, str(gate), *spec.argv])

    return place
