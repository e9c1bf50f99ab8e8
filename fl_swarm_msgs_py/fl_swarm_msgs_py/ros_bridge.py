"""Payload bytes to and from std_msgs/UInt8MultiArray, the message every federated topic uses.

Measured on a 2.2 MB payload (benchmarks/bench_wire.py prints the current numbers):
``msg.data = ndarray`` iterates element by element in the generated setter (~130 ms), and
``msg.data = bytes`` is as slow once ``ROS_PYTHON_CHECK_FIELDS=1`` turns field checks on;
an ``array.array('B')`` is a memcpy and takes the setter's fast path either way (<1 ms).
Received messages hold an ``array.array('B')``, so ``bytes(msg.data)`` is one memcpy too.
"""

from __future__ import annotations

import array

from std_msgs.msg import UInt8MultiArray


def to_ros(payload: bytes | bytearray | memoryview) -> UInt8MultiArray:
    """A ``UInt8MultiArray`` whose ``data`` holds ``payload`` (layout left empty)."""
    data = array.array("B")
    data.frombytes(payload)
    msg = UInt8MultiArray()
    msg.data = data
    return msg


def from_ros(msg: UInt8MultiArray) -> bytes:
    """The payload bytes of a received (or locally built) ``UInt8MultiArray``."""
    return bytes(msg.data)
