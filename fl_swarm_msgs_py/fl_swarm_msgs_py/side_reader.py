# mypy: disable-error-code="no-untyped-call"
"""Subscriptions served on a node and thread of their own, so a flood on them cannot hold up
the node they belong to.

An EventsExecutor runs callbacks in arrival order: a flood of junk on a federated topic, faster
than the node can refuse it, queued the robot's scans behind thousands of junk messages, and a
lockstep sim then waited past its 10 s step timeout for the robot's command
(``benchmarks/bench_flood.py``, docs/links-and-security.md). Here the federated readers are
spun by a wait-set executor on their own thread, which refuses junk at its own pace (their
KEEP_LAST queues drop what it cannot take, and ``redelivery`` sends genuine payloads again);
what passes the checks is handed to the host node's executor with :meth:`SideReader.call_soon`
and run by a timer there (the EventsExecutor has no guard conditions), so the host's state is
only ever touched by its own executor. Python switches threads every 5 ms, so the host's
callbacks wait about that long for the reader at most.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from queue import Empty, SimpleQueue
from typing import Any

import rclpy
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

SPIN_TIMEOUT_S = 0.1
"""How often the reader's thread looks whether it should stop."""
HAND_OVER_PERIOD_S = 0.01
"""How often the host's executor runs what the reader handed over: a download waits that long
at most."""


class SideReader:
    """A node ``<host>_federated`` in the host's namespace, spun on its own thread."""

    def __init__(self, host: Node, suffix: str = "federated") -> None:
        self.node = rclpy.create_node(
            f"{host.get_name()}_{suffix}",
            namespace=host.get_namespace(),
            context=host.context,
            start_parameter_services=False,
        )
        self._executor = SingleThreadedExecutor(context=host.context)
        self._executor.add_node(self.node)
        self._host = host
        self._handed: SimpleQueue[Callable[[], None]] = SimpleQueue()
        self._hand_over = host.create_timer(
            HAND_OVER_PERIOD_S, self._run_handed, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._spin, name=f"{host.get_name()}_{suffix}", daemon=True
        )
        self.errors: list[BaseException] = []
        """What a reader callback raised (it ends the reader's thread)."""

    def subscribe(
        self, msg_type: Any, topic: str, callback: Callable[[Any], None], qos: QoSProfile
    ) -> Any:
        """A subscription whose ``callback`` runs on the reader's thread."""
        return self.node.create_subscription(msg_type, topic, callback, qos)

    def start(self) -> None:
        self._thread.start()

    def call_soon(self, function: Callable[[], None]) -> None:
        """Run ``function`` on the host node's executor (thread-safe)."""
        self._handed.put(function)

    def _run_handed(self) -> None:
        while True:
            try:
                function = self._handed.get_nowait()
            except Empty:
                return
            function()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self._host.context.ok():
                self._executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        except BaseException as error:  # shutdown races end the thread; anything else is kept
            if self._host.context.ok() and not self._stop.is_set():
                self.errors.append(error)
                self._host.get_logger().error(f"federated reader stopped: {error!r}")

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5 * SPIN_TIMEOUT_S + 1.0)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._host.destroy_timer(self._hand_over)
