"""The localiser node on an isolated domain: real Image and CameraInfo in, poses out."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.executables import find_node_executable
from fl_swarm_msgs_py.qos import DIAGNOSTICS_QOS, SENSOR_QOS
from whycode_localiser import marker_format as mf
from whycode_localiser.render import RenderOptions, default_camera

from graph_wait import wait_for_subscribers, wait_until
from whycode_scenarios import arena_scene

pytestmark = pytest.mark.ros


def _info(cam) -> CameraInfo:  # type: ignore[no-untyped-def]
    msg = CameraInfo()
    msg.width, msg.height = cam.width, cam.height
    msg.distortion_model = "plumb_bob"
    msg.k = [float(v) for v in cam.k.reshape(-1)]
    msg.d = [float(v) for v in cam.dist]
    return msg


def _image(img: np.ndarray, stamp_ns: int, encoding: str = "mono8") -> Image:
    msg = Image()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.header.frame_id = "overhead_camera"
    msg.height, msg.width = img.shape[:2]
    msg.encoding = encoding
    msg.step = img.shape[1] * (1 if img.ndim == 2 else img.shape[2])
    msg.data = img.tobytes()
    return msg


@pytest.fixture
def scene():  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(21)
    cam = default_camera(960, 540, hfov_deg=70)
    sc = arena_scene(
        rng,
        table=mf.CodeTable(),
        n_robots=2,
        arena_size=(2.0, 1.5),
        camera_height=2.0,
        tilt_deg=5.0,
        diameter=0.1,
        camera=cam,
    )
    return sc, sc.render(RenderOptions(noise_sigma=2.0, blur_sigma=0.6), rng)


def _node(rclpy_context, scene, **extra):  # type: ignore[no-untyped-def]
    from whycode_localiser.localiser_node import LocaliserNode

    sc = scene[0]
    params = {
        "arena_size": [2.0, 1.5],
        "marker_diameter": 0.1,
        "robot_ids": [0, 1],
        "robot_marker_ids": [5, 6],
        "heights_marker_ids": [5, 6],
        "heights_m": [sc.arena.heights[5], sc.arena.heights[6]],
        "debug_image_period": 0.0,
        **extra,
    }
    return LocaliserNode(
        context=rclpy_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
    )


def _camera_peer(make_node, name):  # type: ignore[no-untyped-def]
    """A peer node with the camera's two publishers and a list filling with detection summaries."""
    peer = make_node(name)
    img_pub = peer.create_publisher(Image, topics.CAMERA_IMAGE, SENSOR_QOS)
    info_pub = peer.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
    summaries: list[dict] = []
    peer.create_subscription(
        String, topics.MARKER_DETECTIONS, lambda m: summaries.append(json.loads(m.data)), SENSOR_QOS
    )
    return peer, img_pub, info_pub, summaries


def test_poses_summaries_and_diagnostics(make_node, rclpy_context, scene) -> None:  # type: ignore[no-untyped-def]
    from rclpy.executors import SingleThreadedExecutor

    # Prepare
    sc, img = scene
    node = _node(rclpy_context, scene, debug_image_period=0.2)
    peer = make_node("camera_and_agent")
    img_pub = peer.create_publisher(Image, topics.CAMERA_IMAGE, SENSOR_QOS)
    info_pub = peer.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
    poses: dict[int, list[PoseStamped]] = {0: [], 1: []}
    for r in poses:
        peer.create_subscription(
            PoseStamped, topics.robot_topic(r, topics.POSE), poses[r].append, SENSOR_QOS
        )
    summaries: list[dict] = []
    peer.create_subscription(
        String, topics.MARKER_DETECTIONS, lambda m: summaries.append(json.loads(m.data)), SENSOR_QOS
    )
    debug: list[Image] = []
    peer.create_subscription(Image, "/whycode_localiser/debug_image", debug.append, SENSOR_QOS)
    diags: list[DiagnosticArray] = []
    peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, DIAGNOSTICS_QOS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(peer)
    sent = [0]
    stamps: set[tuple[int, int]] = set()

    def spin_and_send(timeout: float) -> None:
        # A camera at ~20 Hz; between frames every node's callbacks get their turn.
        sent[0] += 1
        if sent[0] % 3 == 1:
            info_pub.publish(_info(sc.camera))
            msg = _image(img, 10**9 * 100 + sent[0] * 10**7)
            stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
            img_pub.publish(msg)
        executor.spin_once(timeout_sec=timeout)

    try:
        wait_for_subscribers(img_pub)
        wait_for_subscribers(info_pub)
        # Execute
        wait_until(
            lambda: poses[0] and poses[1] and diags and debug,
            timeout_s=60,
            what="poses of both robots, diagnostics and a debug image",
            spin_once=spin_and_send,
        )
    finally:
        executor.shutdown()
        node.destroy_node()
    # Assert: pose in the arena frame, stamped with an image's time, close to the truth.
    truth = {t.robot: t for t in sc.truth}
    for r in (0, 1):
        msg = poses[r][-1]
        assert msg.header.frame_id == topics.ARENA_FRAME
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) in stamps  # the image's time
        assert (
            math.hypot(msg.pose.position.x - truth[r].xyz[0], msg.pose.position.y - truth[r].xyz[1])
            < 0.005
        )
        yaw = 2 * math.atan2(msg.pose.orientation.z, msg.pose.orientation.w)
        assert abs((yaw - truth[r].yaw + math.pi) % (2 * math.pi) - math.pi) < math.radians(1)
    last = [s for s in summaries if "markers" in s][-1]
    assert last["calibrated"] and {m["id"] for m in last["markers"]} >= {1, 2, 3, 4, 5, 6}
    assert (debug[-1].encoding, debug[-1].width, debug[-1].height) == ("bgr8", 960, 540)
    keys = {kv.key for kv in diags[-1].status[0].values}
    assert {"fps", "processing_ms_p95", "lost_tracks_total", "calibrated"} <= keys


def test_bad_frames_are_reported_not_fatal(make_node, rclpy_context, scene) -> None:  # type: ignore[no-untyped-def]
    from rclpy.executors import SingleThreadedExecutor

    sc, img = scene
    node = _node(rclpy_context, scene)
    peer, img_pub, info_pub, summaries = _camera_peer(make_node, "bad_camera")
    client = peer.create_client(Trigger, "/whycode_localiser/recalibrate")
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(peer)

    def send_until(msg: Image, expect: str, info: bool) -> None:
        calls = [0]

        def step(timeout: float) -> None:
            calls[0] += 1
            if calls[0] % 3 == 1:
                if info:
                    info_pub.publish(_info(sc.camera))
                img_pub.publish(msg)
            executor.spin_once(timeout_sec=timeout)

        summaries.clear()
        wait_until(
            lambda: any(expect in s.get("error", "") for s in summaries),
            timeout_s=30,
            what=f"error summary {expect!r}",
            spin_once=step,
        )

    try:
        wait_for_subscribers(img_pub)
        # Execute / Assert: no camera info, wrong encoding, empty, truncated data.
        send_until(_image(img, 1), "no usable camera_info", info=False)
        send_until(_image(img, 2, "yuv422"), "unsupported image encoding", info=True)
        empty = _image(img, 3)
        empty.height = empty.width = 0
        empty.data = b""
        send_until(empty, "empty image", info=True)
        short = _image(img, 4)
        short.data = bytes(short.data[:1000])
        send_until(short, "bytes", info=True)
        # The node still works: a good bgr8 frame yields a normal summary.
        bgr = np.repeat(img[:, :, None], 3, axis=2)
        good = _image(bgr, 5, "bgr8")

        calls = [0]

        def step_good(timeout: float) -> None:
            calls[0] += 1
            if calls[0] % 3 == 1:
                info_pub.publish(_info(sc.camera))
                img_pub.publish(good)
            executor.spin_once(timeout_sec=timeout)

        summaries.clear()
        wait_until(
            lambda: any("markers" in s and s["markers"] for s in summaries),
            timeout_s=30,
            what="a normal summary",
            spin_once=step_good,
        )
        wait_until(
            client.service_is_ready,
            timeout_s=15,
            what="recalibrate service",
            spin_once=lambda t: executor.spin_once(timeout_sec=t),
        )
        future = client.call_async(Trigger.Request())
        wait_until(
            future.done,
            timeout_s=15,
            what="recalibrate reply",
            spin_once=lambda t: executor.spin_once(timeout_sec=t),
        )
        assert future.result().success
    finally:
        executor.shutdown()
        node.destroy_node()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"bits": 2}, "bits must be"),
        ({"robot_ids": [0, 1, 2]}, "same length"),
        ({"arena_size": [4.0]}, "'arena_size' needs 2"),
        ({"robot_marker_ids": [1, 6]}, "both corners and robots"),
        ({"marker_diameter": -0.1}, "marker_diameter"),
        ({"heights_marker_ids": [5], "heights_m": [0.1, 0.2]}, "heights"),
        ({"robot_marker_ids": [5, 99]}, "do not exist"),
        ({"robot_marker_ids": [5, 9], "mirror_pairs": "reject"}, "2↔9 are mirror images"),
        ({"mirror_pairs": "sometimes"}, "mirror_pairs must be one of"),
    ],
)
def test_bad_parameters_rejected_clearly(rclpy_context, scene, extra, message) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=message):
        _node(rclpy_context, scene, **extra)


def test_video_file_source(make_node, rclpy_context, scene, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import cv2
    from rclpy.executors import SingleThreadedExecutor

    # Prepare: a short MJPEG file of the rendered arena, as a webcam recording would be.
    sc, img = scene
    path = tmp_path / "arena.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (960, 540), False)
    for _ in range(40):
        writer.write(img)
    writer.release()
    node = _node(
        rclpy_context,
        scene,
        video_source=str(path),
        video_fps=50.0,
        camera_matrix=[float(v) for v in sc.camera.k.reshape(-1)],
        dist_coeffs=[float(v) for v in sc.camera.dist],
    )
    peer = make_node("agent")
    poses: list[PoseStamped] = []
    peer.create_subscription(
        PoseStamped, topics.robot_topic(0, topics.POSE), poses.append, SENSOR_QOS
    )
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(peer)
    try:
        # Execute
        wait_until(
            lambda: bool(poses),
            timeout_s=60,
            what="a pose from the video file",
            spin_once=lambda t: executor.spin_once(timeout_sec=t),
        )
    finally:
        executor.shutdown()
        node.destroy_node()
    # Assert
    truth = next(t for t in sc.truth if t.robot == 0)
    p = poses[-1].pose.position
    assert math.hypot(p.x - truth.xyz[0], p.y - truth.xyz[1]) < 0.01


def test_video_source_needs_intrinsics(rclpy_context, scene) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="camera_matrix"):
        _node(rclpy_context, scene, video_source="/nonexistent.avi")


def test_mirror_twins_are_warned_about_by_default(rclpy_context, scene) -> None:  # type: ignore[no-untyped-def]
    node = _node(rclpy_context, scene, robot_marker_ids=[5, 9])
    try:
        assert node.localiser.mirror_conflicts == [(2, 9)]
    finally:
        node.destroy_node()


TF2_MSGS = importlib.util.find_spec("tf2_msgs") is not None


@pytest.mark.parametrize(
    ("argument", "message"),
    [
        ("marker_diameter:=1", "parameter 'marker_diameter' must be a number with a decimal point"),
        ("arena_size:=[4,3]", "parameter 'arena_size' must be a list of numbers with decimal"),
        ("bits:=twelve", "parameter 'bits' must be an integer"),
        pytest.param(
            "publish_tf:=true",
            "publish_tf:=true needs tf2_msgs",
            marks=pytest.mark.skipif(TF2_MSGS, reason="tf2_msgs is importable here"),
        ),
    ],
)
def test_bad_parameter_values_exit_with_one_line(argument: str, message: str) -> None:
    # Execute: the installed executable, as `ros2 run` starts it.
    exe = find_node_executable("whycode_localiser", "localiser_node")
    result = subprocess.run(
        [str(exe), "--ros-args", "-p", argument], capture_output=True, text=True, timeout=60
    )
    # Assert: exit code 2 and the reason on one FATAL line, no traceback.
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert "Traceback" not in out
    fatal = [line for line in out.splitlines() if "FATAL" in line]
    assert len(fatal) == 1 and message in fatal[0], out


@pytest.mark.skipif(TF2_MSGS, reason="tf2_msgs is importable here")
def test_publish_tf_without_tf2_msgs_is_refused(rclpy_context, scene) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="publish_tf:=true needs tf2_msgs"):
        _node(rclpy_context, scene, publish_tf=True)


def test_a_frame_without_markers_still_gets_a_summary(make_node, rclpy_context, scene) -> None:  # type: ignore[no-untyped-def]
    from rclpy.executors import SingleThreadedExecutor

    # Prepare: the scene's camera looking at a bare, noisy floor.
    sc, img = scene
    rng = np.random.default_rng(5)
    floor = np.clip(rng.normal(150, 4, img.shape), 0, 255).astype(np.uint8)
    node = _node(rclpy_context, scene)
    peer, img_pub, info_pub, summaries = _camera_peer(make_node, "camera_on_empty_floor")
    poses: list[PoseStamped] = []
    peer.create_subscription(
        PoseStamped, topics.robot_topic(0, topics.POSE), poses.append, SENSOR_QOS
    )
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(peer)
    sent = [0]

    def step(timeout: float) -> None:
        sent[0] += 1
        if sent[0] % 3 == 1:
            info_pub.publish(_info(sc.camera))
            img_pub.publish(_image(floor, 10**9 * 7 + sent[0]))
        executor.spin_once(timeout_sec=timeout)

    try:
        wait_for_subscribers(img_pub)
        # Execute
        wait_until(
            lambda: len(summaries) >= 3, timeout_s=60, what="three summaries", spin_once=step
        )
    finally:
        executor.shutdown()
        node.destroy_node()
    # Assert: one normal summary per processed frame, stamped with it, listing nothing.
    for s in summaries:
        assert "error" not in s, s
        assert s["markers"] == [] and s["calibrated"] is False
        assert 7.0 < s["stamp"] < 7.000001  # an image's stamp: 7 s + a few ns
    assert poses == []
