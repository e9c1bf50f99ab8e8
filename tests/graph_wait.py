"""Wait for DDS discovery instead of sleeping: poll match counts until a deadline.

Discovery on this machine sometimes takes ~2.6 s, so a message published before its subscriber
has matched is lost; tests and benchmarks wait on these conditions instead. A test helper (on
pytest's ``pythonpath``), not part of a shipped package.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

DEFAULT_DISCOVERY_TIMEOUT_S = 15.0
_POLL_PERIOD_S = 0.02


def wait_until(
    condition: Callable[[], bool],
    timeout_s: float = DEFAULT_DISCOVERY_TIMEOUT_S,
    what: str = "condition",
    spin_once: Callable[[float], None] | None = None,
) -> None:
    """Poll ``condition`` until it holds; raise ``TimeoutError`` naming ``what`` otherwise.

    ``spin_once(timeout)`` is called between polls when callbacks must run meanwhile.
    """
    deadline = time.monotonic() + timeout_s
    while not condition():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        if spin_once is not None:
            spin_once(min(_POLL_PERIOD_S, remaining))
        else:
            time.sleep(min(_POLL_PERIOD_S, remaining))


def wait_for_subscribers(
    publisher: Publisher, count: int = 1, timeout_s: float = DEFAULT_DISCOVERY_TIMEOUT_S
) -> None:
    """Block until ``publisher`` has matched at least ``count`` subscriptions."""
    wait_until(
        lambda: publisher.get_subscription_count() >= count,
        timeout_s,
        f"{count} subscriber(s) on {publisher.topic_name}",
    )


def wait_for_publishers(
    subscription: Subscription, count: int = 1, timeout_s: float = DEFAULT_DISCOVERY_TIMEOUT_S
) -> None:
    """Block until ``subscription`` has matched at least ``count`` publishers."""
    wait_until(
        lambda: subscription.get_publisher_count() >= count,
        timeout_s,
        f"{count} publisher(s) on {subscription.topic_name}",
    )
