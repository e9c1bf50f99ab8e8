"""Detector accuracy and decoding against the synthetic renderer's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from whycode_localiser import marker_format as mf
from whycode_localiser.detector import DetectorConfig, MarkerDetector, image_to_gray
from whycode_localiser.render import (
    CameraPose,
    MarkerSpec,
    RenderOptions,
    default_camera,
    overhead_pose,
    project_marker_centre,
    random_crop_scene,
    render_scene,
    rotation_z,
)

TABLE = mf.CodeTable()
HARD = RenderOptions(blur_sigma=0.8, noise_sigma=3.0, gradient=0.3, gradient_angle=0.7)


def _refine(det: MarkerDetector, scene, prior=None):  # type: ignore[no-untyped-def]
    h, w = scene.image.shape
    guess = np.array([w / 2, h / 2]) + 1.3  # a rough guess, as a tracker would give
    radius = 0.5 * w / 1.8 / mf.CUT_RADIUS
    return det.refine(scene.image, scene.camera, guess, radius, prior)


def _yaw_error_deg(x_axis: np.ndarray, truth: np.ndarray, normal: np.ndarray) -> float:
    """In-plane angle between a detected x axis and the true one (about the true normal)."""
    x = x_axis - (x_axis @ normal) * normal
    return abs(math.degrees(math.atan2(float(x @ truth[:, 1]), float(x @ truth[:, 0]))))


def _perturbed(normal: np.ndarray, rng: np.random.Generator, deg: float) -> np.ndarray:
    """``normal`` tilted by exactly ``deg`` in a random direction."""
    axis = np.cross(normal, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    a = math.radians(deg)
    return normal * math.cos(a) + np.cross(axis, normal) * math.sin(a)


@pytest.mark.slow
def test_centre_yaw_and_ambiguity_accuracy_over_random_renders() -> None:
    # Prepare: 240 markers, tilt ≤ 30°, random position in a distorted 1080p frame,
    # blur, noise and a lighting gradient.
    rng = np.random.default_rng(11)
    det = MarkerDetector()
    errs, yaw_errs, resolved, resolved_no_prior, decoded = [], [], 0, 0, 0
    n = 240
    for _ in range(n):
        marker_id = int(rng.integers(1, TABLE.num_ids + 1))
        scene = random_crop_scene(rng, TABLE.code_for_id(marker_id), 12, options=HARD)
        # Execute: the plane normal as a calibrated arena gives it (0.5° off; a 4-corner
        # calibration measured in test_localiser is within 0.1°).
        d = _refine(det, scene, _perturbed(scene.normal, rng, 0.5))
        d0 = _refine(det, scene, None)
        # Assert per render
        assert d is not None
        assert d.marker_id in (0, marker_id)
        decoded += d.marker_id == marker_id
        errs.append(float(np.hypot(*(d.centre_px - scene.centre_px))))
        cand = [d.normal, d.alternative_normal]
        resolved += int(cand[0] @ scene.normal > cand[1] @ scene.normal)
        if d0 is not None:
            resolved_no_prior += int(
                d0.normal @ scene.normal > d0.alternative_normal @ scene.normal
            )
        if d.has_yaw and scene.tilt_deg <= 20:
            yaw_errs.append(_yaw_error_deg(d.rotation[:, 0], scene.spec.rotation, scene.normal))
    errs_a = np.array(errs)
    # Assert: the accuracy targets.
    assert decoded >= 0.98 * n  # single-frame decode rate at the hardest settings
    assert errs_a.mean() <= 0.1
    assert np.percentile(errs_a, 95) <= 0.2
    assert max(yaw_errs) <= 1.0
    assert resolved / n >= 0.999
    # Without a plane prior the code-ring test still picks the right pose most of the time.
    assert resolved_no_prior / n >= 0.85


def test_every_rotation_of_every_id_decodes() -> None:
    rng = np.random.default_rng(5)
    det = MarkerDetector()
    opts = RenderOptions(blur_sigma=0.6, noise_sigma=2.0, supersample=3)
    sector = 2 * math.pi / 12
    for marker_id in range(1, TABLE.num_ids + 1):
        for k in range(12):
            yaw = k * sector + rng.uniform(0, sector)
            scene = random_crop_scene(
                rng,
                TABLE.code_for_id(marker_id),
                12,
                yaw=yaw,
                max_tilt_deg=20,
                distance=(2.0, 2.8),
                options=opts,
            )
            d = _refine(det, scene, scene.normal)
            assert d is not None and d.marker_id == marker_id, (marker_id, k)
            assert _yaw_error_deg(d.rotation[:, 0], scene.spec.rotation, scene.normal) < 1.0


@pytest.mark.parametrize("correct", [True, False])
def test_mirrored_prints_never_read_as_their_own_id(correct: bool) -> None:
    rng = np.random.default_rng(8)
    det = MarkerDetector(DetectorConfig(correct_errors=correct))
    rejected = 0
    for marker_id in range(1, TABLE.num_ids + 1):
        code = TABLE.code_for_id(marker_id)
        scene = random_crop_scene(
            rng, code, 12, max_tilt_deg=15, distance=(2.0, 2.5), mirrored=True
        )
        d = _refine(det, scene, scene.normal)
        assert d is not None
        # The mirror image reads as sectors reversed and inverted, never as the printed ID…
        assert d.marker_id != marker_id
        # …and decodes exactly as that other code would (the format cannot tell them apart).
        assert d.marker_id == det.table.decode(mf.mirror_code(code, 12)).marker_id
        rejected += d.marker_id == 0
    # Exactly the IDs without a mirror twin in the table are rejected (4 pairs with
    # correction, 2 without: see test_marker_format's mirror tests).
    assert rejected == TABLE.num_ids - len(mf.mirror_reads(det.table))
    assert rejected == (8 if correct else 12)


def test_negative_markers_are_rejected() -> None:
    rng = np.random.default_rng(9)
    det = MarkerDetector()
    for marker_id in range(1, TABLE.num_ids + 1):
        scene = random_crop_scene(
            rng, TABLE.code_for_id(marker_id), 12, negative=True, max_tilt_deg=15
        )
        found = [d for d in det.detect(scene.image, scene.camera) if d.marker_id]
        assert found == []


def test_full_frame_search_finds_all_markers_among_clutter() -> None:
    # Prepare
    rng = np.random.default_rng(2)
    cam = default_camera()
    pose = overhead_pose((4.0, 3.0), 3.6, 10.0)
    specs = [
        MarkerSpec(
            TABLE.code_for_id(i),
            12,
            0.12,
            np.array([0.4 + 0.5 * i, 0.5 + 0.15 * i, 0.0]),
            rotation_z(0.7 * i),
        )
        for i in range(1, 7)
    ]
    img = render_scene(
        cam,
        pose,
        specs,
        RenderOptions(clutter=40, noise_sigma=2, blur_sigma=0.7, gradient=0.4),
        rng,
    )
    # Execute
    dets = MarkerDetector().detect(img, cam, pose.r @ np.array([0.0, 0.0, 1.0]))
    # Assert
    found = {d.marker_id: d for d in dets if d.marker_id}
    assert sorted(found) == [1, 2, 3, 4, 5, 6]
    for i, spec in enumerate(specs, start=1):
        truth = project_marker_centre(cam, pose, spec)
        assert np.hypot(*(found[i].centre_px - truth)) < 0.2


def test_empty_and_cluttered_scenes_give_no_ids() -> None:
    rng = np.random.default_rng(4)
    cam = default_camera(640, 360)
    pose = CameraPose.look_at([0, 0, 3.0], [0, 0, 0], [0, 1, 0])
    det = MarkerDetector()
    blank = np.full((360, 640), 128, np.uint8)
    assert det.detect(blank, cam) == []
    img = render_scene(cam, pose, [], RenderOptions(clutter=80, noise_sigma=4), rng)
    assert [d for d in det.detect(img, cam) if d.marker_id] == []


def test_image_encodings() -> None:
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 255  # red
    assert image_to_gray(bgr, "bgr8")[0, 0] == 76
    assert image_to_gray(bgr, "rgb8")[0, 0] == 29
    assert image_to_gray(np.full((2, 2), 65535, np.uint16), "mono16")[0, 0] == 255
    with pytest.raises(ValueError, match="unsupported image encoding"):
        image_to_gray(bgr, "yuv422")
    with pytest.raises(ValueError, match="empty"):
        image_to_gray(np.zeros((0, 0), np.uint8), "mono8")
    with pytest.raises(ValueError, match="bgr8 needs"):
        image_to_gray(np.zeros((4, 5), np.uint8), "bgr8")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"marker_diameter": 0.0},
        {"min_radius_px": 50, "max_radius_px": 40},
        {"search_scale": 2},
        {"bits": 20},
        {"edge_rays": 4},
    ],
)
def test_bad_detector_config_rejected(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="invalid detector config"):
        DetectorConfig(**kwargs)  # type: ignore[arg-type]
