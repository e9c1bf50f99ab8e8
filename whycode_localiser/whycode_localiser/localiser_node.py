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
"""

from __future__ import annotations

import importlib
import json
import sys
import time
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.planar import yaw_to_quaternion
from fl_swarm_msgs_py.qos import (
    CAMERA_FRAME_QOS,
    DIAGNOSTICS_QOS,
    LATEST_FRAME_QOS,
    SENSOR_QOS,
    TF_QOS,
)
from whycode_localiser.detector import DetectorConfig, image_to_gray
from whycode_localiser.geometry import CameraModel
from whycode_localiser.localiser import (
    DEFAULT_CORNER_IDS,
    DEFAULT_ROBOT_MARKER_IDS,
    MIRROR_PAIR_POLICIES,
    ArenaConfig,
    FrameResult,
    Localiser,
    robot_transforms,
)
from whycode_localiser.tracker import TrackerConfig

_THROTTLE_S = 5.0


@dataclass(frozen=True)
class NodeConfig:
    detector: DetectorConfig
    tracker: TrackerConfig
    arena: ArenaConfig
    debug_image_period: float
    video_source: str
    video_fps: float
    camera_matrix: tuple[float, ...]
    dist_coeffs: tuple[float, ...]


# name: (default, description)
_PARAMS: dict[str, tuple[object, str]] = {
    "marker_diameter": (0.12, "outer black disc diameter of the markers [m]"),
    "bits": (12, "code bits of the WhyCode markers"),
    "hamming": (3, "minimum Hamming distance of the ID table"),
    "correct_errors": (True, "correct up to (hamming-1)//2 misread bits"),
    "arena_size": ([4.0, 3.0], "arena extent along x and y [m]"),
    "corner_ids": (list(DEFAULT_CORNER_IDS), "marker IDs at corners (0,0) (W,0) (W,H) (0,H)"),
    "corner_height": (0.0, "height of the corner markers above the floor [m]"),
    "default_height": (0.0, "height of markers without an entry in heights_marker_ids [m]"),
    "heights_marker_ids": ([0], "marker IDs with their own height (0 = none), see heights_m"),
    "heights_m": ([0.0], "heights above the floor of heights_marker_ids [m]"),
    "robot_ids": (
        list(range(len(DEFAULT_ROBOT_MARKER_IDS))),
        "robot indices, published as /robot_<i>/pose",
    ),
    "robot_marker_ids": (list(DEFAULT_ROBOT_MARKER_IDS), "marker ID carried by each of robot_ids"),
    "search_period": (15, "full-frame search every N frames while tracking"),
    "reacquire_period": (3, "full-frame search period while markers are missing"),
    "expected_markers": (-1, "markers normally in view (-1 = corners + robots)"),
    "max_misses": (3, "frames a track survives undetected"),
    "search_scale": (0.5, "downscale factor of the full-frame search"),
    "min_radius_px": (6.0, "smallest marker radius to detect [px]"),
    "max_radius_px": (250.0, "largest marker radius to detect [px]"),
    "calibration_frames": (5, "frames of corner centres averaged per calibration"),
    "max_residual_px": (1.5, "corner reprojection RMS that raises a warning [px]"),
    "debug_image_period": (1.0, "seconds between debug images (0 = never)"),
    "reliable_frames": (
        False,
        "subscribe to the camera reliably (a publisher offering reliable, e.g. the sim node)",
    ),
    "mirror_pairs": (
        "warn",
        f"corner/robot IDs whose mirrored prints read as each other: {MIRROR_PAIR_POLICIES}",
    ),
    "publish_tf": (False, "also publish arena -> robot_<i>/whycode_marker on /tf (tf2_msgs)"),
    "video_source": ("", "'' = subscribe to the camera topics; else a device index or file"),
    "video_fps": (30.0, "frame rate at which video_source is read"),
    "camera_matrix": ([0.0], "row-major 3x3 K for video_source (unused with camera_info)"),
    "dist_coeffs": ([0.0], "OpenCV distortion coefficients for video_source"),
}


def _type_hint(default: object) -> str:
    """What a value for a parameter whose default is ``default`` must look like on the CLI."""
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, float):
        return f"a number with a decimal point, e.g. {default!r}"
    if isinstance(default, int):
        return f"an integer, e.g. {default}"
    if isinstance(default, str):
        return "a string"
    if isinstance(default, list) and default and isinstance(default[0], float):
        return f"a list of numbers with decimal points, e.g. {default}"
    if isinstance(default, list):
        return f"a list of integers, e.g. {default}"
    return type(default).__name__


def _pairs(keys: list[int], values: list[float], what: str) -> dict[int, float]:
    """Parallel ID / value arrays as a dict; ``[0]`` / ``[0.0]`` (the defaults) mean none."""
    if list(keys) == [0] and list(values) == [0.0]:
        return {}
    if len(keys) != len(values):
        raise ValueError(f"{what}: {len(keys)} marker IDs but {len(values)} values")
    if any(int(k) < 1 for k in keys):
        raise ValueError(f"{what}: marker IDs must be >= 1, got {list(keys)}")
    return {int(k): float(v) for k, v in zip(keys, values, strict=True)}


class LocaliserNode(Node):
    """WhyCode localiser; maths in :mod:`whycode_localiser.localiser`, ROS plumbing here."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("whycode_localiser", **kwargs)  # type: ignore[arg-type]
        for name, (default, text) in _PARAMS.items():
            try:
                self.declare_parameter(name, default, ParameterDescriptor(description=text))
            except ParameterException as e:  # a wrong-typed override: run_node exits cleanly
                raise ValueError(f"parameter '{name}' must be {_type_hint(default)} ({e})") from e
        self.config = self._read_config()
        self.localiser = Localiser(self.config.detector, self.config.tracker, self.config.arena)
        if self.localiser.mirror_conflicts:
            self.get_logger().warning(
                "marker IDs "
                + ", ".join(f"{a} and {b}" for a, b in self.localiser.mirror_conflicts)
                + " are mirror images: a mirrored print of one reads as the other "
                "(mirror_pairs:=reject refuses such a configuration)"
            )
        self._tf_pub = None
        self._tf_message: type | None = None
        if self.get_parameter("publish_tf").value:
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
            for robot in self.config.arena.robots.values()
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
            frames = (
                CAMERA_FRAME_QOS
                if self.get_parameter("reliable_frames").value
                else LATEST_FRAME_QOS
            )
            self.create_subscription(CameraInfo, topics.CAMERA_INFO, self._on_info, frames)
            self.create_subscription(Image, topics.CAMERA_IMAGE, self._on_image, frames)
        self.get_logger().info(
            f"WhyCode localiser: {self.localiser.detector.table.num_ids} IDs "
            f"({self.config.detector.bits} bits, hamming {self.config.detector.hamming}), "
            f"corners {self.config.arena.corner_ids}, robots {dict(self.config.arena.robots)}"
        )

    # ------------------------------------------------------------------ configuration
    def _read_config(self) -> NodeConfig:
        p = {name: self.get_parameter(name).value for name in _PARAMS}
        robot_ids = list(p["robot_ids"])
        marker_ids = list(p["robot_marker_ids"])
        if len(robot_ids) != len(marker_ids):
            raise ValueError(
                f"robot_ids ({len(robot_ids)}) and robot_marker_ids ({len(marker_ids)}) "
                "must have the same length"
            )
        heights = _pairs(list(p["heights_marker_ids"]), list(p["heights_m"]), "heights")
        size = tuple(float(v) for v in p["arena_size"])
        corners = tuple(int(v) for v in p["corner_ids"])
        if len(size) != 2:
            raise ValueError(f"arena_size needs 2 values [m], got {list(size)}")
        if len(corners) != 4:
            raise ValueError(f"corner_ids needs 4 IDs, got {list(corners)}")
        arena = ArenaConfig(
            size=(size[0], size[1]),
            corner_ids=(corners[0], corners[1], corners[2], corners[3]),
            corner_height=float(p["corner_height"]),
            default_height=float(p["default_height"]),
            heights=heights,
            robots=dict(
                zip((int(m) for m in marker_ids), (int(r) for r in robot_ids), strict=True)
            ),
            calibration_frames=int(p["calibration_frames"]),
            max_residual_px=float(p["max_residual_px"]),
            mirror_pairs=str(p["mirror_pairs"]),
        )
        detector = DetectorConfig(
            bits=int(p["bits"]),
            hamming=int(p["hamming"]),
            correct_errors=bool(p["correct_errors"]),
            marker_diameter=float(p["marker_diameter"]),
            search_scale=float(p["search_scale"]),
            min_radius_px=float(p["min_radius_px"]),
            max_radius_px=float(p["max_radius_px"]),
        )
        expected = int(p["expected_markers"])
        tracker = TrackerConfig(
            search_period=int(p["search_period"]),
            reacquire_period=int(p["reacquire_period"]),
            expected_markers=4 + len(arena.robots) if expected < 0 else expected,
            max_misses=int(p["max_misses"]),
        )
        period = float(p["debug_image_period"])
        fps = float(p["video_fps"])
        if period < 0 or not fps > 0:
            raise ValueError(f"need debug_image_period >= 0 and video_fps > 0, got {period}, {fps}")
        return NodeConfig(
            detector,
            tracker,
            arena,
            period,
            str(p["video_source"]),
            fps,
            tuple(float(v) for v in p["camera_matrix"]),
            tuple(float(v) for v in p["dist_coeffs"]),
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
        src = self.config.video_source
        k = self.config.camera_matrix
        if len(k) != 9:
            raise ValueError("video_source needs camera_matrix (9 values, row-major K)")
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
                f"{self.config.arena.max_residual_px} px: check corner_ids / arena_size, or "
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
            f"recalibrating from corners {self.config.arena.corner_ids} over "
            f"{self.config.arena.calibration_frames} frames"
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
