# mypy: disable-error-code="no-untyped-call"
"""The QoS profile of every kind of topic, chosen by name in one place.

- Sensor streams (scan, pose, camera): best effort, keep the latest few; a late sample is useless.
- Commands and federated traffic: reliable, so a velocity command or a model is never silently
  dropped between matched endpoints.
- Latest-state topics (goal, round status, global model): transient local, so a late joiner still
  gets the current value.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

SENSOR_QOS: QoSProfile = qos_profile_sensor_data
"""scan, pose, camera image and info: best effort, volatile, keep last 5."""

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

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/clock, as rclpy's own time source subscribes to it."""
