"""Camera model, conic fit and circle pose against exact synthetic projections."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from whycode_localiser.detector import ellipse_from_conic
from whycode_localiser.geometry import (
    CameraModel,
    circle_normals,
    circle_pose_given_normal,
    circle_poses,
    fit_conic,
    pole_direction,
    ray_plane,
)

CAM = CameraModel.create(
    [[1100.0, 0, 955.0], [0, 1105.0, 545.0], [0, 0, 1]],
    [-0.12, 0.03, 0.001, -0.002, 0.004],
    1920,
    1080,
)


def _circle(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = rng.normal(size=3)
    n[2] = -abs(n[2]) - 1.5
    n /= np.linalg.norm(n)
    c = np.array([rng.uniform(-1, 1), rng.uniform(-0.6, 0.6), rng.uniform(2, 4)])
    e1 = np.cross(n, [0.3, 1.0, 0.2])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    th = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    pts = c + 0.06 * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    return c, n, CAM.project(pts)


def test_projection_matches_opencv() -> None:
    pts = np.random.default_rng(0).normal(size=(200, 3)) + np.array([0.0, 0.0, 4.0])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), CAM.k, CAM.dist)
    assert np.abs(CAM.project(pts) - ref.reshape(-1, 2)).max() < 1e-9
    back = CAM.normalise(CAM.project(pts))
    assert np.abs(back - pts[:, :2] / pts[:, 2:]).max() < 1e-7


def test_one_of_the_two_poses_is_the_truth_and_the_normal_gives_the_centre() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        c, n, px = _circle(rng)
        q = fit_conic(CAM.normalise(px))
        assert q is not None
        poses = circle_poses(q, 0.06)
        best = max(poses, key=lambda p: float(p.normal @ n))
        assert np.linalg.norm(best.centre - c) < 1e-6
        normals = circle_normals(q)
        assert max(float(m @ n) for m in normals) > 1 - 1e-9
        assert all(float(m @ c) < 0 for m in normals)  # both face the camera
        given = circle_pose_given_normal(q, n, 0.06)
        assert np.linalg.norm(given.centre - c) < 1e-6
        ray = pole_direction(q, n)
        assert np.linalg.norm(ray - c / np.linalg.norm(c)) < 1e-9


def test_ray_plane() -> None:
    p = ray_plane(np.array([0, 0, 3.0]), np.array([0.6, 0, -0.8]), np.array([0, 0, 1.0]), 0.4)
    assert p is not None and p[2] == pytest.approx(0.4) and p[0] == pytest.approx(1.95)
    assert ray_plane(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), 1.0) is None


@pytest.mark.parametrize("deg", [0.0, 35.0, -20.0, 90.0])
def test_ellipse_parameters_from_conic(deg: float) -> None:
    th = np.linspace(0, 2 * np.pi, 60)
    a, b, ang = 30.0, 12.0, math.radians(deg)
    x, y = a * np.cos(th), b * np.sin(th)
    pts = np.column_stack(
        [100 + x * math.cos(ang) - y * math.sin(ang), 50 + x * math.sin(ang) + y * math.cos(ang)]
    )
    q = fit_conic(pts)
    assert q is not None
    for conic in (q, -q):
        e = ellipse_from_conic(conic)
        assert e is not None
        assert (e.cx, e.cy, e.a, e.b) == pytest.approx((100, 50, 30, 12), abs=1e-6)
        assert (e.angle_deg - deg) % 180 == pytest.approx(0, abs=1e-6) or (
            e.angle_deg - deg
        ) % 180 == pytest.approx(180, abs=1e-6)
