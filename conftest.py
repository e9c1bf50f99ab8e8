"""Session-wide test isolation: a free ROS domain and localhost-only discovery for every run.

The claim happens at import time, before any test (or any child process a test starts) can touch
ROS, so no traffic of this suite ever leaves the machine or meets another run's nodes.
"""

from __future__ import annotations

import importlib
import os
import signal
from collections.abc import Iterator

import pytest

from fl_swarm_msgs_py.isolation import isolate_ros_environment

# With --import-mode=importlib, pytest names a test module after its path (fl_swarm_sim/test/...)
# and would register the outer ament folder as a namespace package shadowing the real one.
# Importing the six real packages first keeps the names bound to the source packages.
for _package in (
    "fl_swarm_msgs_py",
    "fl_swarm_agent",
    "fl_swarm_aggregator",
    "fl_swarm_sim",
    "whycode_localiser",
    "fl_swarm_bringup",
):
    importlib.import_module(_package)

_DOMAIN_CLAIM = isolate_ros_environment()
os.environ.setdefault("OMP_NUM_THREADS", "1")

# A shell starts a background job (`make test &`, `nohup`) with SIGINT ignored, and an ignored
# signal stays ignored in every child: the launcher and nodes the tests stop with Ctrl-C would
# then never hear it. Give the suite, and so its children, the terminal's default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_report_header(config: pytest.Config) -> str:
    return (
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
    )


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    return int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture
def rclpy_context() -> Iterator[object]:
    """A fresh rclpy context on the session's isolated domain, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def make_node(rclpy_context: object) -> Iterator[object]:
    """Factory for test nodes in the test's context; all are destroyed afterwards."""
    import rclpy

    nodes: list[rclpy.node.Node] = []

    def factory(name: str, **kwargs: object) -> rclpy.node.Node:
        node = rclpy.create_node(name, context=rclpy_context, **kwargs)
        nodes.append(node)
        return node

    yield factory
    for node in nodes:
        node.destroy_node()
