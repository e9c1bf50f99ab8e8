# mypy: disable-error-code="no-untyped-call,attr-defined"
"""``recorder_node``: records a graph run's ROS traffic into one MCAP file as it happens.

It subscribes, raw (the bytes as their publishers serialised them, never decoded), to every
robot's ``scan``, ``pose``, ``goal``, ``cmd_vel`` and ``cmd_vel_stamped`` and to the
aggregator's round status, with the QoS their publishers offer, and hands each message to
:class:`fl_swarm_bringup.recording.TrafficRecorder`: stamped messages are logged at their
``header.stamp`` (simulated time), the others at the node's clock (``use_sim_time``).

``ready_file``: written once the node hears every robot's command writer and the round-status
writer, so a launcher can hold the sim back until then (``fl-swarm train --record`` does, and
the sim waits for a second subscriber on every robot's scan and pose): no message of the run is
missed for want of discovery. ``progress_file``: rewritten five times a second with the
latest time recorded per topic (``{"messages": n, "capped": bool, "latest_ns": {topic: ns}}``),
so a launcher can wait for the last step to be in the file before it stops the recorder. When
the size cap is hit the node says so once, in its log, and records nothing more; Ctrl-C or
SIGTERM closes the file.
"""

from __future__ import annotations

import copy
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import LaserScan
from std_msgs.msg import UInt8MultiArray

from fl_swarm_bringup.recording import TrafficRecorder, header_stamp_ns
from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.parameters import (
    NodeParameters,
    ParameterError,
    at_least,
    finite_positive,
    parameter,
)
from fl_swarm_msgs_py.parameters_ros import declare_parameters
from fl_swarm_msgs_py.qos import COMMAND_QOS, FEDERATED_READER_QOS, LATEST_STATE_QOS, sensor_qos
from fl_swarm_sim.layouts import load_layout
from fl_swarm_sim.node_config import known_layout

STAMPED = (LaserScan, PoseStamped, TwistStamped)
"""Types logged at their header's stamp."""


RECORDER_QUEUE_DEPTH = 1000
"""Samples each of the recorder's readers holds while its callback is busy: with the publishers'
own depth (5 for lockstep scans) a CI run's recording lacked 17 consecutive steps of one robot's
scans, as if the recorder had fallen behind the lockstep sim, which does not wait for it. The
depth only sizes this reader's cache; matching with the publishers is unchanged."""


def deep_queue(qos: QoSProfile) -> QoSProfile:
    """``qos`` with a keep-last queue of :data:`RECORDER_QUEUE_DEPTH` samples (keep-all
    profiles are deep already)."""
    if qos.history == HistoryPolicy.KEEP_ALL:
        return qos
    deep = copy.copy(qos)  # every other policy as the publisher offers it
    deep.depth = max(qos.depth, RECORDER_QUEUE_DEPTH)
    return deep


class RecorderConfigError(ParameterError):
    """A recorder parameter the node cannot start with."""


@dataclass(frozen=True)
class RecorderParams(NodeParameters):
    error = RecorderConfigError

    path: str = parameter(
        "", "The .mcap file to write ('': fl_swarm_<UTC time>.mcap here); its folder must exist."
    )
    num_robots: int = parameter(4, "Robots /robot_0 … /robot_<N-1> to record.", at_least(1))
    layout: str = parameter("train_4x4", "The run's layout (drawn as markers).", known_layout)
    max_megabytes: float = parameter(
        1024.0, "Size cap [MB] of the messages recorded; then nothing more.", finite_positive
    )
    lockstep: bool = parameter(True, "The sim runs in lockstep (reliable scan and pose).")
    metadata: str = parameter("{}", "JSON object of strings for the file's metadata.")
    ready_file: str = parameter(
        "", "Written once every robot's command writer and the round status are heard ('': none)."
    )
    progress_file: str = parameter(
        "", "Rewritten with the latest time recorded per topic, 5 times a second ('': none)."
    )

    def validate(self) -> None:
        super().validate()
        if self.path and not self.path.endswith(".mcap"):
            raise RecorderConfigError(f"parameter 'path' must end in .mcap, got {self.path!r}")
        try:
            if not isinstance(json.loads(self.metadata), dict):
                raise ValueError("not an object")
        except ValueError as error:
            raise RecorderConfigError(
                f"parameter 'metadata' must be a JSON object: {error}"
            ) from error


def _typename(msg_type: type) -> str:
    """``sensor_msgs/msg/LaserScan`` of rclpy's ``sensor_msgs.msg.LaserScan``."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("recorder_node", **kwargs)
        self.params = p = declare_parameters(self, RecorderParams)
        path = Path(p.path or time.strftime("fl_swarm_%Y%m%dT%H%M%SZ.mcap", time.gmtime()))
        self.recorder = TrafficRecorder(
            path,
            load_layout(p.layout),
            json.loads(p.metadata),
            max_bytes=round(p.max_megabytes * 1e6),
        )
        sensors = sensor_qos(p.lockstep)
        wanted: list[tuple[str, type, Any]] = []
        for robot in range(p.num_robots):
            wanted += [
                (topics.robot_topic(robot, topics.SCAN), LaserScan, sensors),
                (topics.robot_topic(robot, topics.POSE), PoseStamped, sensors),
                (topics.robot_topic(robot, topics.GOAL), PoseStamped, LATEST_STATE_QOS),
                (topics.robot_topic(robot, topics.CMD_VEL), Twist, COMMAND_QOS),
                (topics.robot_topic(robot, topics.CMD_VEL_STAMPED), TwistStamped, COMMAND_QOS),
            ]
        status = topics.ROUND_STATUS
        wanted.append((status, UInt8MultiArray, FEDERATED_READER_QOS[status]))
        self._recorded = {
            topic: self.create_subscription(
                msg_type, topic, self._on_message(topic, msg_type), deep_queue(qos), raw=True
            )
            for topic, msg_type, qos in wanted
        }
        # The writers that exist before step 1: each agent's command (stamped in lockstep),
        # the aggregator's status.
        command = TwistStamped if p.lockstep else Twist
        self._awaited = [
            self._recorded[t] for t, msg_type, _ in wanted if msg_type is command or t == status
        ]
        # A steady timer: with use_sim_time a ROS timer waits for /clock, i.e. for the sim.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready_timer = (
            self.create_timer(0.05, self._check_ready, clock=steady) if p.ready_file else None
        )
        self._progress_written = -1
        self._progress_timer = (
            self.create_timer(PROGRESS_PERIOD_S, self._write_progress, clock=steady)
            if p.progress_file
            else None
        )
        self._cap_reported = False
        self.get_logger().info(
            f"recording {len(wanted)} topics to {path} (cap {p.max_megabytes:g} MB)"
        )

    def _on_message(self, topic: str, msg_type: type) -> Any:
        typename = _typename(msg_type)
        stamped = msg_type in STAMPED

        def callback(data: bytes) -> None:
            ns = header_stamp_ns(data) if stamped else self.get_clock().now().nanoseconds
            if not self.recorder.write(topic, typename, data, ns) and not self._cap_reported:
                self._cap_reported = True
                self.get_logger().warning(
                    f"recording cap of {self.params.max_megabytes:g} MB reached at "
                    f"{ns / 1e9:.1f} s of simulated time after {self.recorder.messages} "
                    f"messages: nothing after that is recorded in {self.recorder.path} "
                    "(raise it: fl-swarm train --record-max-mb, or max_megabytes:=)"
                )

        return callback

    def _check_ready(self) -> None:
        if all(sub.get_publisher_count() >= 1 for sub in self._awaited):
            assert self._ready_timer is not None
            self.destroy_timer(self._ready_timer)
            _write_atomically(Path(self.params.ready_file), "ready\n")

    def _write_progress(self) -> None:
        if self.recorder.messages != self._progress_written:
            self._progress_written = self.recorder.messages
            progress = {
                "messages": self.recorder.messages,
                "capped": self.recorder.capped,
                "latest_ns": self.recorder.latest_ns,
            }
            _write_atomically(Path(self.params.progress_file), json.dumps(progress) + "\n")

    def destroy_node(self) -> None:
        path = self.recorder.close()
        self.get_logger().info(
            f"recorded {self.recorder.messages} messages to {path}"
            + (" (cut at the size cap)" if self.recorder.capped else "")
        )
        super().destroy_node()


PROGRESS_PERIOD_S = 0.2


def _write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` whole. Without durable.write_atomic's fsyncs on purpose: these are status
    files, rewritten five times a second on the thread that records the traffic."""
    partial = path.with_suffix(path.suffix + ".tmp")
    partial.write_text(text)
    partial.replace(path)  # a reader never sees half a file


def main(args: list[str] | None = None) -> int:
    return run_node(
        RecorderNode,
        name="recorder_node",
        startup_errors=(RecorderConfigError, OSError),
        args=args,
        # A signal ends the spin between callbacks, never inside a write to the file.
        events_executor=True,
    )


if __name__ == "__main__":
    sys.exit(main())
