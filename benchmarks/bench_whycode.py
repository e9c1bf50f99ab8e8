"""WhyCode localiser: speed on 1080p frames, accuracy against rendered ground truth, ID soak.

1. Tracking: 1920×1080 mono8 frames with 6 markers (4 arena corners + 2 robots, moving),
   the full ``Localiser`` pipeline after calibration, including its periodic full-frame search;
   frames per second sustained over ``--track-frames`` frames, and per-frame p50/p95/max.
2. Re-acquisition: a frame processed with no tracks (full-frame search + refinement of all).
3. For comparison, OpenCV's ArUco detector on the same frame.
4. Node latency: ``localiser_node`` as its own process on an isolated ROS domain; a camera
   process publishes 1080p ``sensor_msgs/Image`` frames at 30 Hz (best effort, as camera
   drivers do; stamped with the wall clock) and measures the stamp → ``/robot_0/pose`` receipt
   latency and how many frames gave a pose; once with Fast DDS's defaults and once with both
   processes on ``whycode_localiser.frame_transport.frames_environment()``.
5. Accuracy over ``--accuracy`` rendered markers (tilt ≤ 30°, blur, noise, gradient, lens
   distortion): centre error, yaw (tilt ≤ 20°), ambiguity with the arena's plane normal (0.5°
   off) and without any prior; arena x-y error of floor and 0.4 m markers over several arenas,
   and what a floor homography alone would give.
6. Soak: ``--soak`` hard renders (sequences of 5 frames, 1–3 markers, tilt ≤ 30°, clutter):
   published IDs that are wrong (must be 0).

Targets (issue): ≥ 60 fps tracking, re-acquisition ≤ 35 ms, node latency p95 ≤ 50 ms, centre
error mean ≤ 0.1 px and p95 ≤ 0.2 px, arena error ≤ 5 mm, yaw ≤ 1°, ambiguity ≥ 99.9 %, no wrong
ID in 10⁴ renders. The machine has two cores shared with other work: numbers measured under load
are pessimistic; the load average at start and end is recorded with the results.

    python benchmarks/bench_whycode.py [--quick] [--soak 10000] [--accuracy 3000]

Prints a table and writes benchmarks/results/whycode.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("whycode_localiser", "fl_swarm_msgs_py"):  # the source tree, with or without a build
    sys.path.insert(0, str(ROOT / _pkg))
sys.path.insert(0, str(ROOT / "tests"))  # graph_wait and whycode_scenarios, test helpers

from fl_swarm_msgs_py.isolation import isolate_ros_environment  # noqa: E402
from whycode_localiser import marker_format as mf  # noqa: E402
from whycode_localiser.detector import DetectorConfig, MarkerDetector  # noqa: E402
from whycode_localiser.frame_transport import frames_environment  # noqa: E402
from whycode_localiser.localiser import ArenaConfig, Localiser  # noqa: E402
from whycode_localiser.render import (  # noqa: E402
    MarkerSpec,
    RenderOptions,
    project_marker_centre,
    random_crop_scene,
    render_scene,
    rotation_z,
)
from whycode_localiser.tracker import TrackerConfig  # noqa: E402

from whycode_scenarios import arena_scene, soak_sequence  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
TARGETS = {
    "tracking_fps": 60.0,
    "reacquisition_ms": 35.0,
    "node_latency_p95_ms": 50.0,
    "centre_mean_px": 0.1,
    "centre_p95_px": 0.2,
    "arena_max_mm": 5.0,
    "yaw_max_deg": 1.0,
    "ambiguity_rate": 0.999,
}
TABLE = mf.CodeTable()
HARD = RenderOptions(blur_sigma=0.8, noise_sigma=3.0, gradient=0.3, gradient_angle=0.7)


def _load() -> float:
    return os.getloadavg()[0]


def _stats_ms(seconds: list[float]) -> dict[str, float]:
    a = 1000 * np.asarray(seconds)
    return {
        "p50_ms": float(np.median(a)),
        "p95_ms": float(np.percentile(a, 95)),
        "max_ms": float(a.max()),
        "mean_ms": float(a.mean()),
    }


def _moving_arena_frames(n_frames: int, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    """A 4-corner + 2-robot arena at 1080p whose robots drive 2 cm per frame."""
    scene = arena_scene(rng, table=TABLE, n_robots=2)
    frames = []
    opts = RenderOptions(noise_sigma=2.0, blur_sigma=0.7, gradient=0.3, clutter=20)
    for f in range(n_frames):
        robots = [
            MarkerSpec(
                s.code,
                s.bits,
                s.diameter,
                s.position + np.array([0.02 * f * math.cos(k), 0.02 * f * math.sin(k), 0.0]),
                rotation_z(0.05 * f + k),
            )
            for k, s in enumerate(scene.robots)
        ]
        frames.append(render_scene(scene.camera, scene.pose, scene.corners + robots, opts, rng))
    return scene, frames


def bench_speed(track_frames: int, rng: np.random.Generator) -> dict[str, Any]:
    scene, frames = _moving_arena_frames(16, rng)
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))  # back and forth
    loc = Localiser(DetectorConfig(), TrackerConfig(expected_markers=6), scene.arena)
    for f in range(10):  # confirm IDs and calibrate
        loc.process(frames[order[f % len(order)]], scene.camera)
    assert loc.calibration is not None, "arena did not calibrate"
    times, searched, seen = [], 0, []
    t_start = time.perf_counter()
    for i in range(track_frames):
        img = frames[order[i % len(order)]]
        t0 = time.perf_counter()
        res = loc.process(img, scene.camera)
        times.append(time.perf_counter() - t0)
        searched += res.searched
        seen.append(len(res.robot_poses))
    wall = time.perf_counter() - t_start
    tracking = {
        "frames": track_frames,
        "fps": track_frames / sum(times),
        "fps_wall": track_frames / wall,
        "search_frames": searched,
        "robots_published_mean": float(np.mean(seen)),
        **_stats_ms(times),
    }
    # Re-acquisition: no tracks at all.
    reacq = []
    for i in range(40):
        loc.tracker.reset()
        t0 = time.perf_counter()
        loc.tracker.process(frames[i % len(frames)], scene.camera, loc.calibration.floor_normal_cam)
        reacq.append(time.perf_counter() - t0)
    det = MarkerDetector()
    search = []
    for i in range(20):
        t0 = time.perf_counter()
        det.search(frames[i % len(frames)])
        search.append(time.perf_counter() - t0)
    aruco_ms = None
    if hasattr(cv2, "aruco"):
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
        detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
        aruco = []
        for i in range(15):
            t0 = time.perf_counter()
            detector.detectMarkers(frames[i % len(frames)])
            aruco.append(time.perf_counter() - t0)
        aruco_ms = _stats_ms(aruco)
    return {
        "tracking": tracking,
        "reacquisition": _stats_ms(reacq),
        "full_frame_search_only": _stats_ms(search),
        "aruco_same_frame": aruco_ms,
    }


NODE_TRANSPORTS = ("default", "frames_profile")


def bench_node_latency(seconds: float, transport: str) -> dict[str, Any]:
    """One node-latency run in a fresh process: Fast DDS reads its XML profile once per process."""
    env = dict(os.environ)
    if transport == "frames_profile":
        env.update(frames_environment())
    out = subprocess.run(
        [sys.executable, __file__, "--node-child", transport, "--latency-seconds", str(seconds)],
        env=env,
        capture_output=True,
        text=True,
        timeout=seconds + 180,
    )
    if out.returncode != 0:
        raise RuntimeError(f"node latency run ({transport}) failed:\n{out.stderr[-3000:]}")
    return {"transport": transport, **json.loads(out.stdout.strip().splitlines()[-1])}


def _node_latency_run(seconds: float, rng: np.random.Generator) -> dict[str, Any]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image

    from fl_swarm_msgs_py import topics
    from fl_swarm_msgs_py.qos import SENSOR_QOS

    from graph_wait import wait_until

    scene, frames = _moving_arena_frames(8, rng)
    h5, h6 = scene.arena.heights[5], scene.arena.heights[6]
    args = [
        sys.executable,
        "-m",
        "whycode_localiser.localiser_node",
        "--ros-args",
        "-p",
        "robot_ids:=[0,1]",
        "-p",
        "robot_marker_ids:=[5,6]",
        "-p",
        "heights_marker_ids:=[5,6]",
        "-p",
        f"heights_m:=[{h5},{h6}]",
        "-p",
        "expected_markers:=6",
        "-p",
        "debug_image_period:=0.0",
    ]
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            [
                str(ROOT / "whycode_localiser"),
                str(ROOT / "fl_swarm_msgs_py"),
                os.environ.get("PYTHONPATH", ""),
            ]
        ),
    )
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_camera", context=context)
    img_pub = node.create_publisher(Image, topics.CAMERA_IMAGE, SENSOR_QOS)
    info_pub = node.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
    latencies: list[float] = []
    node.create_subscription(
        PoseStamped,
        topics.robot_topic(0, topics.POSE),
        lambda m: latencies.append(
            time.time() - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
        ),
        SENSOR_QOS,
    )
    node_diag: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if "WhyCode" in st.name:
                node_diag.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    info = CameraInfo()
    cam = scene.camera
    info.width, info.height, info.distortion_model = cam.width, cam.height, "plumb_bob"
    info.k = [float(v) for v in cam.k.reshape(-1)]
    info.d = [float(v) for v in cam.dist]
    sent = [0]
    datas = [f.tobytes() for f in frames]

    def publish() -> None:
        i = sent[0]
        msg = Image()
        now = time.time()
        msg.header.stamp.sec = int(now)
        msg.header.stamp.nanosec = int((now - int(now)) * 1e9)
        msg.height, msg.width, msg.encoding, msg.step = cam.height, cam.width, "mono8", cam.width
        msg.data = datas[(i // 3) % len(datas)]  # robots move every third frame
        info_pub.publish(info)
        img_pub.publish(msg)
        sent[0] += 1

    node.create_timer(1 / 30, publish)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        wait_until(lambda: img_pub.get_subscription_count() > 0, 60, "the node's subscription")
        wait_until(
            lambda: len(latencies) > 0,
            60,
            "first pose",
            spin_once=lambda t: executor.spin_once(timeout_sec=t),
        )
        latencies.clear()
        sent_before = sent[0]
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
        n_sent = sent[0] - sent_before
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    lat = _stats_ms(latencies) if latencies else {}
    own = {
        k: float(node_diag[k])
        for k in ("fps", "frames", "processing_ms_p50", "processing_ms_p95", "stamp_latency_ms_p95")
        if k in node_diag
    }
    return {
        "frames_sent": n_sent,
        "poses_received": len(latencies),
        "load_end": _load(),
        **lat,
        "node_reported": own,
    }


def bench_accuracy(n: int, rng: np.random.Generator) -> dict[str, Any]:
    det = MarkerDetector()
    errs, yaws = [], []
    resolved = resolved_np = decoded = wrong = 0
    for _ in range(n):
        marker_id = int(rng.integers(1, TABLE.num_ids + 1))
        sc = random_crop_scene(rng, TABLE.code_for_id(marker_id), 12, options=HARD)
        axis = np.cross(sc.normal, rng.normal(size=3))
        axis /= np.linalg.norm(axis)
        a = math.radians(0.5)
        prior = sc.normal * math.cos(a) + np.cross(axis, sc.normal) * math.sin(a)
        h, w = sc.image.shape
        guess = np.array([w / 2, h / 2]) + 1.3
        radius = 0.5 * w / 1.8 / mf.CUT_RADIUS
        d = det.refine(sc.image, sc.camera, guess, radius, prior)
        d0 = det.refine(sc.image, sc.camera, guess, radius, None)
        if d is None:
            continue
        decoded += d.marker_id == marker_id
        wrong += d.marker_id not in (0, marker_id)
        errs.append(float(np.hypot(*(d.centre_px - sc.centre_px))))
        resolved += int(d.normal @ sc.normal > d.alternative_normal @ sc.normal)
        if d0 is not None:
            resolved_np += int(d0.normal @ sc.normal > d0.alternative_normal @ sc.normal)
        if d.has_yaw and sc.tilt_deg <= 20:
            x = d.rotation[:, 0] - (d.rotation[:, 0] @ sc.normal) * sc.normal
            r = sc.spec.rotation
            yaws.append(abs(math.degrees(math.atan2(float(x @ r[:, 1]), float(x @ r[:, 0])))))
    e = np.asarray(errs)
    return {
        "renders": n,
        "detected": len(errs),
        "decoded_single_frame": decoded,
        "wrong_single_frame_decodes": wrong,
        "centre_mean_px": float(e.mean()),
        "centre_p95_px": float(np.percentile(e, 95)),
        "centre_max_px": float(e.max()),
        "yaw_max_deg_tilt_le_20": float(max(yaws)),
        "yaw_p95_deg_tilt_le_20": float(np.percentile(yaws, 95)),
        "ambiguity_rate_with_plane_prior": resolved / len(errs),
        "ambiguity_rate_without_prior": resolved_np / len(errs),
    }


def bench_arena(seeds: int, rng: np.random.Generator) -> dict[str, Any]:
    floor, raised, yaw, homography = [], [], [], []
    opts = RenderOptions(blur_sigma=0.7, noise_sigma=2.5, gradient=0.35, vignetting=0.2, clutter=30)
    for s in range(seeds):
        tilt = [0.0, 10.0, 20.0][s % 3]
        scene = arena_scene(
            rng, table=TABLE, tilt_deg=tilt, camera_height=3.6 if tilt < 15 else 3.8
        )
        loc = Localiser(DetectorConfig(), TrackerConfig(expected_markers=10), scene.arena)
        res = None
        for _ in range(8):
            res = loc.process(scene.render(opts, rng), scene.camera)
        assert res is not None and res.calibrated
        und = scene.camera.undistort_pixels(
            np.array([project_marker_centre(scene.camera, scene.pose, c) for c in scene.corners])
        )
        hom, _ = cv2.findHomography(und, scene.arena.corner_positions()[:, :2])
        for spec, t in zip(scene.robots, scene.truth, strict=True):
            if t.robot not in res.robot_poses:
                continue
            x, y, _, psi = res.robot_poses[t.robot]
            err = 1000 * math.hypot(x - t.xyz[0], y - t.xyz[1])
            (raised if t.xyz[2] > 0 else floor).append(err)
            yaw.append(abs(math.degrees((psi - t.yaw + math.pi) % (2 * math.pi) - math.pi)))
            if t.xyz[2] > 0:
                px = scene.camera.undistort_pixels(
                    project_marker_centre(scene.camera, scene.pose, spec)[None, :]
                )
                xy = cv2.perspectiveTransform(px.reshape(1, 1, 2), hom).reshape(2)
                homography.append(1000 * float(np.hypot(*(xy - t.xyz[:2]))))
    return {
        "arenas": seeds,
        "floor_max_mm": max(floor),
        "floor_mean_mm": float(np.mean(floor)),
        "raised_0p4m_max_mm": max(raised),
        "raised_0p4m_mean_mm": float(np.mean(raised)),
        "yaw_max_deg": max(yaw),
        "floor_homography_raised_max_mm": max(homography),
        "robots_measured": len(floor) + len(raised),
    }


def bench_soak(renders: int, rng: np.random.Generator) -> dict[str, Any]:
    published = wrong = frames = 0
    t0 = time.perf_counter()
    while frames < renders:
        loc = Localiser(DetectorConfig(), TrackerConfig(), ArenaConfig())
        for frame in soak_sequence(rng, TABLE):
            frames += 1
            for obs in loc.process(frame.image, frame.camera).observations:
                if not obs.marker_id:
                    continue
                published += 1
                near = int(np.argmin([np.hypot(*(c - obs.centre_px)) for c in frame.centres_px]))
                wrong += obs.marker_id != frame.ids[near]
    return {
        "renders": frames,
        "published_ids": published,
        "wrong_ids": wrong,
        "seconds": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--soak", type=int, default=10_000, help="soak renders (default 10000)")
    ap.add_argument("--accuracy", type=int, default=3000, help="accuracy renders (default 3000)")
    ap.add_argument("--track-frames", type=int, default=600)
    ap.add_argument("--latency-seconds", type=float, default=15.0)
    ap.add_argument("--skip-node", action="store_true", help="no ROS node latency run")
    ap.add_argument(
        "--only-node",
        action="store_true",
        help="only the node latency runs (printed, results file untouched)",
    )
    ap.add_argument("--node-child", choices=NODE_TRANSPORTS, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.quick:
        args.soak, args.accuracy, args.track_frames, args.latency_seconds = 300, 300, 200, 5.0
    rng = np.random.default_rng(2024)
    if args.node_child:  # the parent claimed the domain and set the transport environment
        print(json.dumps(_node_latency_run(args.latency_seconds, rng)))
        return 0
    claim = isolate_ros_environment()
    if args.only_node:
        for transport in NODE_TRANSPORTS:
            print(json.dumps(bench_node_latency(args.latency_seconds, transport), indent=2))
        return 0
    load_start = _load()
    results: dict[str, Any] = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "opencv": cv2.__version__,
            "load_start": load_start,
        },
        "targets": TARGETS,
    }
    t0 = time.time()
    results["speed"] = bench_speed(args.track_frames, rng)
    if not args.skip_node:
        results["node_latency"] = {
            t: {"load_start": _load(), **bench_node_latency(args.latency_seconds, t)}
            for t in NODE_TRANSPORTS
        }
    results["accuracy"] = bench_accuracy(args.accuracy, rng)
    results["arena"] = bench_arena(3 if args.quick else 9, rng)
    results["soak"] = bench_soak(args.soak, rng)
    results["machine"]["load_end"] = _load()
    results["seconds"] = time.time() - t0
    claim.release()

    sp, acc, ar, so = results["speed"], results["accuracy"], results["arena"], results["soak"]
    node = results.get("node_latency", {}).get("frames_profile", {})
    node0 = results.get("node_latency", {}).get("default", {})
    rows = [
        (
            "tracking fps (6 markers, 1080p)",
            f"{sp['tracking']['fps']:.1f}",
            "≥ 60",
            sp["tracking"]["fps"] >= 60,
        ),
        (
            "tracking frame p50 / p95 / max [ms]",
            f"{sp['tracking']['p50_ms']:.1f} / {sp['tracking']['p95_ms']:.1f} / "
            f"{sp['tracking']['max_ms']:.1f}",
            "",
            None,
        ),
        (
            "re-acquisition frame p50 / p95 [ms]",
            f"{sp['reacquisition']['p50_ms']:.1f} / {sp['reacquisition']['p95_ms']:.1f}",
            "≤ 35",
            sp["reacquisition"]["p95_ms"] <= 35,
        ),
        (
            "ArUco on the same frame p50 [ms]",
            "n/a" if not sp["aruco_same_frame"] else f"{sp['aruco_same_frame']['p50_ms']:.1f}",
            "",
            None,
        ),
        (
            "node latency, Fast DDS defaults p50 / p95 [ms]",
            "skipped"
            if not node0.get("p95_ms")
            else f"{node0['p50_ms']:.1f} / {node0['p95_ms']:.1f}",
            "",
            None,
        ),
        (
            "  poses / frames sent",
            "skipped" if not node0 else f"{node0['poses_received']} / {node0['frames_sent']}",
            "",
            None,
        ),
        (
            "node latency, frames profile p50 / p95 [ms]",
            "skipped" if not node.get("p95_ms") else f"{node['p50_ms']:.1f} / {node['p95_ms']:.1f}",
            "≤ 50",
            None if not node.get("p95_ms") else node["p95_ms"] <= 50,
        ),
        (
            "  poses / frames sent",
            "skipped" if not node else f"{node['poses_received']} / {node['frames_sent']}",
            "",
            None,
        ),
        (
            "centre error mean / p95 [px]",
            f"{acc['centre_mean_px']:.3f} / {acc['centre_p95_px']:.3f}",
            "≤ 0.1 / 0.2",
            acc["centre_mean_px"] <= 0.1 and acc["centre_p95_px"] <= 0.2,
        ),
        (
            "yaw max, tilt ≤ 20° [deg]",
            f"{acc['yaw_max_deg_tilt_le_20']:.2f}",
            "≤ 1",
            acc["yaw_max_deg_tilt_le_20"] <= 1,
        ),
        (
            "ambiguity with plane prior",
            f"{acc['ambiguity_rate_with_plane_prior']:.4%}",
            "≥ 99.9 %",
            acc["ambiguity_rate_with_plane_prior"] >= 0.999,
        ),
        ("ambiguity without prior", f"{acc['ambiguity_rate_without_prior']:.2%}", "", None),
        (
            "arena max floor / 0.4 m [mm]",
            f"{ar['floor_max_mm']:.2f} / {ar['raised_0p4m_max_mm']:.2f}",
            "≤ 5",
            max(ar["floor_max_mm"], ar["raised_0p4m_max_mm"]) <= 5,
        ),
        (
            "floor homography alone, 0.4 m [mm]",
            f"{ar['floor_homography_raised_max_mm']:.0f}",
            "",
            None,
        ),
        ("arena yaw max [deg]", f"{ar['yaw_max_deg']:.2f}", "≤ 1", ar["yaw_max_deg"] <= 1),
        (
            f"soak: wrong IDs in {so['renders']} renders",
            f"{so['wrong_ids']} (of {so['published_ids']} published)",
            "0",
            so["wrong_ids"] == 0,
        ),
    ]
    width = max(len(r[0]) for r in rows)
    print(
        f"\nWhyCode localiser benchmark (load {load_start:.1f} → {_load():.1f} on "
        f"{os.cpu_count()} cores; numbers under load are pessimistic)"
    )
    for name, value, target, ok in rows:
        mark = "" if ok is None else ("ok" if ok else "MISSED")
        print(f"  {name:<{width}}  {value:>26}  {target:>12}  {mark}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "whycode.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {RESULTS / 'whycode.json'} in {results['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
