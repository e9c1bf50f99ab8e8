"""Training is unaffected by hostile input: a flooded graph run learns exactly as a clean run.

The lockstep graph takes exactly the in-process run's decisions (``test_graph.py``). Here a
flooder node in the test process records the swarm's genuine federated traffic and publishes
junk, truncated, wrong-kind, mis-shaped, future-round, unknown-robot and replayed payloads on
all five federated topics for the whole run, and the run must still produce the clean
in-process run's per-episode rewards, final weights and robot-side bytes, bit for bit, while
the aggregator and the agents count what they refused.

The sim node, which drives every step, starts only once the flooder has matched every reader of
the aggregator and the agents: on a loaded CI machine discovery once took longer than the whole
8 s run, and the flood reached no node.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import hashlib
import re
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from std_msgs.msg import UInt8MultiArray

from fl_swarm_agent.budget import cycle_bytes
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_aggregator.server_checkpoint import LEDGER_CSV, REJECTIONS_CSV
from fl_swarm_bringup import training
from fl_swarm_bringup.reports import load_episodes, load_transfers
from fl_swarm_bringup.run_config import RunConfig
from fl_swarm_bringup.supervisor import ProcessSpec
from fl_swarm_msgs_py import topics, wire
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

from graph_wait import wait_for_subscribers

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hostile import FEDERATED_TOPICS, REPLAYED_TOPICS, hostile_payloads, resolve
from swarm_runs import TINY, final_weights, run_config, training_over

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DOWNLOAD_TOPICS = (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD, topics.ROUND_STATUS)
FLOOD_RATE_HZ = 200.0
"""Hostile messages per second, over all five topics (the node-level flood test's rate)."""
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
                    return
                if not told and self.matched_everywhere():
                    on_matched()
                    told = True
                assert told or now - started < MATCH_TIMEOUT_S, (
                    f"setup: within {MATCH_TIMEOUT_S:.0f} s the flooder matched all readers "
                    f"only on {self.matched_after_s} (seconds into the flood)"
                )
                next_poll = now + 0.1
            while self.sent.total() < (now - started) * rate_hz:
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


def budget_overrides() -> list[str]:
    """A budget the clean run fits with half a cycle to spare (it needs two cycles per robot),
    so one upload charged to a robot that it did not send gets its next genuine one refused;
    and a short round timeout, so a refused robot costs the test seconds, not minutes (rounds
    that close on their quorum, as a clean run's do, never wait for it)."""
    config = apply_overrides(
        AgentConfig(), [*TINY, "training.num_robots=2", "training.steps_per_episode=40"]
    )
    cycle = cycle_bytes("flddpg", 1, config, wire.Encoding(config.federated.encoding)).total
    return [f"federated.budget_bytes={2 * cycle + cycle // 2}", "federated.round_timeout_s=3.0"]


def server_charges(run: RunConfig) -> list[tuple[int, str, int, int]]:
    """The aggregator's ledger journal as sorted (robot, direction, round, bytes)."""
    with open(run.run_dir / "aggregator" / LEDGER_CSV, newline="") as stream:
        return sorted(
            (int(r["robot_id"]), r["direction"], int(r["round"]), int(r["bytes"]))
            for r in csv.DictReader(stream)
        )


def rejections(run: RunConfig) -> Counter[tuple[str, str]]:
    """The aggregator's rejection journal, counted per (topic, reason)."""
    with open(run.run_dir / "aggregator" / REJECTIONS_CSV, newline="") as stream:
        return Counter((row["topic"], row["reason"]) for row in csv.DictReader(stream))


def agent_rejections(run: RunConfig, robot: int) -> Counter[str]:
    """What an agent refused, per reason, from the summary it logs when it stops."""
    log = (run.run_dir / "logs" / f"agent_node_{robot}.log").read_text()
    summaries = re.findall(r"rejected federated messages: (\{.*\})", log)
    assert len(summaries) == 1, f"agent {robot} logged {len(summaries)} rejection summaries"
    return Counter(ast.literal_eval(summaries[0]))


@pytest.mark.parametrize(
    "budget", [pytest.param([], id="unlimited"), pytest.param(budget_overrides(), id="budget")]
)
def test_a_flood_of_hostile_messages_leaves_the_learning_curve_exactly_as_a_clean_run(
    tmp_path, request, ros_domain_id, budget
):
    # Prepare: the same FLDDPG configuration, flooded through ROS and clean in one process.
    # test_graph.py's sizes: 2 robots, 2 episodes of 40 steps, a round after each.
    # With a budget, an upload charged in a robot's name would get its genuine ones refused.
    flooded = run_config(tmp_path, "flooded", 2, 2, 40, *budget)
    clean = run_config(tmp_path, "clean", 2, 2, 40, *budget)
    # The flooder's own context on the graph's domain, whatever domain the session's context
    # was made on (in a clean-clone CI run the junk once reached no node at all).
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    request.addfinalizer(lambda: context.try_shutdown())
    flooder = Flooder(context, flooded.learning, np.random.default_rng(7))
    failure: list[BaseException] = []

    gate = tmp_path / "flood_reaches_every_reader"

    def train() -> None:
        try:
            training.train_graph(
                flooded, resume=False, domain_id=ros_domain_id, place=held_until(gate)
            )
        except BaseException as error:
            failure.append(error)

    thread = threading.Thread(target=train)
    # Execute: the flood starts before the nodes do and lasts until training is over; the
    # first step waits until it reaches every node.
    thread.start()
    try:
        flooder.flood_until(
            lambda: training_over(flooded) or not thread.is_alive(),
            FLOOD_RATE_HZ,
            80.0 + MATCH_TIMEOUT_S,
            on_matched=gate.touch,
        )
        while thread.is_alive():
            flooder.executor.spin_once(timeout_sec=0.05)
    finally:
        gate.touch()  # after a failure too: a held sim node would keep the run from ending
        thread.join(timeout=30)
        flooder.close()
    training.train_in_process(clean)
    # Assert: both rounds closed with both robots, not by a timeout the flood caused (with a
    # budget: not without a robot whose genuine upload was refused as over budget because
    # hostile ones were charged to it).
    aggregator_log = (flooded.run_dir / "logs" / "aggregator_node.log").read_text()
    for round_ in (1, 2):
        assert f"round {round_} closed by quorum with [0, 1]" in aggregator_log
    assert not failure, failure
    # The flood ran the whole time, every kind of bad message on every topic.
    print(f"sent {flooder.sent.total()} hostile messages: {dict(flooder.sent)}")
    print(f"flooder matched every reader after (s): {flooder.matched_after_s}")
    kinds = {(t, w) for t, w, _ in flooder.catalogue if w != "replayed_round"}
    assert kinds <= {tuple(key.split(" ")) for key in flooder.sent}
    assert {t for t, _ in kinds} == set(FEDERATED_TOPICS)
    # Replays need genuine traffic the flooder has read first; on a loaded CI machine its reader
    # has matched the nodes' writers only after training ended (replays are asserted exactly in
    # tests/test_federated_security.py), so here they are reported, not required.
    print(f"replays of genuine traffic: {dict(flooder.replays)}")
    # The learning curve, the final weights and every robot's bytes are the clean run's.
    flooded_rewards = [(e.robot_id, e.episode, e.reward) for e in load_episodes(flooded.run_dir)]
    clean_rewards = [(e.robot_id, e.episode, e.reward) for e in load_episodes(clean.run_dir)]
    assert len(clean_rewards) == 4
    assert flooded_rewards == clean_rewards
    for robot in range(2):
        a = final_weights(flooded.run_dir, flooded.learning, robot)
        b = final_weights(clean.run_dir, clean.learning, robot)
        assert all(np.array_equal(a[k], b[k]) for k in a), f"robot {robot} weights differ"
    flooded_bytes, clean_bytes = (
        sorted((t.robot_id, t.direction, t.round, t.bytes) for t in load_transfers(r.run_dir))
        for r in (flooded, clean)
    )
    assert flooded_bytes == clean_bytes and len(clean_bytes) == 8
    # The aggregator charged the robots exactly what they charged themselves: nothing hostile.
    assert server_charges(flooded) == clean_bytes
    # The aggregator refused the bad uploads, each under its reason, on both upload topics,
    # and counted most of those sent while it was matched: not all, as the last ones may still
    # be queued when it stops, or, on a loaded machine, pushed out of its 16-deep reader queue
    # (test_federated_security.py accounts for every message, in one process). With a budget,
    # uploads in the name of a robot that has spent it are refused as over budget.
    refused = rejections(flooded)
    print(f"aggregator rejected {dict(refused)}")
    for reason in (
        "wire_bad_magic",
        "wire_truncated",
        "wire_unexpected_kind",
        "unknown_robot",
        "bad_tensors",
    ):
        assert refused[(topics.MODEL_UPLOAD, reason)] > 0, f"aggregator counted no {reason}"
    assert refused[(topics.EXPERIENCE_UPLOAD, "wrong_kind")] > 0
    # A replayed upload is refused as late or duplicate, if the flooder had read a genuine one
    # to replay while the aggregator listened (not always on a loaded machine, see above).
    replayed = sum(refused[(topics.MODEL_UPLOAD, r)] for r in ("late", "duplicate"))
    if flooder.sent_matched[f"{topics.MODEL_UPLOAD} replayed_round"]:
        assert replayed > 0, "no replayed upload was refused"
    for topic in (topics.MODEL_UPLOAD, topics.EXPERIENCE_UPLOAD):
        reached = sum(n for k, n in flooder.sent_matched.items() if k.startswith(f"{topic} "))
        counted = sum(n for (t, _), n in refused.items() if t == topic)
        print(f"{topic}: {reached} hostile messages sent while matched, {counted} rejected")
        # Its readers are 16 deep too and drop junk under the flood, as the agents' do (below):
        # an idle clean-clone CI run counted 128 of 296.
        assert reached / 4 <= counted <= flooder.sent_on(topic)
    # Each agent refused the bad downloads under their reasons; a replayed round status is the
    # one hostile message an agent does not count (a status is never applied or rejected).
    counted_downloads = [
        key
        for key in flooder.sent_matched
        if key.split(" ")[0] in DOWNLOAD_TOPICS and key != f"{topics.ROUND_STATUS} replayed_round"
    ]
    reached = sum(flooder.sent_matched[key] for key in counted_downloads)
    sent = sum(flooder.sent[key] for key in counted_downloads)
    for robot in range(2):
        refused_here = agent_rejections(flooded, robot)
        print(f"agent {robot} rejected {dict(refused_here)} of {reached} sent while matched")
        for reason in (
            "bad_magic",
            "truncated",
            "unexpected_kind",
            "tensor_mismatch",
            "wrong_round",
            "wrong_kind",
        ):
            assert refused_here[reason] > 0, f"agent {robot} counted no {reason}"
        # Under a flood the agents' readers drop junk they cannot take in time (16 deep): a
        # clean-clone CI run counted 136 of 304 and 98 of 284 sent while matched.
        assert reached / 4 <= refused_here.total() <= sent
