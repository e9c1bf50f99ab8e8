"""Planar poses in ROS messages: yaw ↔ quaternion, one formula for every node.

The sim node, the localiser and the agent all convert through these two functions, and the
in-process runner applies the same round trip, so a pose means bit for bit the same thing on
every path.
"""

from __future__ import annotations

import math


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` [rad] about +z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] in (-π, π] of a quaternion (its rotation about +z; tilt is ignored)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def transmitted_yaw(yaw: float) -> float:
    """``yaw`` after the trip through a message's quaternion, as a receiving node reads it."""
    return quaternion_to_yaw(*yaw_to_quaternion(yaw))
