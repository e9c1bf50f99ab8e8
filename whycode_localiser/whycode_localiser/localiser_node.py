"""ROS 2 node: overhead camera frames → each robot's pose in the arena frame.

Subscribes ``/overhead_camera/image_raw`` + ``/overhead_camera/camera_info`` (sensor QoS,
depth 1: only the latest frame is processed), or reads a camera device / video file through
OpenCV when ``video_source`` is set. With Fast DDS's defaults about half of 30 Hz 1080p frames
are lost before they reach any reader: start the camera publisher (and this node) with
:func:`whycode_localiser.frame_transport.frames_environment`. Publishes

- ``/robot_<i>/pose`` (geometry_msgs/PoseStamped, frame ``arena``, image stamp, yaw quaternion)
  for every configured robot whose marker is confirmed in the frame;
- ``/whycode/detections`` (std_msgs/String, JSON, one per frame even when nothing is seen, or
  ``{"stamp", "error"}`` for a frame that could not be processed);
- ``~/debug_image`` (sensor_msgs/Image bgr8, throttled, only while someone subscribes);
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz: fps, latency, lost tracks, ...);

- ``/tf`` (tf2_msgs/TFMessage, ``arena`` → ``robot_<i>/whycode_marker``) with ``publish_tf``;
  tf2_msgs is a normal ROS package but not among the PyPI wheels this project runs on, so
  ``publish_tf:=true`` without it refuses to start;

and offers ``~/recalibrate`` (std_srvs/Trigger) to re-fix the arena from the corner markers.
Names and QoS come from :mod:`fl_swarm_msgs_py.topics` and :mod:`fl_swarm_msgs_py.qos`.
Parameters (read once, validated; a bad value stops the node with exit code 2): see
:mod:`whycode_localiser.localiser_config`.
"""

from __future__ import annotations

import importlib
import json
import sys
import time
from collections import deque

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.parameters_ros import declare_parameters
from fl_swarm_msgs_py.planar import yaw_to_quaternion
from fl_swarm_msgs_py.qos import (
    CAMERA_FRAME_QOS,
    DIAGNOSTICS_QOS,
    LATEST_FRAME_QOS,
    SENSOR_QOS,
    TF_QOS,
)
from whycode_localiser.detector import image_to_gray
from whycode_localiser.geometry import CameraModel
from whycode_localiser.localiser import FrameResult, Localiser, robot_transforms
from whycode_localiser.localiser_config import LocaliserNodeConfig

_THROTTLE_S = 5.0


class LocaliserNode(Node):
    """WhyCode localiser; maths in :mod:`whycode_localiser.localiser`, ROS plumbing here."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("whycode_localiser", **kwargs)  # type: ignore[arg-type]
        self.config = declare_parameters(self, LocaliserNodeConfig)
        self.localiser = Localiser(
            self.config.detector_config(),
            self.config.tracker_config(),
            self.config.arena_config(),
        )
        if self.localiser.mirror_conflicts:
            self.get_logger().warning(
                "marker IDs "
                + ", ".join(f"{a} and {b}" for a, b in self.localiser.mirror_conflicts)
                + " are mirror images: a mirrored print of one reads as the other "
                "(mirror_pairs:=reject refuses such a configuration)"
            )
        self._tf_pub = None
        self._tf_message: type | None = None
        if self.config.publish_tf:
            try:
                # Imported by name: optional, and absent from the PyPI ROS wheels.
                self._tf_message = importlib.import_module("tf2_msgs.msg").TFMessage
            except ImportError as e:
                raise ValueError(
                    "publish_tf:=true needs tf2_msgs (apt: ros-jazzy-tf2-msgs), which cannot be "
                    f"imported here ({e}); leave publish_tf false or install it"
                ) from e
            self._tf_pub = self.create_publisher(self._tf_message, topics.TF, TF_QOS)
        self._camera: CameraModel | None = None
        self._camera_key: tuple[object, ...] | None = None
        self._pose_pubs = {
            robot: self.create_publisher(
                PoseStamped, topics.robot_topic(robot, topics.POSE), SENSOR_QOS
            )
            for robot in self.localiser.arena.robots.values()
        }
        self._summary_pub = self.create_publisher(String, topics.MARKER_DETECTIONS, SENSOR_QOS)
        self._debug_pub = self.create_publisher(Image, topics.LOCALISER_DEBUG_IMAGE, SENSOR_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.create_service(Trigger, topics.LOCALISER_RECALIBRATE, self._on_recalibrate)
        self._proc_ms: deque[float] = deque(maxlen=300)
        self._latency_ms: deque[float] = deque(maxlen=300)
        self._frame_times: deque[float] = deque(maxlen=300)
        self._frames = 0
        self._errors = 0
        self._last_debug = 0.0
        self._last_result: FrameResult | None = None
        self._calibration_announced = False
        self.create_timer(1.0, self._publish_diagnostics)
        self._capture: cv2.VideoCapture | None = None
        if self.config.video_source:
            self._open_video()
        else:
            # A best-effort reader matches any camera driver; a reliable one only a reliable
            # writer, but gets every fragment of the latest frame repaired.
            frames = CAMERA_FRAME_QOS if self.config.reliable_frames else LATEST_FRAME_QOS
            self.create_subscription(CameraInfo, topics.CAMERA_INFO, self._on_info, frames)
            self.create_subscription(Image, topics.CAMERA_IMAGE, self._on_image, frames)
        self.get_logger().info(
            f"WhyCode localiser: {self.localiser.detector.table.num_ids} IDs "
            f"({self.config.bits} bits, hamming {self.config.hamming}), "
            f"corners {self.config.corner_ids}, robots {dict(self.localiser.arena.robots)}"
        )

    # ------------------------------------------------------------------ inputs
    def _on_info(self, msg: CameraInfo) -> None:
        key = (tuple(msg.k), tuple(msg.d), msg.width, msg.height, msg.distortion_model)
        if key == self._camera_key:
            return
        model = msg.distortion_model or "plumb_bob"
        if model not in ("plumb_bob", "rational_polynomial"):
            self._camera = None
            self.get_logger().error(
                f"camera_info distortion model {model!r} is not supported "
                "(plumb_bob or rational_polynomial)",
                throttle_duration_sec=_THROTTLE_S,
            )
            return
        try:
            self._camera = CameraModel.create(
                np.array(msg.k), np.array(msg.d), msg.width, msg.height
            )
        except ValueError as e:
            self._camera = None
            self.get_logger().error(f"bad camera_info: {e}", throttle_duration_sec=_THROTTLE_S)
            return
        self._camera_key = key

    def _open_video(self) -> None:
        src = self.config.video_source  # its camera_matrix is checked with the parameters
        self._capture = cv2.VideoCapture(int(src) if src.isdigit() else src)
        if not self._capture.isOpened():
            raise ValueError(f"cannot open video_source {src!r}")
        self.create_timer(1.0 / self.config.video_fps, self._on_video_timer)

    def _on_video_timer(self) -> None:
        assert self._capture is not None
        t_in = time.perf_counter()
        ok, frame = self._capture.read()
        stamp = self.get_clock().now()
        if not ok or frame is None:
            self._fail(stamp.to_msg(), "video_source returned no frame (end of file?)")
            return
        gray = image_to_gray(frame, "bgr8" if frame.ndim == 3 else "mono8")
        if self._camera is None or (self._camera.width, self._camera.height) != gray.shape[::-1]:
            self._camera = CameraModel.create(
                np.array(self.config.camera_matrix),
                np.array(self.config.dist_coeffs or (0.0,)),
                gray.shape[1],
                gray.shape[0],
            )
        self._process(gray, stamp.to_msg(), t_in)

    def _on_image(self, msg: Image) -> None:
        t_in = time.perf_counter()
        try:
            gray = self._to_gray(msg)
        except ValueError as e:
            self._fail(msg.header.stamp, f"bad image: {e}")
            return
        if self._camera is None:
            self._fail(msg.header.stamp, f"no usable camera_info on {topics.CAMERA_INFO} yet")
            return
        if (self._camera.width, self._camera.height) != (msg.width, msg.height):
            self._fail(
                msg.header.stamp,
                f"image is {msg.width}x{msg.height} but camera_info says "
                f"{self._camera.width}x{self._camera.height}",
            )
            return
        self._process(gray, msg.header.stamp, t_in)

    @staticmethod
    def _to_gray(msg: Image) -> np.ndarray:
        if msg.height == 0 or msg.width == 0 or len(msg.data) == 0:
            raise ValueError("empty image")
        enc = msg.encoding.lower()
        channels = {"mono8": 1, "mono16": 2, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4}
        if enc not in channels:
            return image_to_gray(np.zeros((1, 1), np.uint8), enc)  # raises the clear error
        row = msg.width * channels[enc]
        if msg.step < row or len(msg.data) < msg.step * msg.height:
            raise ValueError(
                f"{enc} {msg.width}x{msg.height} needs step >= {row} and "
                f"{msg.step * msg.height} bytes, got step {msg.step}, {len(msg.data)} bytes"
            )
        buf = np.frombuffer(msg.data, np.uint8, count=msg.step * msg.height)
        rows = buf.reshape(msg.height, msg.step)[:, :row]
        if enc == "mono16":
            dt = np.dtype(">u2" if msg.is_bigendian else "<u2")
            return image_to_gray(rows.copy().view(dt).reshape(msg.height, msg.width), enc)
        if channels[enc] == 1:
            return image_to_gray(rows, enc)
        return image_to_gray(rows.reshape(msg.height, msg.width, channels[enc]), enc)

    # ------------------------------------------------------------------ processing
    def _fail(self, stamp: object, text: str) -> None:
        self._errors += 1
        self.get_logger().error(text, throttle_duration_sec=_THROTTLE_S)
        sec = getattr(stamp, "sec", 0) + 1e-9 * getattr(stamp, "nanosec", 0)
        self._summary_pub.publish(String(data=json.dumps({"stamp": sec, "error": text})))

    def _process(self, gray: np.ndarray, stamp: object, t_in: float) -> None:
        assert self._camera is not None
        sec = getattr(stamp, "sec", 0) + 1e-9 * getattr(stamp, "nanosec", 0)
        try:
            result = self.localiser.process(gray, self._camera, sec)
        except Exception as e:  # one bad frame must not take the node down
            self._fail(stamp, f"frame processing failed: {type(e).__name__}: {e}")
            return
        for robot, (x, y, z, yaw) in result.robot_poses.items():
            msg = PoseStamped()
            msg.header.stamp = stamp  # type: ignore[assignment]
            msg.header.frame_id = topics.ARENA_FRAME
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
            qx, qy, qz, qw = yaw_to_quaternion(yaw)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
            self._pose_pubs[robot].publish(msg)
        self._summary_pub.publish(String(data=result.to_json()))
        if self._tf_pub is not None and self._tf_message is not None and result.robot_poses:
            self._tf_pub.publish(self._tf_message(transforms=self._transforms(result, stamp)))
        now = time.perf_counter()
        self._proc_ms.append(1000 * (now - t_in))
        clock_now = self.get_clock().now().nanoseconds * 1e-9
        if sec > 0:
            self._latency_ms.append(1000 * (clock_now - sec))
        self._frame_times.append(now)
        self._frames += 1
        self._last_result = result
        if result.calibrated and not self._calibration_announced:
            self._calibration_announced = True
            self.get_logger().info(f"arena calibrated, residual {result.residual_px:.2f} px")
        if result.residual_warning:
            self.get_logger().warning(
                f"arena calibration residual {result.residual_px:.2f} px exceeds "
                f"{self.config.max_residual_px} px: check corner_ids / arena_size, or "
                f"call {self.get_fully_qualified_name()}/recalibrate if the camera moved",
                throttle_duration_sec=_THROTTLE_S,
            )
        self._maybe_debug_image(gray, result, stamp)

    @staticmethod
    def _transforms(result: FrameResult, stamp: object) -> list[TransformStamped]:
        out = []
        for tf in robot_transforms(result.robot_poses):
            msg = TransformStamped()
            msg.header.stamp = stamp  # type: ignore[assignment]
            msg.header.frame_id, msg.child_frame_id = tf.parent, tf.child
            t, q = msg.transform.translation, msg.transform.rotation
            t.x, t.y, t.z = tf.translation
            q.x, q.y, q.z, q.w = tf.rotation
            out.append(msg)
        return out

    def _maybe_debug_image(self, gray: np.ndarray, result: FrameResult, stamp: object) -> None:
        period = self.config.debug_image_period
        now = time.monotonic()
        if period <= 0 or now - self._last_debug < period:
            return
        if self._debug_pub.get_subscription_count() == 0:
            return
        self._last_debug = now
        img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
        for o in result.observations:
            c = (round(float(o.centre_px[0])), round(float(o.centre_px[1])))
            colour = (0, 200, 0) if o.marker_id else (0, 0, 255)
            cv2.drawMarker(img, c, colour, cv2.MARKER_CROSS, 20, 2)
            label = f"{o.marker_id}" if o.marker_id else "?"
            if o.arena_xyz is not None:
                label += f" ({o.arena_xyz[0]:.3f}, {o.arena_xyz[1]:.3f})"
            if o.yaw is not None:
                label += f" {np.degrees(o.yaw):.1f}deg"
            cv2.putText(
                img, label, (c[0] + 12, c[1] - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2
            )
        msg = Image()
        msg.header.stamp = stamp  # type: ignore[assignment]
        msg.header.frame_id = "overhead_camera"
        msg.height, msg.width = img.shape[:2]
        msg.encoding = "bgr8"
        msg.step = img.shape[1] * 3
        msg.data = img.tobytes()
        self._debug_pub.publish(msg)

    def _on_recalibrate(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        self.localiser.request_recalibration()
        self._calibration_announced = False
        response.success = True
        response.message = (
            f"recalibrating from corners {self.config.corner_ids} over "
            f"{self.config.calibration_frames} frames"
        )
        return response

    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = f"{self.get_name()}: WhyCode localiser"
        st.hardware_id = "overhead_camera"
        times = list(self._frame_times)
        fps = (
            (len(times) - 1) / (times[-1] - times[0])
            if len(times) > 1 and times[-1] > times[0]
            else 0.0
        )
        stale = not times or time.perf_counter() - times[-1] > 2.0
        res = self._last_result

        def pct(values: deque[float], q: float) -> str:
            return f"{np.percentile(list(values), q):.2f}" if values else "nan"

        values = {
            "fps": f"{fps:.2f}",
            "frames": str(self._frames),
            "errors": str(self._errors),
            "processing_ms_p50": pct(self._proc_ms, 50),
            "processing_ms_p95": pct(self._proc_ms, 95),
            "stamp_latency_ms_p95": pct(self._latency_ms, 95),
            "tracks": str(len(self.localiser.tracker.tracks)),
            "lost_tracks_total": str(self.localiser.tracker.total_lost),
            "calibrated": str(res.calibrated if res else False),
            "residual_px": "nan"
            if res is None or res.residual_px is None
            else f"{res.residual_px:.3f}",
            "robots_seen": str(sorted(res.robot_poses) if res else []),
        }
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        if stale:
            st.level, st.message = DiagnosticStatus.ERROR, "no frames for 2 s"
        elif res is not None and res.residual_warning:
            st.level, st.message = DiagnosticStatus.WARN, "arena calibration residual too high"
        elif res is None or not res.calibrated:
            st.level, st.message = DiagnosticStatus.WARN, "arena not calibrated (corners unseen)"
        else:
            st.level, st.message = DiagnosticStatus.OK, "tracking"
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    def destroy_node(self) -> None:
        if self._capture is not None:
            self._capture.release()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(LocaliserNode, name="whycode_localiser", args=args)


if __name__ == "__main__":
    sys.exit(main())
