"""The chunked transfer's ROS helpers on the test's isolated domain (localhost only)."""

from __future__ import annotations

import pytest
from rclpy.executors import SingleThreadedExecutor

from fl_swarm_msgs_py import transfer
from fl_swarm_msgs_py.transfer_ros import ReliableReceiver, ReliableSender

from graph_wait import wait_until

pytestmark = pytest.mark.ros

TOPIC = "/fl_swarm/test_transfer_ros"


def test_timers_run_only_while_a_transfer_is_under_way(rclpy_context, make_node):
    # Prepare: a sender and a receiver on one topic, in two nodes of one executor.
    executor = SingleThreadedExecutor(context=rclpy_context)
    sender_node, receiver_node = make_node("sender"), make_node("receiver")
    for node in (sender_node, receiver_node):
        executor.add_node(node)
    payloads: list[bytes] = []
    outcomes: list[transfer.Outcome] = []
    receiver = ReliableReceiver(
        receiver_node,
        TOPIC,
        payloads.append,
        receiver=transfer.Receiver(idle_timeout_s=0.3),
    )
    sender = ReliableSender(sender_node, TOPIC)

    def spin_until(condition, what):
        wait_until(condition, 15.0, what, lambda t: executor.spin_once(timeout_sec=t))

    spin_until(sender.matched, "sender and receiver matched")
    idle_before = (sender._timer.is_canceled(), receiver._timer.is_canceled())
    payload = bytes(range(256)) * 40  # 9 chunks

    # Execute
    sender.send(payload, deadline_s=10.0, on_result=outcomes.append)
    polling_while_sending = not sender._timer.is_canceled()
    spin_until(lambda: outcomes, "the transfer's outcome")
    sender_idle_after = sender._timer.is_canceled()
    spin_until(receiver._timer.is_canceled, "the receiver going idle after idle_timeout_s")

    # Assert
    assert idle_before == (True, True)
    assert polling_while_sending and sender_idle_after
    assert outcomes == [transfer.Outcome.DELIVERED]
    assert payloads == [payload]
    executor.shutdown()
