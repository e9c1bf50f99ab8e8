"""Training is unaffected by hostile input: a flooded graph run learns exactly as a clean run.

The lockstep graph takes exactly the in-process run's decisions (``test_graph.py``). Here a
flooder node in the test process records the swarm's genuine federated traffic and publishes
junk, truncated, wrong-kind, mis-shaped, future-round, unknown-robot and replayed payloads on
all five federated topics for the whole run, as fast as it can (``FLOOD_RATE_HZ``), and the run
must still close every round with both robots, merge every download and produce the clean
in-process run's per-episode rewards, final weights and robot-side bytes, bit for bit, while the
aggregator and the agents count what they refused. The flood pushes genuine messages out of
the nodes' 16-deep readers; they come through because robots send an upload again until they
hear that the aggregator holds it or merge its download (``fl_swarm_msgs_py.redelivery``), and
the agents' scans wait behind no junk (``fl_swarm_msgs_py.side_reader``).

The sim node, which drives every step, starts only once the flooder has matched every reader of
the aggregator and the agents: on a loaded CI machine discovery once took longer than the whole
8 s run, and the flood reached no node.
"""

from __future__ import annotations

import ast
import csv
import math
import re
import sys
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rclpy

from fl_swarm_agent.budget import cycle_bytes
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_aggregator.server_checkpoint import LEDGER_CSV, REJECTIONS_CSV
from fl_swarm_bringup import training
from fl_swarm_bringup.reports import load_episodes, load_transfers
from fl_swarm_bringup.run_config import RunConfig
from fl_swarm_msgs_py import topics, wire

sys.path.insert(0, str(Path(__file__).resolve().parent))

from flooder import MATCH_TIMEOUT_S, Flooder, held_until
from hostile import FEDERATED_TOPICS
from swarm_runs import TINY, final_weights, run_config, training_over

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DOWNLOAD_TOPICS = (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD, topics.ROUND_STATUS)
FLOOD_RATE_HZ = math.inf
"""Hostile messages per second over all five topics: as many as the flooder's one Python process
publishes while it shares the two cores with the swarm (the test prints the rate reached;
``benchmarks/bench_flood.py`` records one publisher's rate per topic alone), the highest rate a
local publisher reaches."""
RESEND_PERIOD_S = 0.25
"""``federated.resend_period_s`` of the flooded run. At the top rate few copies of an upload
survive the aggregator's 16-deep reader (with the default 1 s, a budgeted run's robots sent 15
copies for 3 accepted uploads, and a 3 s round closed without one), so a robot repeats it
every quarter second."""
ROUND_TIMEOUT_S = 10.0
"""The budgeted run's round timeout: 40 resend periods, so even if only one copy in five got
through, every copy of an upload would be lost before its round times out with p ≈ 0.8 ** 40
≈ 1e-4."""
RUN_TIMEOUT_S = 120.0
"""How long the flooded run may take (a clean one takes ~20 s on a loaded machine)."""


def budget_overrides() -> list[str]:
    """A budget the clean run fits with half a cycle to spare (it needs two cycles per robot),
    so one upload charged to a robot that it did not send gets its next genuine one refused;
    and a round timeout of ``ROUND_TIMEOUT_S``, so a refused robot costs the test seconds, not
    minutes (rounds that close on their quorum, as a clean run's do, never wait for it)."""
    config = apply_overrides(
        AgentConfig(), [*TINY, "training.num_robots=2", "training.steps_per_episode=40"]
    )
    cycle = cycle_bytes("flddpg", 1, config, wire.Encoding(config.federated.encoding)).total
    return [
        f"federated.budget_bytes={2 * cycle + cycle // 2}",
        f"federated.round_timeout_s={ROUND_TIMEOUT_S}",
    ]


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
    resend = f"federated.resend_period_s={RESEND_PERIOD_S}"
    flooded = run_config(tmp_path, "flooded", 2, 2, 40, *budget, resend)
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
            RUN_TIMEOUT_S + MATCH_TIMEOUT_S,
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
    # Every genuine download merged, once, in order: no robot gave up waiting for one.
    for robot in range(2):
        agent_log = (flooded.run_dir / "logs" / f"agent_node_{robot}.log").read_text()
        merged = re.findall(r"merged GlobalModel of round (\d+)", agent_log)
        assert merged == ["1", "2"], f"agent {robot} merged the downloads of rounds {merged}"
    # The flood ran the whole time, every kind of bad message on every topic.
    total, rate = flooder.sent.total(), flooder.sent.total() / flooder.flood_s
    print(f"flood: {total} hostile messages in {flooder.flood_s:.1f} s, {rate:.0f}/s")
    print(f"sent: {dict(flooder.sent)}")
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
    # The aggregator refused the bad uploads, each under its reason, on both upload topics.
    # With a budget, uploads in the name of a robot that has spent it are refused as over budget.
    # It counts no more than were sent, and the design promises no share of them: its readers
    # keep the last 16 (FEDERATED_READER_QOS), so a message waiting when 16 more arrive is
    # dropped unread, and the last ones may be queued when it stops (test_federated_security.py
    # accounts for every message, in one process).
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
    # A replayed upload is refused as late or duplicate, or taken for the robot's own repeat
    # (same bytes), if the flooder had read a genuine one to replay while the aggregator
    # listened (not always on a loaded machine, see above).
    repeats = re.findall(r"stopped: .*; repeated uploads (\d+)", aggregator_log)
    replayed = sum(refused[(topics.MODEL_UPLOAD, r)] for r in ("late", "duplicate"))
    replayed += int(repeats[0]) if repeats else 0
    if flooder.sent_matched[f"{topics.MODEL_UPLOAD} replayed_round"]:
        assert replayed > 0, "no replayed upload was refused"
    for topic in (topics.MODEL_UPLOAD, topics.EXPERIENCE_UPLOAD):
        reached = sum(n for k, n in flooder.sent_matched.items() if k.startswith(f"{topic} "))
        counted = sum(n for (t, _), n in refused.items() if t == topic)
        print(f"{topic}: {reached} hostile messages sent while matched, {counted} rejected")
        assert 0 < counted <= flooder.sent_on(topic)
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
        assert 0 < refused_here.total() <= sent  # as the aggregator's, above
