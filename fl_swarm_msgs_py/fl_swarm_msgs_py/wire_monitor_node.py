"""wire_monitor: log the header, size and decode result of every federated message.

A debugging tool: ``ros2 run fl_swarm_msgs_py wire_monitor`` subscribes to the swarm-wide
federated topics with their own QoS (so it also receives the latched global model and round
status), decodes each payload fully and logs one line per message, or the reason it was
rejected. Rejections are counted per reason and summarised when the node stops.
"""

from __future__ import annotations

import sys
from collections import Counter
from dataclasses import dataclass
from functools import partial

import rclpy
import rclpy.logging
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import UInt8MultiArray

from fl_swarm_msgs_py import wire
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros


@dataclass(frozen=True)
class MonitorConfig:
    topics: tuple[str, ...]
    """Federated topics to watch (absolute names from fl_swarm_msgs_py.topics)."""
    max_bytes: int
    """Payloads larger than this are rejected unread [bytes]."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.topics) - set(FEDERATED_TOPIC_QOS))
        if unknown or not self.topics:
            raise ValueError(
                f"topics must be a non-empty subset of {sorted(FEDERATED_TOPIC_QOS)}, "
                f"unknown: {unknown}"
            )
        if self.max_bytes <= 0:
            raise ValueError(f"max_bytes must be positive, got {self.max_bytes}")


class WireMonitorNode(Node):
    def __init__(self, **kwargs: object) -> None:
        super().__init__("wire_monitor", **kwargs)
        self.config = MonitorConfig(
            topics=tuple(
                self.declare_parameter(
                    "topics",
                    list(FEDERATED_TOPIC_QOS),
                    ParameterDescriptor(description="Federated topics to watch."),
                ).value
            ),
            max_bytes=self.declare_parameter(
                "max_bytes",
                wire.DEFAULT_MAX_BYTES,
                ParameterDescriptor(description="Reject payloads larger than this [bytes]."),
            ).value,
        )
        self.accepted = 0
        self.rejected: Counter[wire.RejectReason] = Counter()
        for topic in self.config.topics:
            self.create_subscription(
                UInt8MultiArray,
                topic,
                partial(self._on_message, topic),
                FEDERATED_TOPIC_QOS[topic],
            )
        self.get_logger().info(f"watching {', '.join(self.config.topics)}")

    def _on_message(self, topic: str, msg: UInt8MultiArray) -> None:
        payload = from_ros(msg)
        kind = wire.KIND_BY_TOPIC[topic]
        try:
            header = wire.peek_header(payload, max_bytes=self.config.max_bytes)
            message = wire.decode(payload, max_bytes=self.config.max_bytes, expected_kind=kind)
        except wire.WireFormatError as error:
            self.rejected[error.reason] += 1
            self.get_logger().warning(
                f"{topic}: rejected {len(payload)} B: {error} "
                f"[accepted {self.accepted}, rejected {self.rejected.total()}]",
                throttle_duration_sec=1.0,
            )
            return
        self.accepted += 1
        tensor_bytes = sum(array.nbytes for array in message.tensors.values())
        self.get_logger().info(
            f"{topic}: {wire.describe(header)} tensors={len(message.tensors)} "
            f"({tensor_bytes} B decoded) [accepted {self.accepted}, "
            f"rejected {self.rejected.total()}]"
        )

    def summary(self) -> str:
        reasons = ", ".join(f"{reason.value}={n}" for reason, n in sorted(self.rejected.items()))
        return f"accepted {self.accepted}, rejected {self.rejected.total()} ({reasons or 'none'})"

    def destroy_node(self) -> None:
        # After Ctrl-C the context is already shut down and the node's logger (or any child of
        # it) would fail to publish to /rosout; a logger outside the node's tree writes to the
        # console only.
        if self.context.ok():
            logger = self.get_logger()
        else:
            logger = rclpy.logging.get_logger(f"{self.get_logger().name}_summary")
        logger.info(f"stopped: {self.summary()}")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(WireMonitorNode, name="wire_monitor", args=args)


if __name__ == "__main__":
    sys.exit(main())
