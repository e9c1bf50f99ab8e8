# mypy: disable-error-code="no-untyped-call"
"""The QoS profile of every kind of topic, chosen by name in one place.

- Sensor streams (scan, pose, camera): best effort, keep the latest few; a late sample is useless.
- Commands and federated traffic: reliable, so a velocity command or a model is never silently
  dropped between matched endpoints.
- Latest-state topics (goal, round status, global model): transient local, so a late joiner still
  gets the current value.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from fl_swarm_msgs_py import topics

SENSOR_QOS: QoSProfile = qos_profile_sensor_data
"""scan, pose, camera image and info: best effort, volatile, keep last 5."""

LOCKSTEP_SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""scan and pose of the lockstep sim: a step waits for every robot's answer to them, so a lost
one stalls the swarm for the sim's whole step timeout. A flood on any topic overruns the
participants' shared receive buffers and drops best-effort samples (lockstep steps went
unanswered in ``tests/test_graph_hostile.py`` at the flooder's top rate); reliable ones are
repaired."""


def sensor_qos(lockstep: bool) -> QoSProfile:
    """The scan and pose profile: reliable in lockstep, the drivers' sensor-data QoS otherwise
    (a reliable reader would not match a best-effort lidar driver)."""
    return LOCKSTEP_SENSOR_QOS if lockstep else SENSOR_QOS


CAMERA_FRAME_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""The sim's overhead camera: a 2 MB best-effort frame is cut into ~32 fragments and lost
whole if one is, which on a loaded host was most frames; a reliable writer repairs them, keeps
only the latest, and still matches best-effort readers (a camera driver's usual QoS)."""

LATEST_FRAME_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=SENSOR_QOS.reliability,
    durability=SENSOR_QOS.durability,
)
"""A best-effort camera reader with a queue of one: a frame arriving while the previous one is
processed replaces the waiting one, so only the latest frame is ever processed."""

DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/diagnostics, as diagnostic_updater publishes it (reliable, keep last 10)."""

TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/tf, as tf2_ros's TransformBroadcaster publishes it (reliable, keep last 100)."""

COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""cmd_vel: reliable, a small queue."""

LATEST_STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""goal and round status: a late joiner receives the latest value."""

FEDERATED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=16,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Model and experience uploads: reliable; deep enough for one upload per robot of a swarm."""

GLOBAL_MODEL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Global model and shared-experience downloads: the latest one reaches late joiners too."""

TRANSFER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=64,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""Chunks and acks of ``transfer_ros``: best effort, because the transfer layer acknowledges and
retransmits itself (a reliable writer would repair the same loss twice and block on it)."""

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/clock, as rclpy's own time source subscribes to it."""

FEDERATED_TOPIC_QOS: Mapping[str, QoSProfile] = MappingProxyType(
    {
        topics.MODEL_UPLOAD: FEDERATED_QOS,
        topics.EXPERIENCE_UPLOAD: FEDERATED_QOS,
        topics.GLOBAL_MODEL: GLOBAL_MODEL_QOS,
        topics.EXPERIENCE_DOWNLOAD: GLOBAL_MODEL_QOS,
        topics.ROUND_STATUS: LATEST_STATE_QOS,
    }
)
"""The profile of each swarm-wide federated topic; publishers and subscribers both use it."""

READER_DEPTH = 16
"""Queue of a federated subscription: its writer may keep one sample (the latest state), but a
reader keeping one would lose a genuine download whenever any other message on the topic (a
status burst, a flood of junk) arrives before its callback runs; it must count those instead.

Every publisher on a topic shares a keyless topic's one instance, so a flood faster than a node
takes messages still pushes genuine ones out (``benchmarks/bench_flood.py``); robots and the
aggregator send those again until they are known to have arrived (``redelivery``). KEEP_ALL
would lose none, but holds up to 5,000 samples (11 GB of paper-size models) and processes them
in arrival order. docs/links-and-security.md states the limit."""

FEDERATED_READER_QOS: Mapping[str, QoSProfile] = MappingProxyType(
    {
        topic: QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=max(profile.depth, READER_DEPTH),
            reliability=profile.reliability,
            durability=profile.durability,
        )
        for topic, profile in FEDERATED_TOPIC_QOS.items()
    }
)
"""What a subscriber of each federated topic uses: the writer's policies, a deeper queue."""
