"""wire_monitor: counts and logs real messages, in-process and as its own process."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import UInt8MultiArray

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import to_ros
from fl_swarm_msgs_py.wire import (
    SCHEMA_VERSION,
    Encoding,
    GlobalModel,
    ModelUpload,
    RejectReason,
    RoundStatus,
    encode,
)
from fl_swarm_msgs_py.wire_monitor_node import MonitorConfig, WireMonitorNode

from graph_wait import wait_for_subscribers, wait_until

PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def upload() -> ModelUpload:
    return ModelUpload(
        robot_id=4,
        round=3,
        strategy="fedavg",
        tensors={"actor.out.bias": np.array([0.5, -0.5], np.float32)},
        num_samples=10,
        metrics={},
    )


def test_config_refuses_unknown_topics_and_bad_caps():
    with pytest.raises(ValueError, match="unknown: \\['/scan'\\]"):
        MonitorConfig(topics=("/scan",), max_bytes=10)
    with pytest.raises(ValueError, match="max_bytes"):
        MonitorConfig(topics=(topics.MODEL_UPLOAD,), max_bytes=0)


@pytest.mark.ros
def test_monitor_accepts_valid_and_counts_rejected_messages(make_node, rclpy_context):
    from rclpy.executors import SingleThreadedExecutor

    # Prepare
    monitor = WireMonitorNode(context=rclpy_context)
    sender = make_node("sender")
    uploads = sender.create_publisher(
        UInt8MultiArray, topics.MODEL_UPLOAD, FEDERATED_TOPIC_QOS[topics.MODEL_UPLOAD]
    )
    status = sender.create_publisher(
        UInt8MultiArray, topics.ROUND_STATUS, FEDERATED_TOPIC_QOS[topics.ROUND_STATUS]
    )
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(monitor)
    wrong_kind = GlobalModel(round=3, strategy="fedavg", tensors={}, contributors=(4,))
    try:
        wait_for_subscribers(uploads)
        wait_for_subscribers(status)

        # Execute
        uploads.publish(to_ros(encode(upload(), Encoding.INT8)))
        uploads.publish(to_ros(b"definitely not a payload"))
        status.publish(to_ros(encode(wrong_kind)))
        wait_until(
            lambda: monitor.accepted + monitor.rejected.total() >= 3,
            what="three messages at the monitor",
            spin_once=lambda timeout: executor.spin_once(timeout_sec=timeout),
        )

        # Assert
        assert monitor.accepted == 1
        assert monitor.rejected == {RejectReason.BAD_MAGIC: 1, RejectReason.UNEXPECTED_KIND: 1}
        assert monitor.summary() == ("accepted 1, rejected 2 (bad_magic=1, unexpected_kind=1)")
    finally:
        executor.shutdown()
        monitor.destroy_node()


class LineReader:
    """Collects a child process's output lines on a thread so reads can time out."""

    def __init__(self, stream) -> None:
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self._thread = threading.Thread(target=self._pump, args=(stream,), daemon=True)
        self._thread.start()

    def _pump(self, stream) -> None:
        for line in stream:
            self.lines.put(line)

    def wait_for(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=remaining)
            except queue.Empty:
                break
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r} in {timeout_s} s; got:\n{''.join(self.seen)}")

    def drain(self, timeout_s: float) -> list[str]:
        """Every line up to the end of the stream (the child has exited)."""
        self._thread.join(timeout_s)
        while not self.lines.empty():
            self.seen.append(self.lines.get())
        return self.seen


@pytest.mark.ros
@pytest.mark.slow
def test_monitor_process_logs_a_latched_status_and_stops_cleanly_on_sigint(make_node, tmp_path):
    # Prepare: a latched round status, published before the monitor exists.
    sender = make_node("status_sender")
    status = sender.create_publisher(
        UInt8MultiArray, topics.ROUND_STATUS, FEDERATED_TOPIC_QOS[topics.ROUND_STATUS]
    )
    message = RoundStatus(round=9, state="collecting", expected=(1, 2), received=(2,))
    status.publish(to_ros(encode(message)))
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
        ROS_LOG_DIR=str(tmp_path),
        RCUTILS_LOGGING_BUFFERED_STREAM="0",
        RCUTILS_COLORIZED_OUTPUT="0",
        PYTHONUNBUFFERED="1",
    )

    # Execute
    child = subprocess.Popen(
        [sys.executable, "-m", "fl_swarm_msgs_py.wire_monitor_node"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        output = LineReader(child.stdout)
        line = output.wait_for(f"round_status v{SCHEMA_VERSION}", timeout_s=20.0)
        child.send_signal(signal.SIGINT)
        summary = output.wait_for("stopped:", timeout_s=10.0)
        returncode = child.wait(timeout=10.0)
        everything = "".join(output.drain(timeout_s=5.0))
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()

    # Assert
    version = f"round_status v{SCHEMA_VERSION}"
    assert f"{topics.ROUND_STATUS}: {version} round=9 encoding=float32" in line
    assert "state=collecting expected=[1,2] received=[2]" in line
    assert "accepted 1, rejected 0 (none)" in summary
    assert returncode == 0
    assert "Traceback" not in everything
