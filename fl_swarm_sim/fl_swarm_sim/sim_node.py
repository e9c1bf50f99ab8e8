"""The simulated arena as a ROS 2 node: the same topics a real Turtlebot3 swarm offers.

Per robot ``i`` (namespace ``/robot_<i>``, names from :mod:`fl_swarm_msgs_py.topics`):

========================  =========================  ==================  ======================
name                      type                       QoS                 direction
========================  =========================  ==================  ======================
``scan``                  sensor_msgs/LaserScan      ``sensor_qos``      published every step
``pose``                  geometry_msgs/PoseStamped  ``sensor_qos``      published every step
``goal``                  geometry_msgs/PoseStamped  ``LATEST_STATE``    published per episode
``cmd_vel``               geometry_msgs/Twist        ``COMMAND_QOS``     free-run command
``cmd_vel_stamped``       geometry_msgs/TwistStamped ``COMMAND_QOS``     lockstep answer
``reset_episode``         std_srvs/Trigger           service             new start and goal
``ground_truth_pose``     geometry_msgs/PoseStamped  ``SENSOR_QOS``      every step, with camera
========================  =========================  ==================  ======================

plus ``/clock`` (rosgraph_msgs/Clock, ``CLOCK_QOS``), so every other node runs with
``use_sim_time:=true``. With ``camera:=true`` (a one-room layout) the node also publishes the
overhead camera, :mod:`fl_swarm_sim.camera`: ``/overhead_camera/image_raw`` (sensor_msgs/Image
mono8, 1920 × 1080) and ``/overhead_camera/camera_info`` (the same stamp), both
``CAMERA_FRAME_QOS`` (reliable, keep-last 1: a best-effort 2 MB frame is mostly lost in DDS
fragments; a subscriber with best-effort QoS still matches), on every k-th step (k =
``control_rate_hz / camera_rate_hz``), stamped with that step's observation; and every robot's true
pose on ``ground_truth_pose`` (a debug topic: the localiser's error).
``publish_ground_truth_pose:=false`` stops the true ``pose``: poses then come only from the WhyCode
localiser, as on hardware. Poses and goals are in frame ``arena`` (the robot's own room, origin at
its inner lower-left corner); scans in ``robot_<i>/base_scan``, REP 117 ranges (``+inf`` no return,
``-inf`` closer than ``range_min``). The node itself keeps wall-clock (steady) timers.

Lockstep protocol (``mode:=lockstep``, the default for training)
------------------------------------------------------------------
1. Observation ``k`` (k = 1, 2, …) is stamped ``t_k = k / control_rate_hz`` of simulated time:
   ``/clock`` is set to ``t_k``, then every robot's ``scan`` and ``pose`` go out with
   ``header.stamp = t_k`` (integer nanoseconds ``k · round(1e9 / control_rate_hz)``, no drift).
2. The agent of robot ``i`` answers observation ``k`` exactly once, either
   - with a ``cmd_vel_stamped`` message whose ``header.stamp`` is **copied from the scan** it
     acted on (``twist`` = the command), or
   - by calling ``reset_episode`` instead, which answers with a zero command and gives the
     robot a new start and goal from observation ``k + 1`` on (its ``goal`` is republished,
     stamped ``t_{k+1}``). Do not also send a command for ``k``: whichever arrives first counts.
3. When every robot has answered ``k``, the world advances one control step and observation
   ``k + 1`` is published: the graph runs as fast as the slowest agent thinks, and the same
   seed and the same answers give the same run.
4. A robot that has not answered within ``step_timeout_s`` (wall clock) gets a zero command for
   step ``k``; it is reported (a throttled warning, and per-robot counters in
   :attr:`SimNode.counters`). Its answer for ``k`` arriving later is *late* and dropped: a
   command is only ever applied to the step whose stamp it carries. An answer stamped for a
   step not yet published is dropped too. A second answer for the same step is ignored.
5. Before observation 1 the node waits (up to ``start_timeout_s``) until every robot's
   ``scan`` and ``pose`` have ``start_subscribers`` subscribers (1: its agent; 2 with a recorder)
   and its ``cmd_vel_stamped`` a publisher, so no agent (or recorder) misses step 1 for want of
   discovery.

Plain ``cmd_vel`` carries no step, so in lockstep the node does not subscribe to it.

Free-run (``mode:=free_run``): the world steps at ``control_rate_hz`` of wall-clock time like
hardware, applying each robot's latest command from ``cmd_vel`` or ``cmd_vel_stamped``; a
command older than ``command_timeout_s`` is replaced by zero (a watchdog). Resets take effect
at the next step.

Episodes are the agent's business, as on the real robots: the node never ends one by itself
(unless ``max_episode_steps`` > 0). Contact physically blocks a robot (it stops just short of
the obstacle; its nearest lidar return is then ≤ 0.14 m, below ``range_min`` when backing in),
and a robot can drive away again. Parameters: see :mod:`fl_swarm_sim.node_config`.
"""

from __future__ import annotations

import array
import gc
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from std_srvs.srv import Trigger

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.parameters_ros import declare_parameters
from fl_swarm_msgs_py.planar import yaw_to_quaternion
from fl_swarm_msgs_py.qos import (
    CAMERA_FRAME_QOS,
    CLOCK_QOS,
    COMMAND_QOS,
    LATEST_STATE_QOS,
    SENSOR_QOS,
    sensor_qos,
)
from fl_swarm_sim.arena import Arena, Observation
from fl_swarm_sim.camera import CAMERA_FRAME, OverheadCamera
from fl_swarm_sim.lockstep import Answer, LockstepGate, RobotCounters
from fl_swarm_sim.node_config import ConfigError, SimNodeConfig

_NS_PER_S = 1_000_000_000
_WARN_PERIOD_S = 5.0
_START_POLL_S = 0.02


def _stamp(ns: int) -> Time:
    return Time(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S)


def _stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


class SimNode(Node):
    """Serves ``num_robots`` simulated robots; see the module docstring for the protocol."""

    def __init__(self, **kwargs: Any) -> None:
        # Every entity costs the Python executor time on each wake-up (several per step), so
        # the node carries only what the protocol needs: parameters are read once at start-up
        # and not served (no parameter services).
        kwargs.setdefault("start_parameter_services", False)
        super().__init__("sim_node", **kwargs)
        self.config = declare_parameters(self, SimNodeConfig)
        cfg = self.config
        self.arena = Arena(cfg.to_arena_config())
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._period_ns = cfg.control_period_ns
        self.step_index = 0
        """Index k of the latest published observation (0 before the first)."""
        self._gate = LockstepGate(cfg.num_robots)
        self._pending_resets: set[int] = set()
        self._latest_cmd = np.zeros((cfg.num_robots, 2))
        self._latest_cmd_time = np.full(cfg.num_robots, -math.inf)
        self._started = False
        self._started_at = time.monotonic()
        self._start_deadline = time.monotonic() + cfg.start_timeout_s

        self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, CLOCK_QOS)
        self._scan_pubs, self._pose_pubs, self._goal_pubs = [], [], []
        self._cmd_subs, self._stamped_subs, self._services = [], [], []
        self._scan_msgs: list[LaserScan] = []
        self._pose_msgs: list[PoseStamped] = []
        self._truth_pubs: list[Any] = []
        lidar = cfg.lidar_config()
        for i in range(cfg.num_robots):
            t = lambda name, i=i: topics.robot_topic(i, name)  # noqa: E731
            sensors = sensor_qos(lockstep=cfg.mode == "lockstep")
            self._scan_pubs.append(self.create_publisher(LaserScan, t(topics.SCAN), sensors))
            self._pose_pubs.append(self.create_publisher(PoseStamped, t(topics.POSE), sensors))
            self._goal_pubs.append(
                self.create_publisher(PoseStamped, t(topics.GOAL), LATEST_STATE_QOS)
            )
            if cfg.mode == "free_run":  # lockstep needs the step stamp: cmd_vel_stamped only
                self._cmd_subs.append(
                    self.create_subscription(
                        Twist, t(topics.CMD_VEL), self._on_twist(i), COMMAND_QOS
                    )
                )
            self._stamped_subs.append(
                self.create_subscription(
                    TwistStamped, t(topics.CMD_VEL_STAMPED), self._on_stamped(i), COMMAND_QOS
                )
            )
            self._services.append(
                self.create_service(Trigger, t(topics.RESET_EPISODE), self._on_reset(i))
            )
            scan = LaserScan()
            scan.header.frame_id = f"{topics.ROBOT_NAMESPACE_PREFIX}{i}/base_scan"
            scan.angle_min = lidar.angle_min
            scan.angle_max = lidar.angle_max
            scan.angle_increment = lidar.angle_increment
            scan.time_increment = 0.0
            scan.scan_time = 1.0 / cfg.control_rate_hz
            scan.range_min = lidar.range_min
            scan.range_max = lidar.range_max
            self._scan_msgs.append(scan)
            pose = PoseStamped()
            pose.header.frame_id = topics.ARENA_FRAME
            self._pose_msgs.append(pose)
            if cfg.camera:
                self._truth_pubs.append(
                    self.create_publisher(PoseStamped, t(topics.GROUND_TRUTH_POSE), SENSOR_QOS)
                )
        self._camera: OverheadCamera | None = None
        self.render_ms: list[float] = []
        """Wall milliseconds spent rendering each camera frame."""
        if cfg.camera:
            self._camera = OverheadCamera(self.arena.layout, cfg.camera_config())
            self._image_pub = self.create_publisher(Image, topics.CAMERA_IMAGE, CAMERA_FRAME_QOS)
            self._info_pub = self.create_publisher(CameraInfo, topics.CAMERA_INFO, CAMERA_FRAME_QOS)
            self._info_msg = self._camera_info(self._camera)

        self._observation: Observation = self.arena.reset()
        self._publish_goals(range(cfg.num_robots), self._period_ns)
        if cfg.mode == "lockstep":
            # Re-armed (reset) whenever an observation goes out; fires only on a stalled step.
            self._deadline = self.create_timer(
                cfg.step_timeout_s, self._on_deadline, clock=self._steady
            )
            self._start_timer = self.create_timer(
                _START_POLL_S, self._try_start, clock=self._steady
            )
        else:
            self._tick = self.create_timer(
                1.0 / cfg.control_rate_hz, self._on_tick, clock=self._steady
            )
            self._publish_observation(self._observation)
        self.get_logger().info(
            f"{cfg.num_robots} robots in layout {self.arena.layout.name!r} "
            f"({len(self.arena.layout.arenas)} arenas), {cfg.mode}, "
            f"{cfg.control_rate_hz:g} Hz control / {cfg.physics_rate_hz:g} Hz physics, "
            f"{cfg.num_beams} beams, seed {cfg.seed}"
            + (
                f", camera {cfg.camera_rate_hz:g} Hz from {self._camera.camera_height:.2f} m"
                if self._camera is not None
                else ""
            )
            + ("" if cfg.publish_ground_truth_pose else ", no ground-truth pose")
        )
        # A scan makes ~4,000 tuples (rayTestBatch's results), which set off a cyclic-GC pass
        # almost every step, walking the whole start-up heap: ~0.4 ms of CPU per step. Freeze
        # what start-up made and collect the young generation every 20,000 allocations, not 700.
        gc.freeze()
        gc.set_threshold(20_000, 10, 10)

    @property
    def counters(self) -> list[RobotCounters]:
        """Per-robot lockstep statistics (answered, missed, late, duplicate, future)."""
        return self._gate.counters

    # ------------------------------------------------------------------ callbacks
    def _on_twist(self, robot_id: int) -> Callable[[Twist], None]:
        def callback(msg: Twist) -> None:
            self._latest_cmd[robot_id] = (msg.linear.x, msg.angular.z)
            self._latest_cmd_time[robot_id] = time.monotonic()

        return callback

    def _on_stamped(self, robot_id: int) -> Callable[[TwistStamped], None]:
        def callback(msg: TwistStamped) -> None:
            linear, angular = msg.twist.linear.x, msg.twist.angular.z
            if self.config.mode != "lockstep":
                self._latest_cmd[robot_id] = (linear, angular)
                self._latest_cmd_time[robot_id] = time.monotonic()
                return
            answer = self._gate.offer(robot_id, _stamp_ns(msg.header.stamp), linear, angular)
            if answer is Answer.ACCEPTED:
                if self._gate.complete and self._started:
                    self._advance()
            elif answer is not Answer.DUPLICATE:
                self.get_logger().warning(
                    f"robot_{robot_id}: dropped a {answer.value} command stamped "
                    f"{_stamp_ns(msg.header.stamp) / _NS_PER_S:.3f} s while waiting for step "
                    f"{self.step_index} ({self._gate.stamp_ns / _NS_PER_S:.3f} s)",
                    throttle_duration_sec=_WARN_PERIOD_S,
                )

        return callback

    def _on_reset(
        self, robot_id: int
    ) -> Callable[[Trigger.Request, Trigger.Response], Trigger.Response]:
        def callback(request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            self._pending_resets.add(robot_id)
            episode = int(self._observation.episode_ids[robot_id]) + 1
            response.success = True
            response.message = (
                f"robot_{robot_id} starts episode {episode} at step {self.step_index + 1}"
            )
            if self.config.mode == "lockstep" and self._started:
                self._gate.offer_reset(robot_id)
                if self._gate.complete:
                    self._advance()
            return response

        return callback

    def _try_start(self) -> None:
        if self._started:
            # The events executor may still deliver start-timer events queued before the timer
            # was destroyed; a second start published step 2 while the agents answered step 1.
            return
        missing = [
            i
            for i in range(self.config.num_robots)
            if self._scan_pubs[i].get_subscription_count() < self.config.start_subscribers
            or self._pose_pubs[i].get_subscription_count() < self.config.start_subscribers
            or self._stamped_subs[i].get_publisher_count() < 1
        ]
        timed_out = time.monotonic() >= self._start_deadline
        if missing and not timed_out:
            return
        self.destroy_timer(self._start_timer)
        if missing:
            self.get_logger().warning(
                f"starting without agents for robots {missing} after "
                f"{self.config.start_timeout_s:g} s; they will be zero-commanded"
            )
        self._started = True
        self._started_at = time.monotonic()
        self.get_logger().info("all agents connected, stepping" if not missing else "stepping")
        self._apply_resets()
        self._publish_observation(self._observation)

    def _on_deadline(self) -> None:
        if self._started and not self._gate.complete:
            self._advance()

    def _on_tick(self) -> None:
        stale = time.monotonic() - self._latest_cmd_time > self.config.command_timeout_s
        commands = self._latest_cmd.copy()
        commands[stale] = 0.0
        self._observation = self.arena.step(commands)
        self._apply_resets()
        self._publish_observation(self._observation)

    # ------------------------------------------------------------------ stepping
    def _advance(self) -> None:
        commands, missed = self._gate.close()
        if missed.size:
            counts = ", ".join(
                f"robot_{i}={self._gate.counters[int(i)].missed}" for i in missed.tolist()
            )
            self.get_logger().warning(
                f"step {self.step_index}: no answer within {self.config.step_timeout_s:g} s "
                f"from {len(missed)} robot(s), ran them with zero commands "
                f"(missed so far: {counts})",
                throttle_duration_sec=_WARN_PERIOD_S,
            )
        self._observation = self.arena.step(commands)
        self._apply_resets()
        self._publish_observation(self._observation)

    def _apply_resets(self) -> None:
        if not self._pending_resets:
            return
        ids = sorted(self._pending_resets)
        self._pending_resets.clear()
        self._observation = self.arena.reset_robots(ids)
        self._publish_goals(ids, (self.step_index + 1) * self._period_ns)

    def _publish_goals(self, robot_ids: Any, stamp_ns: int) -> None:
        goals = self.arena.goals
        for i in robot_ids:
            msg = PoseStamped()
            msg.header.stamp = _stamp(stamp_ns)
            msg.header.frame_id = topics.ARENA_FRAME
            msg.pose.position.x = float(goals[i, 0])
            msg.pose.position.y = float(goals[i, 1])
            msg.pose.orientation.w = 1.0
            self._goal_pubs[i].publish(msg)

    def _publish_observation(self, obs: Observation) -> None:
        """Publish observation ``k + 1``: /clock, then every robot's scan and pose."""
        self.step_index += 1
        stamp_ns = self.step_index * self._period_ns
        stamp = _stamp(stamp_ns)
        if self.config.mode == "lockstep":
            self._gate.open(stamp_ns)
        self._clock_pub.publish(ClockMsg(clock=stamp))
        for i in range(self.config.num_robots):
            scan = self._scan_msgs[i]
            scan.header.stamp = stamp
            ranges = array.array("f")
            ranges.frombytes(obs.ranges[i].tobytes())
            scan.ranges = ranges
            self._scan_pubs[i].publish(scan)
            pose = self._pose_msgs[i]
            pose.header.stamp = stamp
            x, y, yaw = obs.poses[i]
            pose.pose.position.x = float(x)
            pose.pose.position.y = float(y)
            orientation = pose.pose.orientation
            orientation.x, orientation.y, orientation.z, orientation.w = yaw_to_quaternion(yaw)
            if self.config.publish_ground_truth_pose:
                self._pose_pubs[i].publish(pose)
            if self._truth_pubs:
                self._truth_pubs[i].publish(pose)
        if self._camera is not None and self.step_index % self.config.camera_frame_steps == 0:
            self._publish_frame(self._camera, obs, stamp)
        if self.config.mode == "lockstep":
            self._deadline.reset()

    @staticmethod
    def _camera_info(camera: OverheadCamera) -> CameraInfo:
        info = CameraInfo()
        info.header.frame_id = CAMERA_FRAME
        info.width, info.height = camera.model.width, camera.model.height
        info.distortion_model = "plumb_bob"
        info.d = [float(v) for v in camera.dist_coeffs]
        info.k = [float(v) for v in camera.camera_matrix.reshape(-1)]
        info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.p = [float(v) for v in np.hstack([camera.camera_matrix, np.zeros((3, 1))]).ravel()]
        return info

    def _publish_frame(self, camera: OverheadCamera, obs: Observation, stamp: Time) -> None:
        started = time.perf_counter()
        frame = camera.render(obs.poses)
        self.render_ms.append(1000.0 * (time.perf_counter() - started))
        image = Image()
        image.header.stamp = stamp
        image.header.frame_id = CAMERA_FRAME
        image.height, image.width = frame.shape
        image.encoding = "mono8"
        image.step = frame.shape[1]
        image.data = frame.tobytes()  # bytes: an ndarray here would be copied element-wise
        self._info_msg.header.stamp = stamp
        self._info_pub.publish(self._info_msg)
        self._image_pub.publish(image)

    def destroy_node(self) -> None:
        if self.config.mode == "lockstep":
            summary = ", ".join(
                f"robot_{i}: {c.answered} answered, {c.missed} missed, {c.late} late"
                for i, c in enumerate(self._gate.counters)
            )
            # After an external shutdown the node's rosout publisher is gone: log locally then.
            logger = (
                self.get_logger() if self.context.ok() else rclpy.logging.get_logger("sim_node")
            )
            elapsed = time.monotonic() - self._started_at
            rate = (self.step_index - 1) / elapsed if self._started and elapsed > 0 else 0.0
            logger.info(
                f"stopped after step {self.step_index}, {rate:.1f} steps/s since step 1 ({summary})"
            )
        if self.render_ms:
            logger = (
                self.get_logger() if self.context.ok() else rclpy.logging.get_logger("sim_node")
            )
            logger.info(
                f"camera: {len(self.render_ms)} frames, render "
                f"{np.percentile(self.render_ms, 50):.1f} ms p50 / "
                f"{np.percentile(self.render_ms, 95):.1f} ms p95"
            )
        self.arena.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(
        SimNode, name="sim_node", startup_errors=(ConfigError,), args=args, events_executor=True
    )


if __name__ == "__main__":
    sys.exit(main())
