# mypy: disable-error-code="no-untyped-call,attr-defined"
"""The chunked transfer of :mod:`fl_swarm_msgs_py.transfer` on ROS topics.

For a federated topic ``T`` (e.g. ``/fl_swarm/model_upload``) chunks travel on
``topics.chunks_topic(T)`` and acks come back on ``topics.acks_topic(T)``, both
``std_msgs/UInt8MultiArray`` with ``TRANSFER_QOS`` (best effort: this layer repairs loss itself).
A :class:`ReliableSender` and a :class:`ReliableReceiver` are plain helpers a node owns: they
create their publisher, subscription and a steady-clock timer on that node, and run in its
executor. Many senders may share one topic with one receiver (robots uploading to the
aggregator); each sender ignores acks of transfers it did not start. One receiver per topic:
acks carry no receiver id, so a second receiver's acks would be taken for the first's.

Their timers run only while there is work (a sender with a transfer in flight, a receiver within
``idle_timeout_s`` of its last chunk): each wake-up of an rclpy executor costs ~0.7 ms of CPU here,
so ten idle 100 Hz timers would take most of a core from the learner.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import UInt8MultiArray

from fl_swarm_msgs_py import topics, transfer
from fl_swarm_msgs_py.qos import TRANSFER_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

DEFAULT_POLL_PERIOD_S = 0.01
ResultCallback = Callable[[transfer.Outcome], None]


class ReliableSender:
    """Sends payloads on ``topic`` as acknowledged chunks; each ends delivered or failed."""

    def __init__(
        self,
        node: Node,
        topic: str,
        *,
        sender: transfer.Sender | None = None,
        poll_period_s: float = DEFAULT_POLL_PERIOD_S,
    ) -> None:
        self.node = node
        self.sender = sender or transfer.Sender()
        self._callbacks: dict[int, ResultCallback | None] = {}
        self.results: list[transfer.TransferResult] = []
        """Every finished transfer, oldest first."""
        self.last_stats: dict[str, object] = {}
        self._publisher = node.create_publisher(
            UInt8MultiArray, topics.chunks_topic(topic), TRANSFER_QOS
        )
        self._acks = node.create_subscription(
            UInt8MultiArray, topics.acks_topic(topic), self._on_ack, TRANSFER_QOS
        )
        self._timer = node.create_timer(
            poll_period_s, self._pump, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._timer.cancel()  # started by send()

    def matched(self) -> bool:
        """A receiver is discovered both ways (chunks can go, acks can come back)."""
        return (
            self._publisher.get_subscription_count() >= 1 and self._acks.get_publisher_count() >= 1
        )

    def send(
        self, payload: bytes, *, deadline_s: float, on_result: ResultCallback | None = None
    ) -> int:
        """Start sending ``payload``; ``on_result(outcome)`` runs once it is delivered or failed
        (at the latest ``deadline_s`` from now). The transfer id."""
        transfer_id = self.sender.start(payload, time.monotonic(), deadline_s)
        self._callbacks[transfer_id] = on_result
        if self._timer.is_canceled():
            self._timer.reset()
        self._pump()
        return transfer_id

    def _on_ack(self, msg: UInt8MultiArray) -> None:
        self.sender.on_ack(from_ros(msg), time.monotonic())
        self._pump()

    def _pump(self) -> None:
        for frame in self.sender.poll(time.monotonic()):
            self._publisher.publish(to_ros(frame))
        for result in self.sender.pop_results():
            self.results.append(result)
            self.last_stats = {
                "chunks": result.chunks,
                "chunks_sent": result.chunks_sent,
                "elapsed_s": round(result.elapsed_s, 3),
                "reason": result.reason,
                "rto_s": round(self.sender.rto_s, 3),
                "cwnd": round(self.sender.cwnd, 1),
                "timeouts": self.sender.timeouts,
                "loss_events": self.sender.loss_events,
            }
            if result.outcome is transfer.Outcome.FAILED:
                self.node.get_logger().warning(
                    f"transfer {result.transfer_id:x} of {result.payload_bytes} B failed "
                    f"({result.reason}) after {result.elapsed_s:.1f} s"
                )
            callback = self._callbacks.pop(result.transfer_id, None)
            if callback is not None:
                callback(result.outcome)
        if not self.sender.active:
            self._timer.cancel()

    def destroy(self) -> None:
        self.node.destroy_timer(self._timer)
        self.node.destroy_subscription(self._acks)
        self.node.destroy_publisher(self._publisher)


class ReliableReceiver:
    """Reassembles payloads sent on ``topic`` by :class:`ReliableSender` s; acks them."""

    def __init__(
        self,
        node: Node,
        topic: str,
        on_payload: Callable[[bytes], None],
        *,
        receiver: transfer.Receiver | None = None,
        poll_period_s: float = DEFAULT_POLL_PERIOD_S * 2,
    ) -> None:
        self.node = node
        self.receiver = receiver or transfer.Receiver()
        self.on_payload = on_payload
        self.on_expired: Callable[[int, int, int], None] | None = None
        """Called with (transfer_id, chunks received, chunk count) for a dropped partial."""
        self._acks = node.create_publisher(UInt8MultiArray, topics.acks_topic(topic), TRANSFER_QOS)
        self._chunks = node.create_subscription(
            UInt8MultiArray, topics.chunks_topic(topic), self._on_chunk, TRANSFER_QOS
        )
        self._timer = node.create_timer(
            poll_period_s, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._timer.cancel()  # started by the first chunk
        self._last_chunk = -math.inf

    def _on_chunk(self, msg: UInt8MultiArray) -> None:
        now = time.monotonic()
        self._last_chunk = now
        if self._timer.is_canceled():
            self._timer.reset()
        for ack in self.receiver.on_chunk(from_ros(msg), now):
            self._acks.publish(to_ros(ack))
        self._deliver()

    def _tick(self) -> None:
        now = time.monotonic()
        for ack in self.receiver.poll(now):
            self._acks.publish(to_ros(ack))
        for expired in self.receiver.pop_expired():
            self.node.get_logger().warning(
                f"transfer {expired.transfer_id:x} expired with {expired.received}/"
                f"{expired.count} chunks"
            )
            if self.on_expired is not None:
                self.on_expired(expired.transfer_id, expired.received, expired.count)
        self._deliver()
        if now - self._last_chunk > self.receiver.idle_timeout_s:
            # Every partial transfer has just expired (idle that long): nothing left to poll.
            self._timer.cancel()

    def _deliver(self) -> None:
        for _, payload in self.receiver.pop_completed():
            self.on_payload(payload)

    def destroy(self) -> None:
        self.node.destroy_timer(self._timer)
        self.node.destroy_subscription(self._chunks)
        self.node.destroy_publisher(self._acks)
