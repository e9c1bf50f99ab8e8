"""End-to-end localisation on rendered arenas: calibration, arena accuracy, tracking, voting."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from whycode_localiser import marker_format as mf
from whycode_localiser.detector import DetectorConfig
from whycode_localiser.localiser import ArenaConfig, Localiser, robot_transforms
from whycode_localiser.render import (
    CameraPose,
    MarkerSpec,
    RenderOptions,
    default_camera,
    project_marker_centre,
    render_scene,
    rotation_z,
)
from whycode_localiser.tracker import TrackerConfig

from whycode_scenarios import arena_scene, soak_sequence

TABLE = mf.CodeTable()
HARD = RenderOptions(blur_sigma=0.7, noise_sigma=2.5, gradient=0.35, vignetting=0.2, clutter=30)


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "tilt"), [(1, 10.0), (2, 20.0)])
def test_arena_poses_of_floor_and_raised_markers(seed: int, tilt: float) -> None:
    # Prepare: 1080p, barrel distortion, camera tilted, 3 robots on the floor and 3 at 0.4 m.
    rng = np.random.default_rng(seed)
    scene = arena_scene(rng, table=TABLE, tilt_deg=tilt, camera_height=3.6 if tilt < 15 else 3.8)
    loc = Localiser(
        DetectorConfig(marker_diameter=0.12), TrackerConfig(expected_markers=10), scene.arena
    )
    # Execute: a few frames (fresh noise each) to confirm IDs and calibrate.
    result = None
    for f in range(8):
        result = loc.process(scene.render(HARD, rng), scene.camera, stamp=float(f))
    # Assert
    assert result is not None and result.calibrated
    assert result.residual_px is not None and result.residual_px < 0.5
    assert not result.residual_warning
    floor_truth = scene.pose.r[:, 2]
    assert loc.calibration is not None
    angle = math.degrees(math.acos(float(loc.calibration.floor_normal_cam @ floor_truth)))
    assert angle < 0.1
    assert sorted(result.robot_poses) == list(range(6))
    for t in scene.truth:
        x, y, z, yaw = result.robot_poses[t.robot]
        assert math.hypot(x - t.xyz[0], y - t.xyz[1]) <= 0.005, t
        assert z == pytest.approx(t.xyz[2])
        dyaw = (yaw - t.yaw + math.pi) % (2 * math.pi) - math.pi
        assert abs(math.degrees(dyaw)) <= 1.0
    summary = json.loads(result.to_json())
    assert summary["calibrated"] is True
    assert {m["id"] for m in summary["markers"]} >= set(range(1, 11))


@pytest.mark.slow
def test_floor_homography_alone_errs_by_decimetres_for_raised_markers() -> None:
    # Prepare: the same arena, robots 0.4 m up, seen through a floor-plane homography.
    rng = np.random.default_rng(3)
    scene = arena_scene(rng, table=TABLE, tilt_deg=10.0)
    cam, pose = scene.camera, scene.pose
    img_corners = np.array([project_marker_centre(cam, pose, c) for c in scene.corners])
    obj = scene.arena.corner_positions()[:, :2]
    und = cam.undistort_pixels(img_corners)
    hom, _ = cv2.findHomography(und, obj)
    errs = []
    for spec, t in zip(scene.robots, scene.truth, strict=True):
        if t.xyz[2] == 0:
            continue
        px = cam.undistort_pixels(project_marker_centre(cam, pose, spec)[None, :])
        xy = cv2.perspectiveTransform(px.reshape(1, 1, 2), hom).reshape(2)
        errs.append(float(np.hypot(*(xy - t.xyz[:2]))))
    # Assert: the error the ray/height-plane intersection removes.
    assert max(errs) > 0.05


def test_recalibration_on_demand_and_bad_arena_warns() -> None:
    rng = np.random.default_rng(4)
    scene = arena_scene(rng, table=TABLE, n_robots=2)
    img = scene.render(RenderOptions(noise_sigma=1.5), rng)
    loc = Localiser(DetectorConfig(), TrackerConfig(), scene.arena)
    for _ in range(7):
        res = loc.process(img, scene.camera)
    assert res.calibrated and not res.residual_warning
    loc.request_recalibration()
    res = loc.process(img, scene.camera)
    assert not res.calibrated and res.robot_poses == {}
    # A wrongly configured arena size cannot be fitted: the residual warning fires.
    wrong = ArenaConfig(
        size=(4.5, 3.0),
        robots=dict(scene.arena.robots),
        heights=dict(scene.arena.heights),
        max_residual_px=1.0,
    )
    loc = Localiser(DetectorConfig(), TrackerConfig(), wrong)
    for _ in range(7):
        res = loc.process(img, scene.camera)
    assert res.calibrated and res.residual_warning


def test_marker_leaving_and_reentering_the_view_keeps_its_id() -> None:
    # Prepare: a small camera; marker ID 9 drives out of the right edge and comes back.
    rng = np.random.default_rng(6)
    cam = default_camera(480, 320, hfov_deg=50)
    pose = CameraPose.look_at([0, 0, 1.6], [0, 0, 0], [0, 1, 0])
    loc = Localiser(
        DetectorConfig(), TrackerConfig(expected_markers=2, reacquire_period=2), ArenaConfig()
    )
    xs = list(np.linspace(-0.3, 1.0, 14)) + list(np.linspace(1.0, -0.2, 14))
    seen, wrong, frames_missing = [], 0, 0
    for f, x in enumerate(xs):
        specs = [
            MarkerSpec(TABLE.code_for_id(9), 12, 0.09, np.array([x, 0.05, 0]), rotation_z(f * 0.1)),
            MarkerSpec(TABLE.code_for_id(13), 12, 0.09, np.array([-0.3, -0.2, 0]), rotation_z(1)),
        ]
        img = render_scene(cam, pose, specs, RenderOptions(noise_sigma=2, blur_sigma=0.6), rng)
        res = loc.process(img, cam, float(f))
        ids = {o.marker_id for o in res.observations if o.marker_id}
        wrong += len(ids - {9, 13})
        seen.append(9 in ids)
        in_view = abs(project_marker_centre(cam, pose, specs[0])[0] - 240) < 200
        frames_missing += in_view and 9 not in ids
    assert wrong == 0
    assert seen[3] and seen[-1]  # tracked before leaving, re-acquired after coming back
    assert not all(seen)  # it really left
    assert frames_missing <= 8  # confirmation (3 frames) twice plus the re-acquisition period


def test_empty_frames_give_an_empty_summary() -> None:
    loc = Localiser()
    cam = default_camera(320, 240)
    res = loc.process(np.full((240, 320), 90, np.uint8), cam, stamp=1.5)
    summary = json.loads(res.to_json())
    assert summary["markers"] == [] and summary["calibrated"] is False
    assert summary["stamp"] == 1.5


@pytest.mark.slow
def test_soak_no_wrong_id_is_ever_published() -> None:
    # Prepare: 60 sequences × 5 frames = 300 hard renders (benchmarks/bench_whycode.py runs 10⁴).
    rng = np.random.default_rng(12)
    published = wrong = 0
    for _ in range(60):
        loc = Localiser(DetectorConfig(marker_diameter=0.12), TrackerConfig(), ArenaConfig())
        for frame in soak_sequence(rng, TABLE):
            res = loc.process(frame.image, frame.camera)
            for obs in res.observations:
                if not obs.marker_id:
                    continue
                published += 1
                near = int(np.argmin([np.hypot(*(c - obs.centre_px)) for c in frame.centres_px]))
                wrong += obs.marker_id != frame.ids[near]
    assert wrong == 0
    assert published > 150  # the test is not passing by publishing nothing


@pytest.mark.parametrize(
    "kwargs",
    [
        {"size": (0.0, 3.0)},
        {"corner_ids": (1, 1, 2, 3)},
        {"robots": {1: 0}},
        {"robots": {5: 0, 6: 0}},
        {"calibration_frames": 0},
        {"heights": {5: float("nan")}},
        {"mirror_pairs": "ignore"},
    ],
)
def test_bad_arena_config_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="invalid arena config"):
        ArenaConfig(**kwargs)  # type: ignore[arg-type]


def test_ids_outside_the_table_rejected() -> None:
    with pytest.raises(ValueError, match="do not exist"):
        Localiser(DetectorConfig(bits=8, hamming=3), TrackerConfig(), ArenaConfig())


@pytest.mark.parametrize("policy", ["warn", "reject", "allow"])
def test_mirror_twins_in_use_are_flagged_or_refused(policy: str) -> None:
    # Prepare: corners 1-4 with robots wearing 9 (corner 2's mirror) and 14 (corner 4's, one
    # bit off: only a twin while errors are corrected).
    robots = {5: 0, 9: 1, 14: 2}
    for correct, twins in ((True, [(2, 9), (4, 14)]), (False, [(2, 9)])):
        detector = DetectorConfig(correct_errors=correct)
        arena = ArenaConfig(robots=robots, mirror_pairs=policy)
        # Execute / Assert
        if policy == "reject":
            with pytest.raises(ValueError, match="2↔9") as err:
                Localiser(detector, TrackerConfig(), arena)
            assert ("4↔14" in str(err.value)) == correct
        else:
            assert Localiser(detector, TrackerConfig(), arena).mirror_conflicts == twins
    # The default IDs of four robots (5-8) have no twin among themselves or the corners.
    safe = ArenaConfig(robots={5: 0, 6: 1, 7: 2, 8: 3}, mirror_pairs="reject")
    assert Localiser(DetectorConfig(), TrackerConfig(), safe).mirror_conflicts == []


def test_robot_transforms_from_poses() -> None:
    poses = {3: (1.0, 2.0, 0.4, math.pi / 2), 0: (0.5, 0.25, 0.0, -math.pi)}
    tfs = robot_transforms(poses)
    assert [t.child for t in tfs] == ["robot_0/whycode_marker", "robot_3/whycode_marker"]
    assert all(t.parent == "arena" for t in tfs)
    assert tfs[1].translation == (1.0, 2.0, 0.4)
    for t, (_, _, _, yaw) in zip(tfs, (poses[0], poses[3]), strict=True):
        x, y, z, w = t.rotation
        assert x == y == 0.0 and math.isclose(z * z + w * w, 1.0)
        # The quaternion turns the arena's x axis to the pose's heading.
        heading = math.atan2(2 * w * z, 1 - 2 * z * z)
        assert math.isclose(math.cos(heading - yaw), 1.0, abs_tol=1e-12)
    assert robot_transforms({}) == []
