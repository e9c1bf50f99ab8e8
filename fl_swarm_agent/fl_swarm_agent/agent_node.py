"""agent_node: one robot's learner, the same executable in simulation and on a Turtlebot2.

Under the robot's namespace (``/robot_<i>``), names from :mod:`fl_swarm_msgs_py.topics`:

=======================  ==========================  ===================  ====================
name                     type                        QoS                  direction
=======================  ==========================  ===================  ====================
``scan``                 sensor_msgs/LaserScan       ``sensor_qos``       in: one decision each
``pose``                 geometry_msgs/PoseStamped   ``sensor_qos``       in
``goal``                 geometry_msgs/PoseStamped   ``LATEST_STATE_QOS`` in
``cmd_vel``              geometry_msgs/Twist         ``COMMAND_QOS``      out (hardware, free-run)
``cmd_vel_stamped``      geometry_msgs/TwistStamped  ``COMMAND_QOS``      out (lockstep, instead)
``reset_episode``        std_srvs/Trigger            client               new start and goal
=======================  ==========================  ===================  ====================

plus the swarm-wide federated topics (``/fl_swarm/...``, std_msgs/UInt8MultiArray, QoS from
``FEDERATED_TOPIC_QOS``): it publishes model or experience uploads and receives the global model,
shared experience and round status. Every received payload is decoded by the wire format with
the robot's own tensor names and shapes as the expected spec; a bad one is counted, logged
(throttled) and dropped, and learning goes on.

The node only wires ROS to :class:`fl_swarm_agent.robot.RobotController`. It acts once per scan
(event-driven: the lidar's 10 Hz on hardware, the sim's lockstep in simulation). In lockstep
(``lockstep:=true``) a scan is used with the pose of the same stamp and a goal not older than the
episode, and the answer is a ``cmd_vel_stamped`` carrying the scan's stamp, or a
``reset_episode`` call (see ``fl_swarm_sim.sim_node``). Safety (``lockstep:=false``, hardware):
a watchdog sends a zero Twist when scan or pose is older than ``max_sensor_age_s``; a zero Twist
on shutdown; commands are clamped to the base's limits; ``safety_stop_distance`` forbids forward
motion near an obstacle.

Sensor faults: a scan without a single usable beam (all NaN, or all below ``range_min``) or
with a non-finite geometry, a pose or goal with a NaN/inf field, and (``lockstep:=false``) a
pose farther than ``max_pose_jump_m`` from the previous one are faults, and so (hardware) is
a scan that arrives when the last valid pose is older than ``max_sensor_age_s``. A decision due
while a fault holds is not taken: the robot gets a zero command, a throttled warning is logged, the
fault is counted (``sensor_faults``, ``skipped_decisions``) and the controller is interrupted,
so no transition is ever built from, or across, a faulty sample. Faulty samples do not refresh
the watchdog's sensor age. An all-+inf scan is valid (REP 117: nothing in range). A command
that is not finite is never sent (zero instead, counted as ``command_non_finite``).

Authentication (``swarm_key_file``): every federated payload is encoded with the swarm key's
HMAC-SHA256 tag and decoded with the key, so untagged or wrongly tagged payloads are rejected
(``auth_failed``); the ledger charges the tag's bytes too.

Transport (``transport``, see :mod:`fl_swarm_msgs_py.transport`): with ``chunked`` each upload
goes as acknowledged chunks (``/fl_swarm/model_upload/chunks``, acks on ``.../acks``) and ends
delivered or failed within ``transfer_deadline_s``; a failure is logged and counted
(``transfers``) and changes nothing else: as for an upload DDS lost, the robot waits until the
round status says the round closed without it, or gives up after twice the round timeout.
Downloads come on this robot's own chunk topics (``/robot_<id>/fl_swarm/global_model/chunks``,
``.../experience_download/chunks``); round status stays on DDS.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import Counter
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.timer import Timer
from sensor_msgs.msg import LaserScan
from std_msgs.msg import UInt8MultiArray
from std_srvs.srv import Trigger

from fl_swarm_agent.agent_params import AgentNodeConfig, ParameterError
from fl_swarm_agent.observation import ScanGeometry, clean_ranges, min_valid_range
from fl_swarm_agent.policy_package import (
    driving_config,
    is_policy_package,
    load_policy,
    policy_differences,
)
from fl_swarm_agent.robot import Decision, Phase, RobotController
from fl_swarm_agent.run_artifacts import RobotRunFiles
from fl_swarm_msgs_py import redelivery, topics, transfer, wire
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.parameters_ros import declare_parameters
from fl_swarm_msgs_py.planar import quaternion_to_yaw
from fl_swarm_msgs_py.qos import (
    COMMAND_QOS,
    FEDERATED_READER_QOS,
    FEDERATED_TOPIC_QOS,
    LATEST_STATE_QOS,
    sensor_qos,
)
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros
from fl_swarm_msgs_py.side_reader import SideReader
from fl_swarm_msgs_py.transfer_ros import ReliableReceiver, ReliableSender
from fl_swarm_msgs_py.transport import CHUNKED

_WARN_PERIOD_S = 5.0
_HELD_ANSWER_PERIOD_S = 0.01
"""How often a held lockstep answer checks whether it can go out (wall clock) [s]."""
_UPLOAD_TOPIC = {
    wire.ModelUpload: topics.MODEL_UPLOAD,
    wire.ExperienceUpload: topics.EXPERIENCE_UPLOAD,
}
_DOWNLOAD_TOPICS = (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD)


def _stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class AgentNode(Node):
    """Subscribes the robot's sensors, publishes its commands, talks federated learning."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("agent", **kwargs)
        self.params = declare_parameters(self, AgentNodeConfig)
        self.config = self.params.learning_config()
        self._package = (
            load_policy(self.params.policy)
            if self.params.policy and is_policy_package(self.params.policy)
            else None
        )
        if self._package is not None:
            # The policy's inputs and outputs are the package's, whatever the parameters say.
            for change in policy_differences(self.config, self._package):
                self.get_logger().info(f"policy {self.params.policy} sets {change}")
            self.config = driving_config(self.config, self._package)
        torch.set_num_threads(self.config.training.torch_threads)
        self._started = time.monotonic()
        mode = "eval" if self.params.mode == "eval" else "train"
        if mode == "train" and self.config.training.curriculum:
            # The reset_episode service (std_srvs/Trigger) carries no goal reach to the sim.
            raise ValueError(
                "training.curriculum trains in process only (fl-swarm train --in-process): "
                "the reset_episode service cannot carry the curriculum's goal reach to the sim"
            )
        swarm_key = self.params.swarm_key()
        self._auth_key = swarm_key.key if swarm_key is not None else None
        for warning in swarm_key.warnings if swarm_key is not None else ():
            self.get_logger().warning(warning)
        self.controller = RobotController(
            self.params.robot_id,
            self.config,
            mode=mode,
            clock=self._elapsed,
            auth_key=self._auth_key,
        )
        self.files = (
            RobotRunFiles(Path(self.params.run_dir), self.params.robot_id)
            if self.params.run_dir
            else None
        )
        self._load_initial_state()
        self._counts_lock = threading.Lock()
        self.rejected: Counter[str] = Counter()
        """Federated messages refused, per reason (wire reasons and the strategy's own)."""
        self.received: Counter[str] = Counter()
        """Federated messages received, per topic."""
        self.rejected_by_topic: Counter[str] = Counter()
        self.applied: Counter[str] = Counter()
        """Downloads merged into the learner, per topic."""
        self.repeats: Counter[str] = Counter()
        """Downloads that repeat one already merged (a republished or replayed one), per topic:
        recognised by digest, neither applied nor rejected."""
        self.uploads_resent = 0
        """Uploads sent again because no word came that the aggregator holds them."""
        self._pending_uploads: dict[str, redelivery.PendingUpload] = {}
        """dds uploads of the round this robot waits for, kept to send again."""
        self._merged = redelivery.RecentDigests()
        self.sensor_faults: Counter[str] = Counter()
        """Faulty sensor samples (and non-finite commands) per kind."""
        self.skipped_decisions = 0
        """Decisions not taken (zero command instead) because a sensor fault held."""
        self.answers_held = 0
        """Lockstep answers held until this side had matched the sim's command subscription."""
        self._held_answer: TwistStamped | None = None
        self._held_timer: Timer | None = None
        """Polls for the match while an answer is held; none otherwise."""
        self.transfers: Counter[str] = Counter()
        """Chunked uploads by outcome (``delivered``, ``failed``); empty with transport dds."""
        self._scan_fault: str | None = None
        self._pose_fault: str | None = None
        self._goal_fault: str | None = None
        self._previous_xy: tuple[float, float] | None = None
        self._expected_model = wire.tensor_spec(self.controller.agent.get_weights())

        self._scan: LaserScan | None = None
        self._pose: PoseStamped | None = None
        self._goal: PoseStamped | None = None
        self._last_scan_wall = self._last_pose_wall = -math.inf
        self._last_answered_ns = -1
        self._min_goal_ns = 0
        self._stopped_by_watchdog = False

        sensors = sensor_qos(self.params.lockstep)
        self.create_subscription(LaserScan, topics.SCAN, self._on_scan, sensors)
        self.create_subscription(PoseStamped, topics.POSE, self._on_pose, sensors)
        self.create_subscription(PoseStamped, topics.GOAL, self._on_goal, LATEST_STATE_QOS)
        self._cmd_pub = self.create_publisher(Twist, topics.CMD_VEL, COMMAND_QOS)
        self._stamped_pub = (
            self.create_publisher(TwistStamped, topics.CMD_VEL_STAMPED, COMMAND_QOS)
            if self.params.lockstep
            else None
        )
        self._reset_client = self.create_client(Trigger, topics.RESET_EPISODE)
        self._upload_pubs: dict[str, Any] = {}
        self._held_uploads: list[tuple[str, bytes]] = []
        """dds uploads waiting for the aggregator's subscription (``_flush_held_uploads``)."""
        self._held_uploads_warned = False
        self._upload_senders: dict[str, ReliableSender] = {}
        self._download_receivers: list[ReliableReceiver] = []
        dds_downloads: tuple[str, ...] = (*_DOWNLOAD_TOPICS, topics.ROUND_STATUS)
        if self.params.transport == CHUNKED:
            self._upload_senders = {
                name: ReliableSender(self, name) for name in sorted(set(_UPLOAD_TOPIC.values()))
            }
            self._download_receivers = [
                ReliableReceiver(
                    self,
                    topics.robot_download_topic(self.params.robot_id, name),
                    partial(self._on_download, name),
                    receiver=transfer.Receiver(max_bytes=self.params.max_payload_bytes),
                )
                for name in _DOWNLOAD_TOPICS
            ]
            dds_downloads = (topics.ROUND_STATUS,)
        else:
            self._upload_pubs = {
                name: self.create_publisher(UInt8MultiArray, name, FEDERATED_TOPIC_QOS[name])
                for name in set(_UPLOAD_TOPIC.values())
            }
        # The federated readers on a thread of their own: a flood on them must not hold up
        # the scans and timers (side_reader). Counters are shared with it, under a lock.
        self._federated = SideReader(self)
        for name in dds_downloads:
            self._federated.subscribe(
                UInt8MultiArray,
                name,
                lambda msg, topic=name: self._on_side_download(topic, from_ros(msg)),
                FEDERATED_READER_QOS[name],
            )
        self._federated.start()
        self.create_timer(self.params.watchdog_period_s, self._watchdog)
        # Wall clock: in lockstep, simulated time stands still while the robot waits for a round.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self._upload_pubs:
            self.create_timer(
                self.config.federated.resend_period_s / 4, self._resend_due, clock=self._steady
            )
        self.get_logger().info(
            f"robot {self.params.robot_id}: {self.params.mode} with "
            f"{self.config.federated.strategy}, "
            f"{self.config.training.episodes} episodes of up to "
            f"{self.config.training.steps_per_episode} steps"
            + (f", run dir {self.params.run_dir}" if self.params.run_dir else "")
            + (", federated messages authenticated" if self._auth_key else "")
            + (", chunked transport" if self._upload_senders else "")
        )

    # ------------------------------------------------------------------ set-up
    def _load_initial_state(self) -> None:
        if self.params.resume and self.files is not None:
            latest = self.files.latest_checkpoint()
            if latest is not None:
                self.files.load_controller(self.controller, latest)
                self.get_logger().info(
                    f"resumed from {latest} after episode {self.controller.episodes_done}"
                )
                return
            self.get_logger().info(f"nothing to resume in {self.params.run_dir}: starting fresh")
        if self._package is not None:
            self.controller.agent.set_weights(self._package.weights, targets_too=True)
            self.get_logger().info(f"loaded policy package {self.params.policy}")
        elif self.params.policy:
            self.controller.agent.load(self.params.policy, restore_global_rng=False)
            self.get_logger().info(f"loaded policy {self.params.policy}")

    def _elapsed(self) -> float:
        return time.monotonic() - self._started

    # ------------------------------------------------------------------ sensors
    def _on_scan(self, msg: LaserScan) -> None:
        self._scan = msg
        self._scan_fault = self._count_fault(_scan_fault(msg))
        if self._scan_fault is None:
            self._last_scan_wall = time.monotonic()
        self._try_decide()

    def _on_pose(self, msg: PoseStamped) -> None:
        self._pose = msg
        fault = _pose_fault(msg)
        if fault is None:
            xy = (msg.pose.position.x, msg.pose.position.y)
            jump = self.params.max_pose_jump_m
            previous, self._previous_xy = self._previous_xy, xy
            if (
                not self.params.lockstep
                and jump > 0.0
                and previous is not None
                and math.dist(previous, xy) > jump
            ):
                fault = "pose_jump"
        self._pose_fault = self._count_fault(fault)
        if self._pose_fault is None:
            self._last_pose_wall = time.monotonic()
        self._try_decide()

    def _on_goal(self, msg: PoseStamped) -> None:
        self._goal = msg
        position = msg.pose.position
        finite = math.isfinite(position.x) and math.isfinite(position.y)
        self._goal_fault = self._count_fault(None if finite else "goal_non_finite")
        self._try_decide()

    def _count_fault(self, fault: str | None) -> str | None:
        if fault is not None:
            self.sensor_faults[fault] += 1
        return fault

    def _try_decide(self) -> None:
        scan, pose, goal = self._scan, self._pose, self._goal
        if scan is None or pose is None or goal is None:
            return
        scan_ns = _stamp_ns(scan.header.stamp)
        if scan_ns <= self._last_answered_ns:
            return
        if self.params.lockstep:
            # The pose of the same step, and the goal of the current episode.
            if _stamp_ns(pose.header.stamp) != scan_ns:
                return
            goal_ns = _stamp_ns(goal.header.stamp)
            if goal_ns > scan_ns or goal_ns < self._min_goal_ns:
                return
        self._last_answered_ns = scan_ns
        fault = self._scan_fault or self._pose_fault or self._goal_fault
        pose_age = time.monotonic() - self._last_pose_wall
        if fault is None and not self.params.lockstep and pose_age > self.params.max_sensor_age_s:
            # A scan arriving while the pose stream is dead must not drive the robot on a
            # stale pose (the watchdog's zero would be overwritten at the lidar's rate).
            fault = self._count_fault("pose_stale")
        if fault is not None:
            self._skip_decision(fault, scan.header.stamp)
            return
        self._decide(scan, pose, goal, scan_ns)

    def _skip_decision(self, fault: str, stamp: Time) -> None:
        """Stop the robot instead of deciding on a faulty sample; the learner sees nothing."""
        self.skipped_decisions += 1
        self.controller.interrupt()
        self.get_logger().warning(
            f"sensor fault ({fault}): stopping the robot until the sensors are plausible again "
            f"(faults so far: {dict(self.sensor_faults)})",
            throttle_duration_sec=_WARN_PERIOD_S,
        )
        self._send((0.0, 0.0), stamp)

    def _decide(self, scan: LaserScan, pose: PoseStamped, goal: PoseStamped, scan_ns: int) -> None:
        ranges = np.frombuffer(scan.ranges, dtype=np.float32)  # array('f'): no copy
        geometry = ScanGeometry(
            scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max
        )
        q = pose.pose.orientation
        robot_pose = (
            pose.pose.position.x,
            pose.pose.position.y,
            quaternion_to_yaw(q.x, q.y, q.z, q.w),
        )
        robot_goal = (goal.pose.position.x, goal.pose.position.y)
        phase_before = self.controller.phase
        decision = self.controller.on_observation(
            ranges, geometry, robot_pose, robot_goal, scan_ns * 1e-9
        )
        self._publish_outgoing(decision)
        self._record(decision)
        self._checkpoint_if_sync_ended(phase_before)
        if decision.reset_requested:
            self._request_reset(scan)
            return
        command = self._safe_command(decision.command, ranges, geometry)
        self._send(command, scan.header.stamp)

    # ------------------------------------------------------------------ commands
    def _safe_command(
        self, command: tuple[float, float], ranges: np.ndarray, geometry: ScanGeometry
    ) -> tuple[float, float]:
        if not (math.isfinite(command[0]) and math.isfinite(command[1])):
            self.sensor_faults["command_non_finite"] += 1
            self.get_logger().error(
                f"the policy produced a non-finite command {command}: sending zero instead",
                throttle_duration_sec=_WARN_PERIOD_S,
            )
            return 0.0, 0.0
        v_max, w_max = self.params.max_linear_speed, self.params.max_angular_speed
        v = float(np.clip(command[0], -v_max, v_max))
        w = float(np.clip(command[1], -w_max, w_max))
        stop = self.params.safety_stop_distance
        if stop > 0.0 and v > 0.0 and min_valid_range(ranges, geometry) < stop:
            v = 0.0
        return v, w

    def _send(self, command: tuple[float, float], stamp: Time) -> None:
        twist = Twist()
        twist.linear.x, twist.angular.z = command
        self._stopped_by_watchdog = False
        if self._stamped_pub is None:
            self._cmd_pub.publish(twist)
            return
        # Lockstep: the stamped answer is the command; plain cmd_vel would only be ignored.
        stamped = TwistStamped()
        stamped.header.stamp = stamp
        stamped.twist = twist
        if self._stamped_pub.get_subscription_count() == 0:
            # The sim starts stepping once it has matched this publisher, which may be before
            # this side has matched its subscription; a reliable volatile writer drops what it
            # publishes before that, so step 1 would be missed. Hold the answer until then.
            self._held_answer = stamped
            self.answers_held += 1
            if self._held_timer is None:
                self._held_timer = self.create_timer(
                    _HELD_ANSWER_PERIOD_S, self._send_held_answer, clock=self._steady
                )
            return
        self._held_answer = None
        self._stamped_pub.publish(stamped)

    def _send_held_answer(self) -> None:
        assert self._stamped_pub is not None  # only lockstep holds answers
        if self._stamped_pub.get_subscription_count() == 0:
            return
        if self._held_answer is not None:  # not superseded by an answer sent since
            self._stamped_pub.publish(self._held_answer)
            self._held_answer = None
        self.destroy_timer(self._held_timer)
        self._held_timer = None

    def _request_reset(self, scan: LaserScan) -> None:
        # The new episode's goal is stamped after this scan.
        self._min_goal_ns = _stamp_ns(scan.header.stamp) + 1
        if not self._reset_client.service_is_ready():
            self.get_logger().warning(
                "reset_episode is not available: answering with a zero command instead",
                throttle_duration_sec=_WARN_PERIOD_S,
            )
            self._send((0.0, 0.0), scan.header.stamp)
            return
        future = self._reset_client.call_async(Trigger.Request())
        future.add_done_callback(self._on_reset_done)

    def _on_reset_done(self, future: Any) -> None:
        response = future.result()
        if response is None or not response.success:
            self.get_logger().error(f"reset_episode failed: {getattr(response, 'message', '')}")

    def _watchdog(self) -> None:
        if self._held_uploads:
            self._flush_held_uploads()
        if self.params.lockstep:
            return  # the sim waits for every answer and zero-commands a silent robot itself
        now = time.monotonic()
        age = max(now - self._last_scan_wall, now - self._last_pose_wall)
        if age > self.params.max_sensor_age_s and not self._stopped_by_watchdog:
            if self._scan is not None or self._pose is not None:
                self.get_logger().warning(
                    f"scan or pose is {age:.2f} s old (> {self.params.max_sensor_age_s} s): "
                    "stopping the robot",
                    throttle_duration_sec=_WARN_PERIOD_S,
                )
            self._cmd_pub.publish(Twist())
            self._stopped_by_watchdog = True

    # ------------------------------------------------------------------ federated
    def _publish_outgoing(self, decision: Decision) -> None:
        for message in decision.outgoing:
            payload = wire.encode(
                message, self.controller.strategy.encoding, auth_key=self._auth_key
            )
            topic = _UPLOAD_TOPIC[type(message)]
            if self._upload_senders:
                self._upload_senders[topic].send(
                    payload,
                    deadline_s=self.params.transfer_deadline_s,
                    on_result=partial(self._on_upload_result, topic, message.round),
                )
            else:
                self._held_uploads.append((topic, payload))
                self._pending_uploads[topic] = redelivery.PendingUpload(
                    topic, payload, message.round, self.params.robot_id, time.monotonic()
                )
            if self.files is not None:
                self.files.log_transfers(self.controller, self._elapsed())
        self._flush_held_uploads()

    def _flush_held_uploads(self) -> None:
        """Publish held uploads whose topic has a subscriber: the upload topics keep no history,
        so one published before the aggregator matched (a node just restarted, a slow
        discovery) would be lost while the robot waits for its round."""
        still_held = []
        for topic, payload in self._held_uploads:
            publisher = self._upload_pubs[topic]
            if publisher.get_subscription_count() > 0:
                publisher.publish(to_ros(payload))
            else:
                still_held.append((topic, payload))
        if still_held and not self._held_uploads_warned:
            self.get_logger().warning(
                f"holding {len(still_held)} upload(s): no aggregator subscribed to "
                f"{sorted({t for t, _ in still_held})} yet"
            )
        self._held_uploads_warned = bool(still_held)
        self._held_uploads = still_held

    def _resend_due(self) -> None:
        """Send again the uploads of the round this robot waits for that nobody has confirmed
        (``fl_swarm_msgs_py.redelivery``): junk or a loss may have pushed the upload, or its
        download, out of a reader's queue."""
        if self.controller.phase is not Phase.AWAITING_SYNC:
            self._pending_uploads.clear()
            return
        now, period = time.monotonic(), self.config.federated.resend_period_s
        for pending in self._pending_uploads.values():
            publisher = self._upload_pubs[pending.topic]
            if not pending.due(now, period) or publisher.get_subscription_count() == 0:
                continue
            publisher.publish(to_ros(pending.payload))
            pending.sent_again(now)
            self.uploads_resent += 1
            self.get_logger().info(
                f"no word of round {pending.round} within {period:g} s: upload sent again "
                f"({pending.repeats} time(s))",
                throttle_duration_sec=_WARN_PERIOD_S,
            )

    def _on_upload_result(self, topic: str, round_: int, outcome: transfer.Outcome) -> None:
        self.transfers[outcome.value] += 1
        if outcome is transfer.Outcome.DELIVERED:
            self.get_logger().info(f"upload of round {round_} delivered on {topic}")
            return
        # The robot's sync is untouched: the round's close (or its patience) ends the wait.
        self.get_logger().warning(
            f"upload of round {round_} on {topic} failed within "
            f"{self.params.transfer_deadline_s:g} s; waiting for the round to close without it "
            f"(chunked uploads so far: {dict(self.transfers)})"
        )

    def _on_side_download(self, topic: str, payload: bytes) -> None:
        """On the federated reader's thread: refuse what does not decode, hand the rest over."""
        taken = self._take_download(topic, payload)
        if taken is not None:
            self._federated.call_soon(partial(self._apply_download, topic, *taken))

    def _on_download(self, topic: str, payload: bytes) -> None:
        """A download reassembled from chunks, on the node's executor."""
        taken = self._take_download(topic, payload)
        if taken is not None:
            self._apply_download(topic, *taken)

    def _take_download(self, topic: str, payload: bytes) -> tuple[wire.Message, bytes] | None:
        """The decoded message and its digest, or None if it was a repeat or refused."""
        with self._counts_lock:
            self.received[topic] += 1
        payload_digest = redelivery.digest(payload) if topic != topics.ROUND_STATUS else b""
        if self._is_repeat(topic, payload_digest):
            return None
        try:
            message = wire.decode(
                payload,
                expected_tensors=self._expected_model if topic == topics.GLOBAL_MODEL else None,
                expected_kind=wire.KIND_BY_TOPIC[topic],
                auth_key=self._auth_key,
                max_bytes=self.params.max_payload_bytes,
            )
        except wire.WireFormatError as error:
            self._reject(topic, error.reason.value, str(error))
            return None
        return message, payload_digest

    def _is_repeat(self, topic: str, payload_digest: bytes) -> bool:
        if not payload_digest or self._merged.get(payload_digest) is None:
            return False
        with self._counts_lock:
            self.repeats[topic] += 1
        return True

    def _apply_download(self, topic: str, message: wire.Message, payload_digest: bytes) -> None:
        if self._is_repeat(topic, payload_digest):  # a second copy was on its way
            return
        if isinstance(message, wire.RoundStatus):
            now = time.monotonic()
            for pending in self._pending_uploads.values():
                pending.on_status(message, now)
        strategy_rejected = dict(self.controller.strategy.rejected)
        phase_before = self.controller.phase
        applied = self.controller.on_download(message)
        for reason, count in self.controller.strategy.rejected.items():
            if count > strategy_rejected.get(reason, 0):
                self._reject(topic, reason, f"{type(message).__name__} of round {message.round}")
        if applied:
            self.applied[topic] += 1
            self._merged.remember(payload_digest, -1, message.round)
            self.get_logger().info(f"merged {type(message).__name__} of round {message.round}")
            if self.files is not None:
                self.files.log_transfers(self.controller, self._elapsed())
        self._checkpoint_if_sync_ended(phase_before)

    def _reject(self, topic: str, reason: str, detail: str) -> None:
        with self._counts_lock:
            self.rejected[reason] += 1
            self.rejected_by_topic[topic] += 1
        self.get_logger().warning(
            f"rejected a message on {topic} ({reason}): {detail} "
            f"(rejected so far: {dict(self.rejected)})",
            throttle_duration_sec=_WARN_PERIOD_S,
        )

    # ------------------------------------------------------------------ records
    def _record(self, decision: Decision) -> None:
        if decision.episode is None or self.files is None:
            return
        self.files.log_episode(decision.episode, decision.losses)
        self.files.log_transfers(self.controller, self._elapsed())
        if self.controller.phase in (Phase.AWAITING_RESET, Phase.FINISHED):
            self._checkpoint_if_due()

    def _checkpoint_if_sync_ended(self, phase_before: Phase) -> None:
        """A wait for a round ended (merged, closed without this robot, or given up): the
        episode's state is complete now, so it may be checkpointed (the last one must be)."""
        after = self.controller.phase
        if phase_before is Phase.AWAITING_SYNC and after in (Phase.AWAITING_RESET, Phase.FINISHED):
            self._checkpoint_if_due()

    def _checkpoint_if_due(self) -> None:
        if self.files is None or self.params.mode != "train":
            return
        done = self.controller.episodes_done
        every = self.params.checkpoint_every
        final = self.controller.phase is Phase.FINISHED
        if final or (every and done % every == 0):
            path = self.files.save_controller(self.controller)
            self.get_logger().info(f"checkpoint {path}")

    def destroy_node(self) -> None:
        if (federated := getattr(self, "_federated", None)) is not None:
            federated.close()
        if self.context.ok():
            self._cmd_pub.publish(Twist())  # leave the base stopped
        if self.files is not None:
            self.files.close()
        if self.rejected:
            self.get_logger().info(f"rejected federated messages: {dict(self.rejected)}")
        if self.transfers:
            self.get_logger().info(f"chunked uploads: {dict(self.transfers)}")
        if self.uploads_resent or self.repeats:
            self.get_logger().info(
                f"uploads sent again: {self.uploads_resent}; repeated downloads ignored: "
                f"{dict(self.repeats)}"
            )
        if self.sensor_faults:
            self.get_logger().info(
                f"sensor faults: {dict(self.sensor_faults)}, {self.skipped_decisions} decisions "
                f"skipped, {self.controller.interrupted_transitions} transitions not built"
            )
        super().destroy_node()


def _scan_fault(scan: LaserScan) -> str | None:
    """Why ``scan`` cannot be decided on, or None: no usable beam, or a non-finite geometry."""
    geometry = (scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max)
    if not all(math.isfinite(value) for value in geometry):
        return "scan_bad_geometry"
    ranges = np.frombuffer(scan.ranges, dtype=np.float32)
    cleaned = clean_ranges(ranges, ScanGeometry(*geometry))
    if not ranges.size or np.isnan(cleaned).all():
        return "scan_no_valid_beam"
    return None


def _pose_fault(pose: PoseStamped) -> str | None:
    """``pose_non_finite`` if a position or orientation field is NaN/inf (or the quaternion is
    zero), else None."""
    p, q = pose.pose.position, pose.pose.orientation
    values = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(value) for value in values) or q.x == q.y == q.z == q.w == 0.0:
        return "pose_non_finite"
    return None


def main(args: list[str] | None = None) -> int:
    # EventsExecutor: in a lockstep run (3 wake-ups a step: scan, pose, /clock) the
    # SingleThreadedExecutor took ~17 % of an agent's CPU (py-spy), this ~7 %. No gc.freeze()
    # as in the sim node: an agent made 2-4 GC passes (< 1 ms) in 1,500 steps.
    return run_node(
        AgentNode,
        name="agent",
        startup_errors=(ParameterError, ValueError),
        args=args,
        events_executor=True,
    )


if __name__ == "__main__":
    sys.exit(main())
