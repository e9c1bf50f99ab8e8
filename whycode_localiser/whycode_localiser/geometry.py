"""Camera model, conic fitting and the pose of a circle from its image (pure NumPy/OpenCV).

Conventions: pixel coordinates follow OpenCV (pixel centres at integers, x right, y down);
camera frame x right, y down, z forward; "normalised" coordinates are undistorted image-plane
coordinates at z = 1. A conic is a symmetric 3 × 3 matrix ``Q`` with ``x^T Q x = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics ``k`` (3 × 3) with OpenCV distortion ``dist`` (k1, k2, p1, p2[, k3…])."""

    k: FloatArray
    dist: FloatArray
    width: int
    height: int

    @staticmethod
    def create(
        k: npt.ArrayLike, dist: npt.ArrayLike | None, width: int, height: int
    ) -> CameraModel:
        k_arr = np.asarray(k, dtype=np.float64).reshape(3, 3)
        d_arr = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64).reshape(-1)
        if d_arr.size == 0:
            d_arr = np.zeros(5)
        if not (k_arr[0, 0] > 0 and k_arr[1, 1] > 0):
            raise ValueError(f"camera focal lengths must be positive, got K = {k_arr.tolist()}")
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width} x {height}")
        return CameraModel(k_arr, d_arr, int(width), int(height))

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    def undistort_pixels(self, pts: FloatArray) -> FloatArray:
        """(N, 2) distorted pixels → (N, 2) ideal (undistorted) pixels of the same camera."""
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion or pts.size == 0:
            return pts.copy()
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)
        out = cv2.undistortPoints(
            pts.reshape(-1, 1, 2), self.k, self.dist, None, None, self.k, crit
        )
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def normalise(self, pts: FloatArray) -> FloatArray:
        """(N, 2) distorted pixels → (N, 2) normalised coordinates."""
        ideal = self.undistort_pixels(pts)
        return np.column_stack(
            [
                (ideal[:, 0] - self.k[0, 2]) / self.k[0, 0],
                (ideal[:, 1] - self.k[1, 2]) / self.k[1, 1],
            ]
        )

    def project(self, pts_cam: FloatArray) -> FloatArray:
        """(N, 3) points in the camera frame → (N, 2) distorted pixels."""
        pts_cam = np.asarray(pts_cam, dtype=np.float64).reshape(-1, 3)
        if self.dist.size > 5:  # rational / thin-prism models: let OpenCV do it
            img, _ = cv2.projectPoints(pts_cam, np.zeros(3), np.zeros(3), self.k, self.dist)
            return np.asarray(img, dtype=np.float64).reshape(-1, 2)
        # The 5-parameter Brown-Conrady model, vectorised (projectPoints costs ~80 µs a call).
        d = np.zeros(5)
        d[: self.dist.size] = self.dist
        k1, k2, p1, p2, k3 = d
        x = pts_cam[:, 0] / pts_cam[:, 2]
        y = pts_cam[:, 1] / pts_cam[:, 2]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy = x * y
        xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
        k = self.k
        out = np.empty((len(x), 2))
        out[:, 0] = k[0, 0] * xd + k[0, 2]  # OpenCV ignores the skew term too
        out[:, 1] = k[1, 1] * yd + k[1, 2]
        return out

    def project_directions(self, dirs: FloatArray) -> FloatArray:
        """(N, 3) ray directions (z > 0) → (N, 2) distorted pixels."""
        dirs = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        return self.project(dirs / dirs[:, 2:3])

    def pixel_rays(self, pts: FloatArray) -> FloatArray:
        """(N, 2) distorted pixels → (N, 3) unit rays in the camera frame."""
        n = self.normalise(pts)
        rays = np.column_stack([n, np.ones(len(n))])
        return np.asarray(rays / np.linalg.norm(rays, axis=1, keepdims=True), dtype=np.float64)


def fit_conic(pts: FloatArray) -> FloatArray | None:
    """Direct least-squares ellipse fit (Fitzgibbon, Halir-Flusser form) on (N, 2) points.

    Points are centred and scaled first for conditioning. Returns the conic matrix in the
    input coordinates, or None when the points do not define an ellipse.
    """
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) < 6:
        return None
    mean = pts.mean(axis=0)
    scale = float(np.sqrt(((pts - mean) ** 2).sum(axis=1).mean()))
    if scale <= 0:
        return None
    x = (pts[:, 0] - mean[0]) / scale
    y = (pts[:, 1] - mean[1]) / scale
    d1 = np.column_stack([x * x, x * y, y * y])
    d2 = np.column_stack([x, y, np.ones_like(x)])
    s1 = d1.T @ d1
    s2 = d1.T @ d2
    s3 = d2.T @ d2
    try:
        t = -np.linalg.solve(s3, s2.T)
    except np.linalg.LinAlgError:
        return None
    m = s1 + s2 @ t
    m = np.array([m[2] / 2.0, -m[1], m[0] / 2.0])
    try:
        _evals, evecs = np.linalg.eig(m)
    except np.linalg.LinAlgError:
        return None
    evecs = np.real(evecs)
    cond = 4 * evecs[0] * evecs[2] - evecs[1] ** 2
    idx = np.nonzero(cond > 0)[0]
    if idx.size == 0:
        return None
    a1 = evecs[:, idx[0]]
    a, b, c = a1
    d, e, f = t @ a1
    q_norm = np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]])
    # Undo the normalisation: x_n = T x with T = [[1/s, 0, -mx/s], [0, 1/s, -my/s], [0, 0, 1]].
    tmat = np.array(
        [[1 / scale, 0, -mean[0] / scale], [0, 1 / scale, -mean[1] / scale], [0, 0, 1.0]]
    )
    q = tmat.T @ q_norm @ tmat
    return np.asarray(q / np.linalg.norm(q), dtype=np.float64)


def conic_residuals(q: FloatArray, pts: FloatArray) -> FloatArray:
    """Approximate geometric distance (Sampson) of (N, 2) points to conic ``q``."""
    h = np.column_stack([pts, np.ones(len(pts))])
    alg = np.einsum("ni,ij,nj->n", h, q, h)
    grad = 2 * (h @ q)[:, :2]
    return np.asarray(np.abs(alg) / np.maximum(np.linalg.norm(grad, axis=1), 1e-12))


def conic_centre(q: FloatArray) -> FloatArray:
    """Centre of the ellipse ``q`` (2,), in the conic's coordinates."""
    return np.asarray(np.linalg.solve(q[:2, :2], -q[:2, 2]), dtype=np.float64)


def conic_to_normalised(q_pix: FloatArray, k: FloatArray) -> FloatArray:
    """A conic in ideal pixel coordinates → the same conic in normalised coordinates."""
    q = k.T @ q_pix @ k
    return np.asarray(q / np.linalg.norm(q), dtype=np.float64)


@dataclass(frozen=True)
class CirclePose:
    """One of the two poses of a circle of known radius that explain an image conic."""

    centre: FloatArray
    """(3,) circle centre in the camera frame [m]."""
    normal: FloatArray
    """(3,) unit plane normal pointing towards the camera (n · centre < 0)."""


def _oriented(centre: FloatArray, normal: FloatArray) -> CirclePose:
    if centre[2] < 0:
        centre = -centre
    if float(normal @ centre) > 0:
        normal = -normal
    return CirclePose(centre, normal / np.linalg.norm(normal))


def _plane_basis(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A right-handed in-plane basis (e1, e2) with e1 × e2 = normal, e1 near camera +x."""
    nx, ny, nz = (float(v) for v in normal)
    e1 = np.array([1.0 - nx * nx, -nx * ny, -nx * nz])  # camera +x minus its normal part
    if e1 @ e1 < 1e-12:
        e1 = np.array([-ny * nx, 1.0 - ny * ny, -ny * nz])
    e1 /= math.sqrt(float(e1 @ e1))
    a, b, c = (float(v) for v in e1)
    e2 = np.array([ny * c - nz * b, nz * a - nx * c, nx * b - ny * a])  # normal × e1
    return e1, e2


def circle_pose_given_normal(q: FloatArray, normal: FloatArray, radius: float) -> CirclePose:
    """Centre of a circle of ``radius`` in the plane with ``normal`` that images to conic ``q``.

    The image of the centre is the pole of the plane's vanishing line (``n`` in normalised
    coordinates); the distance follows from the circle's radius.
    """
    normal = np.asarray(normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    pole = np.linalg.solve(q, normal)
    x0 = pole / (normal @ pole)  # on the plane n · X = 1
    e1, e2 = _plane_basis(normal)
    uqu = 0.5 * (e1 @ q @ e1 + e2 @ q @ e2)
    rho2 = -(x0 @ q @ x0) / uqu
    rho = float(np.sqrt(abs(rho2)))
    scale = radius / max(rho, 1e-12)
    return _oriented(x0 * scale, normal)


def circle_normals(q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The two plane normals (towards the camera) of a circle imaged as normalised conic ``q``.

    With eigenvalues λ1 ≥ λ2 > 0 > λ3 of ``q`` and eigenvectors v1, v2, v3 the normals are
    ±sqrt((λ1 − λ2)/(λ1 − λ3)) v1 + sqrt((λ2 − λ3)/(λ1 − λ3)) v3 (the two-fold ambiguity).
    """
    q = 0.5 * (q + q.T)
    evals, evecs = np.linalg.eigh(q)
    if (evals > 0).sum() == 1:  # want two positive, one negative
        evals = -evals
    order = np.argsort(-evals)  # λ1 ≥ λ2 > 0 > λ3
    l1, l2, l3 = evals[order]
    v = evecs[:, order]
    a = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    b = math.sqrt(max(l2 - l3, 0.0) / (l1 - l3))
    normals = v @ np.array([[a, -a], [0.0, 0.0], [b, b]])  # (3, 2): both candidates
    centres = np.linalg.solve(q, normals)  # their centre directions, up to sign
    out = []
    for i in range(2):
        normal, centre_dir = normals[:, i], centres[:, i]
        if centre_dir[2] < 0:
            centre_dir = -centre_dir
        if float(normal @ centre_dir) > 0:
            normal = -normal
        out.append(np.asarray(normal, dtype=np.float64))  # unit: v orthonormal, a² + b² = 1
    return out[0], out[1]


def circle_poses(q: FloatArray, radius: float) -> tuple[CirclePose, CirclePose]:
    """The two poses of a circle of ``radius`` whose image is the normalised conic ``q``."""
    q = 0.5 * (q + q.T)
    evals, evecs = np.linalg.eigh(q)
    if (evals > 0).sum() == 1:  # want two positive, one negative
        evals = -evals
    order = np.argsort(-evals)  # λ1 ≥ λ2 > 0 > λ3
    l1, l2, l3 = evals[order]
    v = evecs[:, order]
    a = np.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    b = np.sqrt(max(l2 - l3, 0.0) / (l1 - l3))
    poses = []
    for sign in (1.0, -1.0):
        normal = v @ np.array([sign * a, 0.0, b])
        poses.append(circle_pose_given_normal(q, normal, radius))
    return poses[0], poses[1]


def pole_direction(q: FloatArray, normal: FloatArray) -> FloatArray:
    """(3,) unit ray to the centre of a circle in a plane with ``normal`` imaged as ``q``."""
    pole = np.linalg.solve(q, np.asarray(normal, dtype=np.float64))
    if pole[2] < 0:
        pole = -pole
    return np.asarray(pole / np.linalg.norm(pole), dtype=np.float64)


def ray_plane(
    origin: FloatArray, direction: FloatArray, normal: FloatArray, offset: float
) -> FloatArray | None:
    """Intersection of ``origin + s·direction`` (s > 0) with the plane ``normal · X = offset``."""
    denom = float(normal @ direction)
    if abs(denom) < 1e-12:
        return None
    s = (offset - float(normal @ origin)) / denom
    if s <= 0:
        return None
    return np.asarray(origin + s * direction, dtype=np.float64)


def rotation_from_normal_and_x(normal: FloatArray, x_axis: FloatArray) -> FloatArray:
    """Rotation matrix with columns (x, y, z): z = ``normal``, x = ``x_axis`` made orthogonal."""
    z = normal / np.linalg.norm(normal)
    x = x_axis - (x_axis @ z) * z
    x /= np.linalg.norm(x)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])
    out = np.empty((3, 3))
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    return out


def wrap_angle(a: float) -> float:
    """Angle wrapped to (-π, π]."""
    return float((a + np.pi) % (2 * np.pi) - np.pi) if a != np.pi else float(np.pi)
