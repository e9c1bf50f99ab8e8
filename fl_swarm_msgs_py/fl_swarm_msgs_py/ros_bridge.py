"""Payload bytes to and from std_msgs/UInt8MultiArray, the message every federated topic uses.

Measured on a 2.2 MB payload (benchmarks/bench_wire.py measures it again): the generated
setter iterates element by element over an ndarray (``msg.data = ndarray``: 130-400 ms,
depending on load), and over bytes too once ``ROS_PYTHON_CHECK_FIELDS=1`` turns field checks on
(~300 ms). An ``array.array('B')`` is built by one memcpy and stored as is with checks on, so
``to_ros`` costs < 1 ms either way. Received messages hold an ``array.array('B')``, so
``bytes(msg.data)`` is one memcpy (~0.2 ms); ``np.frombuffer(msg.data)`` is a zero-copy view,
but safetensors parses only ``bytes``, so ``from_ros`` makes the one copy.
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
