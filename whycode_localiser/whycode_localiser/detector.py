"""WhyCode marker detection: candidate search, sub-pixel ellipse, circle pose and code decoding.

Pure module (NumPy + OpenCV, no ROS). The two entry points are

- :meth:`MarkerDetector.search`: full-frame candidates on a downscaled image (local-mean
  threshold, ``connectedComponentsWithStats``, candidate filtering on the stats in NumPy);
- :meth:`MarkerDetector.refine`: one marker in a window around a predicted centre at full
  resolution — Otsu threshold of the window, the dark component's outer contour, sub-pixel
  edge points along ~100 rays (integral of a bilinear-sampled profile), undistortion, a direct
  ellipse fit with outlier rejection, the circle's pose (the two-fold ambiguity resolved by a
  known plane normal when given) and the Manchester-coded ring read on the marker plane.

Pixel convention: OpenCV's (pixel centres at integers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from whycode_localiser import marker_format as mf
from whycode_localiser.geometry import (
    CameraModel,
    CirclePose,
    FloatArray,
    _plane_basis,
    circle_normals,
    circle_pose_given_normal,
    circle_poses,
    conic_residuals,
    conic_to_normalised,
    fit_conic,
    rotation_from_normal_and_x,
)

UInt8Array = npt.NDArray[np.uint8]
RoughEllipse = tuple[tuple[float, float], tuple[float, float], float]
"""OpenCV ``fitEllipse`` form in distorted pixels: ((cx, cy), (width, height), angle_deg)."""


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings; sizes in full-resolution pixels unless stated."""

    bits: int = mf.DEFAULT_BITS
    """Code bits of the markers in use."""
    hamming: int = mf.DEFAULT_HAMMING
    """Minimum Hamming distance of the ID table."""
    correct_errors: bool = True
    """Nearest-code correction of up to (hamming − 1) // 2 misread bits."""
    marker_diameter: float = 0.12
    """Outer black disc diameter [m] (sets the distance of the 6-DoF pose)."""
    min_radius_px: float = 6.0
    """Smallest outer radius to detect [px]."""
    max_radius_px: float = 250.0
    """Largest outer radius to detect [px]."""
    search_scale: float = 0.5
    """Downscale factor of the full-frame search image (1 = full resolution)."""
    min_contrast: float = 20.0
    """Minimum grey-level difference between the black ring and the white paper."""
    max_aspect: float = 3.0
    """Largest major/minor axis ratio accepted (3 ≈ 70° of tilt)."""
    edge_rays: int = 96
    """Rays along which the outer edge is located with sub-pixel precision."""
    max_edge_rms_px: float = 0.6
    """Largest RMS distance of edge inliers to the fitted ellipse [px]."""
    min_manchester_margin: float = 0.15
    """Smallest half-cell contrast, relative to black-white contrast, for a valid code."""

    def __post_init__(self) -> None:
        problems = []
        if not 3 <= self.bits <= mf.MAX_BITS:
            problems.append(f"bits must be in 3..{mf.MAX_BITS}, got {self.bits}")
        if not 1 <= self.hamming <= self.bits:
            problems.append(f"hamming must be in 1..bits, got {self.hamming}")
        if not self.marker_diameter > 0:
            problems.append(f"marker_diameter must be > 0 m, got {self.marker_diameter}")
        if not 3.0 <= self.min_radius_px < self.max_radius_px:
            problems.append(
                f"need 3 <= min_radius_px < max_radius_px, got {self.min_radius_px}, "
                f"{self.max_radius_px}"
            )
        if not 0.1 <= self.search_scale <= 1.0:
            problems.append(f"search_scale must be in [0.1, 1], got {self.search_scale}")
        if not self.min_contrast > 0:
            problems.append(f"min_contrast must be > 0, got {self.min_contrast}")
        if not 16 <= self.edge_rays <= 1024:
            problems.append(f"edge_rays must be in 16..1024, got {self.edge_rays}")
        if not self.max_aspect >= 1.0:
            problems.append(f"max_aspect must be >= 1, got {self.max_aspect}")
        if problems:
            raise ValueError("invalid detector config: " + "; ".join(problems))


@dataclass(frozen=True)
class Candidate:
    """A marker-like blob: approximate centre and outer radius [full-resolution px]."""

    centre: FloatArray
    radius: float
    size: tuple[float, float] = (0.0, 0.0)
    """Bounding-box width and height of the dark ring [full-resolution px]."""

    @property
    def ellipse(self) -> RoughEllipse:
        """The bounding box as an axis-aligned rough ellipse (enough to start the edge stage)."""
        return ((float(self.centre[0]), float(self.centre[1])), self.size, 0.0)


@dataclass(frozen=True)
class Ellipse:
    """Image ellipse of the outer edge in ideal (undistorted) pixels: centre, semi-axes, angle."""

    cx: float
    cy: float
    a: float
    b: float
    angle_deg: float


@dataclass
class Detection:
    """One marker seen in one frame."""

    centre_px: FloatArray
    """(2,) sub-pixel image of the marker's true centre (distorted pixels, not the ellipse's)."""
    ellipse: Ellipse
    conic: FloatArray
    """(3, 3) normalised-coordinate conic of the outer edge."""
    position: FloatArray
    """(3,) marker centre in the camera frame [m] (distance from the marker diameter)."""
    rotation: FloatArray
    """(3, 3) camera-frame axes of the marker: x = start of bit 0, z = printed-face normal."""
    alternative_normal: FloatArray
    """(3,) normal of the rejected pose of the two-fold ambiguity."""
    normal_from_prior: bool
    """True when the pose used the given plane normal (ambiguity resolved by the prior)."""
    marker_id: int = 0
    """Decoded ID (0 = undecoded)."""
    reading: int | None = None
    """The raw code read (rotation as read), None when the ring was not Manchester-valid."""
    corrected_bits: int = 0
    yaw_in_plane: float = 0.0
    """Angle of bit 0's start in the plane basis (radians, CCW seen from the normal)."""
    has_yaw: bool = False
    quality: float = 0.0
    """0 … 1: edge fit, edge coverage, code contrast and correction combined."""
    radius_px: float = 0.0
    edge_rms_px: float = 0.0
    extras: dict[str, float] = field(default_factory=dict)
    rough_ellipse: RoughEllipse | None = None
    """Ellipse of the edge points in distorted pixels (the tracker's next-frame hint)."""

    @property
    def normal(self) -> FloatArray:
        return np.asarray(self.rotation[:, 2], dtype=np.float64)


def ellipse_from_conic(q: FloatArray) -> Ellipse | None:
    """Centre, semi-axes and angle of an ellipse conic; None if ``q`` is not an ellipse."""
    sign = 1.0 if q[0, 0] + q[1, 1] > 0 else -1.0  # make the quadratic part positive definite
    a, b, c = sign * float(q[0, 0]), sign * float(q[0, 1]), sign * float(q[1, 1])
    d, e, f = sign * float(q[0, 2]), sign * float(q[1, 2]), sign * float(q[2, 2])
    det = a * c - b * b
    if det <= 0:  # not an ellipse
        return None
    cx = (b * e - c * d) / det
    cy = (b * d - a * e) / det
    k = a * cx * cx + 2 * b * cx * cy + c * cy * cy + 2 * d * cx + 2 * e * cy + f
    # Eigenvalues of [[a, b], [b, c]] in closed form.
    mean, diff = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    l_small, l_big = mean - diff, mean + diff
    if k == 0 or -k / l_small <= 0 or -k / l_big <= 0:
        return None
    major = math.sqrt(-k / l_small)  # along the eigenvector of the smaller eigenvalue
    minor = math.sqrt(-k / l_big)
    angle = 0.5 * math.atan2(2 * b, a - c) + math.pi / 2  # direction of the major axis
    return Ellipse(cx, cy, major, minor, math.degrees(angle))


def _median(values: FloatArray) -> float:
    """Median without np.median's overhead (upper median for even sizes)."""
    k = len(values) // 2
    return float(np.partition(values, k)[k])


class MarkerDetector:
    """Stateless detector; one instance per camera/marker configuration."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        self.table = mf.CodeTable(
            self.config.bits, self.config.hamming, correct=self.config.correct_errors
        )
        n = self.config.edge_rays
        phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
        self._ray_cos = np.cos(phi)
        self._ray_sin = np.sin(phi)
        bits = self.config.bits
        self._n_ring = bits * 16
        th = np.linspace(0, 2 * np.pi, self._n_ring, endpoint=False)
        self._ring_theta = th
        radii = np.array([0.44, 0.49, 0.54]) * mf.OUTER_RADIUS
        self._ring_radii = radii
        self._profile_steps: dict[int, FloatArray] = {}

    # ------------------------------------------------------------------ full-frame search
    def search(self, gray: UInt8Array) -> list[Candidate]:
        """Marker-like blobs of a whole frame, from a ``search_scale`` downscaled copy."""
        cfg = self.config
        scale = cfg.search_scale
        if scale < 1.0:
            small = np.asarray(
                cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA),
                dtype=np.uint8,
            )
        else:
            small = gray
        return self._candidates(small, scale, offset=(0, 0))

    def search_window(self, gray: UInt8Array, centre: FloatArray, half: float) -> list[Candidate]:
        """Candidates in a square window of half-size ``half`` around ``centre`` (full res)."""
        h_img, w_img = gray.shape
        x0 = max(int(centre[0] - half), 0)
        y0 = max(int(centre[1] - half), 0)
        x1 = min(int(centre[0] + half) + 1, w_img)
        y1 = min(int(centre[1] + half) + 1, h_img)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return []
        roi = gray[y0:y1, x0:x1]
        cands = self._candidates(roi, 1.0, offset=(x0, y0))
        return sorted(cands, key=lambda c: float(np.hypot(*(c.centre - centre))))

    def _candidates(
        self, small: UInt8Array, scale: float, offset: tuple[int, int]
    ) -> list[Candidate]:
        cfg = self.config
        min_r = cfg.min_radius_px * scale
        max_r = cfg.max_radius_px * scale
        win = int(min(max(4 * max_r, 15), 2 * max(small.shape))) | 1
        win = min(win, 2 * (min(small.shape) // 2) - 1) if min(small.shape) > 3 else 3
        if min(small.shape) >= 64:
            # The local mean varies slowly: take it on a 4× smaller copy and interpolate back.
            tiny = cv2.resize(small, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
            win_t = max(3, (win // 4) | 1)
            win_t = min(win_t, 2 * (min(tiny.shape) // 2) - 1)
            mean = cv2.resize(
                cv2.blur(tiny, (win_t, win_t)),
                (small.shape[1], small.shape[0]),
                interpolation=cv2.INTER_LINEAR,
            )
        else:
            mean = cv2.blur(small, (win, win))
        thr_off = max(2, int(cfg.min_contrast / 3))
        # dark = small < mean - thr_off, computed in uint8 without overflow
        dark = cv2.compare(cv2.add(small, thr_off), mean, cv2.CMP_LT)
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(dark, connectivity=8)
        if n <= 1:
            return []
        st = stats[1:].astype(np.float64)
        cen = centroids[1:]
        w, h, area = st[:, cv2.CC_STAT_WIDTH], st[:, cv2.CC_STAT_HEIGHT], st[:, cv2.CC_STAT_AREA]
        big = np.maximum(w, h)
        sml = np.minimum(w, h)
        fill = area / np.maximum(w * h, 1.0)
        ok = (
            (big >= 2 * min_r)
            & (big <= 2 * max_r + 2)
            & (big <= cfg.max_aspect * sml + 2)
            & (fill > 0.3)
            & (fill < 0.9)
        )
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            return []
        # A ring has its own hole at the centroid: the label there is not the component's.
        cx = np.clip(np.rint(cen[idx, 0]).astype(np.int64), 0, small.shape[1] - 1)
        cy = np.clip(np.rint(cen[idx, 1]).astype(np.int64), 0, small.shape[0] - 1)
        hole = labels[cy, cx] != (idx + 1)
        idx = idx[hole]
        # Bounding-box centre is a better guess than the centroid of a ring with code gaps.
        bx = st[idx, cv2.CC_STAT_LEFT] + 0.5 * (w[idx] - 1)
        by = st[idx, cv2.CC_STAT_TOP] + 0.5 * (h[idx] - 1)
        out = []
        for x, y, r, bw, bh in zip(bx, by, 0.5 * big[idx], w[idx], h[idx], strict=True):
            centre = np.array(
                [(x + 0.5) / scale - 0.5 + offset[0], (y + 0.5) / scale - 0.5 + offset[1]]
            )
            out.append(Candidate(centre, float(r / scale), (float(bw / scale), float(bh / scale))))
        return out

    # ------------------------------------------------------------------ single marker
    def refine(
        self,
        gray: UInt8Array,
        camera: CameraModel,
        guess: FloatArray,
        radius: float,
        plane_normal: FloatArray | None = None,
    ) -> Detection | None:
        """Detect one marker near ``guess`` (full-res px) of outer radius about ``radius``.

        ``plane_normal`` (camera frame, towards the camera) is the known normal of the marker's
        plane; when given, it selects between the two poses and sets the pose's normal.
        """
        cfg = self.config
        h_img, w_img = gray.shape
        half = math.ceil(radius * 1.6 + 4)
        gx, gy = round(float(guess[0])), round(float(guess[1]))
        x0, y0 = max(gx - half, 0), max(gy - half, 0)
        x1, y1 = min(gx + half + 1, w_img), min(gy + half + 1, h_img)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        roi = gray[y0:y1, x0:x1]
        _thr, mask = cv2.threshold(roi, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        n, labels, stats, _centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return None
        st = stats[1:]
        w, h = st[:, cv2.CC_STAT_WIDTH], st[:, cv2.CC_STAT_HEIGHT]
        big = np.maximum(w, h).astype(np.float64)
        bx = st[:, cv2.CC_STAT_LEFT] + 0.5 * (w - 1)
        by = st[:, cv2.CC_STAT_TOP] + 0.5 * (h - 1)
        dist = np.hypot(bx + x0 - guess[0], by + y0 - guess[1])
        ok = (
            (big >= 2 * cfg.min_radius_px)
            & (big <= 2 * cfg.max_radius_px + 2)
            & (dist < 0.6 * radius + 3)
            & (big > 1.0 * radius)
            & (big < 3.0 * radius + 4)
        )
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            return None
        k = int(idx[np.argmin(dist[idx])]) + 1
        comp = (labels == k).astype(np.uint8)
        contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        contour = max(contours, key=len)
        if len(contour) < 12:
            return None
        (ecx, ecy), (ew, eh), eang = cv2.fitEllipse(contour)
        a0, b0 = 0.5 * max(ew, eh), 0.5 * min(ew, eh)
        if not (cfg.min_radius_px <= a0 <= cfg.max_radius_px) or a0 > cfg.max_aspect * b0:
            return None
        area = float(st[k - 1, cv2.CC_STAT_AREA])
        frac = area / (math.pi * a0 * b0)
        if not 0.55 < frac < 0.95:
            return None
        # The white centre must not belong to the dark component.
        icx, icy = round(ecx), round(ecy)
        if not (0 <= icy < comp.shape[0] and 0 <= icx < comp.shape[1]) or comp[icy, icx]:
            return None
        ellipse0: RoughEllipse = ((ecx + x0, ecy + y0), (ew, eh), eang)
        return self.refine_from_ellipse(gray, camera, ellipse0, plane_normal)

    def refine_from_ellipse(
        self,
        gray: UInt8Array,
        camera: CameraModel,
        ellipse0: RoughEllipse,
        plane_normal: FloatArray | None = None,
    ) -> Detection | None:
        """The edge stage alone, from a rough image ellipse (e.g. last frame's, moved on).

        This is the tracking fast path: no thresholding or contours; the edge fit, its RMS,
        the contrast and the Manchester check decide whether the marker is still there.
        """
        cfg = self.config
        edges = self._edge_points(gray, ellipse0)
        if edges is None:
            return None
        edge_px, black, white, coverage = edges
        if white - black < cfg.min_contrast:
            return None
        ideal = camera.undistort_pixels(edge_px)
        q_pix = fit_conic(ideal)
        if q_pix is None:
            return None
        res = conic_residuals(q_pix, ideal)
        inl = res < max(3.0 * float(np.sqrt(np.mean(res**2))) + 0.05, 0.3)
        n_inl = int(inl.sum())
        if n_inl < 0.6 * len(ideal):
            return None
        if n_inl < len(ideal):
            q_pix = fit_conic(ideal[inl])
            if q_pix is None:
                return None
            res = conic_residuals(q_pix, ideal[inl])
        rms = float(np.sqrt(np.mean(res**2)))
        if rms > cfg.max_edge_rms_px:
            return None
        ell = ellipse_from_conic(q_pix)
        if ell is None or ell.a > cfg.max_aspect * ell.b:
            return None
        q = conic_to_normalised(q_pix, camera.k)
        det = self._pose_and_code(
            gray, camera, q, ell, plane_normal, black, white, coverage * n_inl / len(ideal), rms
        )
        if det is not None:
            (cx, cy), (w, h), ang = cv2.fitEllipse(edge_px[inl].astype(np.float32))
            det.rough_ellipse = ((float(cx), float(cy)), (float(w), float(h)), float(ang))
        return det

    def _edge_points(
        self, gray: UInt8Array, ellipse: RoughEllipse
    ) -> tuple[FloatArray, float, float, float] | None:
        (cx, cy), (ew, eh), ang = ellipse
        ca, sa = math.cos(math.radians(ang)), math.sin(math.radians(ang))
        ax, by = 0.5 * ew, 0.5 * eh
        # Boundary points of the rough ellipse, one per ray.
        ex = ax * self._ray_cos
        ey = by * self._ray_sin
        px = ca * ex - sa * ey
        py = sa * ex + ca * ey
        rb = np.hypot(px, py)
        ux, uy = px / rb, py / rb
        # Profile from 0.75 to 1.22 of the boundary radius: black ring → white paper.
        n_s = int(np.clip(np.ceil(0.47 * max(ax, by) / 0.4), 10, 64))
        s = self._profile_steps.get(n_s)
        if s is None:
            s = self._profile_steps.setdefault(n_s, np.linspace(0.75, 1.22, n_s))
        t = rb[:, None] * s[None, :]  # (rays, samples) [px]
        mx = (cx + ux[:, None] * t).astype(np.float32)
        my = (cy + uy[:, None] * t).astype(np.float32)
        prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        prof = prof.astype(np.float64)
        # Reject rays leaving the image.
        h_img, w_img = gray.shape
        inside = (
            (mx.min(axis=1) >= 0)
            & (my.min(axis=1) >= 0)
            & (mx.max(axis=1) <= w_img - 1)
            & (my.max(axis=1) <= h_img - 1)
        )
        lo = prof[:, :3].mean(axis=1)
        hi = prof[:, -3:].mean(axis=1)
        if not inside.any():
            return None
        black = _median(lo[inside])
        white = _median(hi[inside])
        contrast = hi - lo
        good = inside & (contrast > 0.5 * (white - black)) & (contrast > self.config.min_contrast)
        if good.sum() < 0.5 * len(good):
            return None
        w = np.clip((hi[:, None] - prof) / np.maximum(contrast[:, None], 1e-9), 0.0, 1.0)
        step = rb * (s[1] - s[0])
        t_edge = rb * s[0] + step * (w.sum(axis=1) - 0.5)
        # The crossing must lie well inside the profile (else the ray hit something else).
        good &= (t_edge > rb * 0.8) & (t_edge < rb * 1.17)
        if good.sum() < 0.5 * len(good):
            return None
        pts = np.column_stack([cx + ux[good] * t_edge[good], cy + uy[good] * t_edge[good]])
        return pts, black, white, float(good.mean())

    def _pose_and_code(
        self,
        gray: UInt8Array,
        camera: CameraModel,
        q: FloatArray,
        ell: Ellipse,
        plane_normal: FloatArray | None,
        black: float,
        white: float,
        coverage: float,
        rms: float,
    ) -> Detection | None:
        radius_m = 0.5 * self.config.marker_diameter
        try:
            if plane_normal is not None:
                # The known plane normal picks one of the two poses and is used as the normal.
                normals = circle_normals(q)
                prior = np.asarray(plane_normal, dtype=np.float64)
                prior = prior / np.linalg.norm(prior)
                best = 0 if float(normals[0] @ prior) >= float(normals[1] @ prior) else 1
                other_normal = normals[1 - best]
                pose = circle_pose_given_normal(q, prior, radius_m)
                from_prior = True
            else:
                # No prior: the pose that reads the code ring more cleanly, else the frontal one.
                cand = circle_poses(q, radius_m)
                margins = [self._ring_margin(gray, camera, c, black, white) for c in cand]
                if abs(margins[0] - margins[1]) > 0.02:
                    best = int(np.argmax(margins))
                else:
                    best = int(np.argmax([-c.normal[2] for c in cand]))
                pose = cand[best]
                other_normal = cand[1 - best].normal
                from_prior = False
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not (np.all(np.isfinite(pose.centre)) and np.all(np.isfinite(other_normal))):
            return None
        centre_px = camera.project(pose.centre[None, :])[0]
        e1, e2 = _plane_basis(pose.normal)
        det = Detection(
            centre_px=centre_px,
            ellipse=ell,
            conic=q,
            position=pose.centre,
            rotation=np.column_stack([e1, e2, pose.normal]),
            alternative_normal=other_normal,
            normal_from_prior=from_prior,
            radius_px=0.5 * (ell.a + ell.b),
            edge_rms_px=rms,
        )
        self._decode(gray, camera, pose, e1, e2, black, white, det)
        fit_q = max(0.0, 1.0 - rms / self.config.max_edge_rms_px)
        det.quality = float(
            np.clip(coverage, 0, 1)
            * (0.5 + 0.5 * fit_q)
            * (1.0 if det.marker_id else 0.5)
            * (1.0 if det.corrected_bits == 0 else 0.7)
            * min(1.0, det.extras.get("margin", 0.0) / 0.6 + 0.3)
        )
        return det

    def _sample_ring(
        self,
        gray: UInt8Array,
        camera: CameraModel,
        pose: CirclePose,
        e1: FloatArray,
        e2: FloatArray,
    ) -> FloatArray:
        radius_m = 0.5 * self.config.marker_diameter
        th = self._ring_theta
        ring = np.cos(th)[:, None] * e1[None, :] + np.sin(th)[:, None] * e2[None, :]
        pts = (
            pose.centre[None, None, :]
            + radius_m * self._ring_radii[:, None, None] * ring[None, :, :]
        ).reshape(-1, 3)
        px = camera.project(pts).astype(np.float32).reshape(len(self._ring_radii), -1, 2)
        vals = cv2.remap(
            gray,
            px[:, :, 0].copy(),
            px[:, :, 1].copy(),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).astype(np.float64)
        return np.asarray(vals.mean(axis=0), dtype=np.float64)

    def _ring_margin(
        self, gray: UInt8Array, camera: CameraModel, pose: CirclePose, black: float, white: float
    ) -> float:
        e1, e2 = _plane_basis(pose.normal)
        sig = self._sample_ring(gray, camera, pose, e1, e2)
        cells = self._cells(sig, self._phase(sig))
        if cells is None:
            return 0.0
        d = np.abs(cells[0::2] - cells[1::2])
        even = cells[0::2]
        d2 = np.abs(cells[1::2] - np.concatenate([even[1:], even[:1]]))
        return float(max(d.min(), d2.min()) / max(white - black, 1e-6))

    def _phase(self, sig: FloatArray) -> float | None:
        """Phase (mod half a sector) of the Manchester cell boundaries, from the transitions."""
        bits = self.config.bits
        n = len(sig)
        mid = _median(sig)
        above = sig > mid
        nxt = np.concatenate([sig[1:], sig[:1]])
        cross = np.nonzero(above != np.concatenate([above[1:], above[:1]]))[0]
        if cross.size < bits:  # Manchester has at least one transition per bit
            return None
        s0, s1 = sig[cross], nxt[cross]
        frac = (mid - s0) / np.where(s1 != s0, s1 - s0, 1.0)
        theta = (cross + np.clip(frac, 0.0, 1.0)) * (2 * np.pi / n)
        z = np.exp(1j * 2 * bits * theta).mean()
        if abs(z) < 0.5:
            return None
        return float(np.angle(z) / (2 * bits))

    def _cells(self, sig: FloatArray, phase: float | None) -> FloatArray | None:
        """Mean signal over the central half of each of the 2·bits half-sector cells."""
        if phase is None:
            return None
        bits = self.config.bits
        n = len(sig)
        cell = 2 * np.pi / (2 * bits)
        centres = phase + (np.arange(2 * bits) + 0.5) * cell
        offs = np.linspace(-0.25, 0.25, 5) * cell
        ang = (centres[:, None] + offs[None, :]) % (2 * np.pi)
        pos = ang / (2 * np.pi) * n
        i0 = np.floor(pos).astype(np.int64) % n
        f = pos - np.floor(pos)
        vals = sig[i0] * (1 - f) + sig[(i0 + 1) % n] * f
        return np.asarray(vals.mean(axis=1), dtype=np.float64)

    def _decode(
        self,
        gray: UInt8Array,
        camera: CameraModel,
        pose: CirclePose,
        e1: FloatArray,
        e2: FloatArray,
        black: float,
        white: float,
        det: Detection,
    ) -> None:
        bits = self.config.bits
        sig = self._sample_ring(gray, camera, pose, e1, e2)
        phase = self._phase(sig)
        cells = self._cells(sig, phase)
        if cells is None or phase is None:
            return
        contrast = max(white - black, 1e-6)
        # Two ways to pair cells into bits; Manchester pairs always differ.
        d0 = cells[0::2] - cells[1::2]
        rolled = np.concatenate([cells[1:], cells[:1]])
        d1 = rolled[0::2] - rolled[1::2]
        if np.abs(d0).min() >= np.abs(d1).min():
            diffs, start = d0, phase
        else:
            diffs, start = d1, phase + np.pi / bits
        margin = float(np.abs(diffs).min() / contrast)
        det.extras["margin"] = margin
        if margin < self.config.min_manchester_margin:
            return
        reading = mf.bits_to_code((diffs > 0).astype(np.int64))
        det.reading = reading
        dec = self.table.decode(reading)
        if dec.marker_id == 0:
            return
        det.marker_id = dec.marker_id
        det.corrected_bits = dec.corrected_bits
        sector = 2 * np.pi / bits
        yaw = float((start - dec.shift * sector) % (2 * np.pi))
        det.yaw_in_plane = yaw
        det.has_yaw = True
        x_axis = math.cos(yaw) * e1 + math.sin(yaw) * e2
        det.rotation = rotation_from_normal_and_x(pose.normal, x_axis)

    # ------------------------------------------------------------------ whole frame
    def detect(
        self,
        gray: UInt8Array,
        camera: CameraModel,
        plane_normal: FloatArray | None = None,
    ) -> list[Detection]:
        """All markers of a frame (full search + refinement; no tracking)."""
        out: list[Detection] = []
        for cand in self.search(gray):
            if any(np.hypot(*(d.centre_px - cand.centre)) < d.radius_px for d in out):
                continue
            det = self.refine(gray, camera, cand.centre, cand.radius, plane_normal)
            if det is not None:
                out.append(det)
        return out


SUPPORTED_ENCODINGS = ("mono8", "bgr8", "rgb8", "bgra8", "rgba8", "mono16")


def image_to_gray(image: npt.NDArray[np.generic], encoding: str) -> UInt8Array:
    """A mono8 view/copy of an (H, W[, C]) image in a ROS ``encoding``; ValueError otherwise."""
    enc = encoding.lower()
    if image.size == 0:
        raise ValueError("empty image")
    if enc == "mono8":
        if image.ndim != 2 or image.dtype != np.uint8:
            raise ValueError(f"mono8 needs an (H, W) uint8 array, got {image.shape} {image.dtype}")
        return np.asarray(image, dtype=np.uint8)
    if enc == "mono16":
        if image.ndim != 2:
            raise ValueError(f"mono16 needs an (H, W) array, got {image.shape}")
        return np.asarray(np.asarray(image, dtype=np.uint16) >> 8, dtype=np.uint8)
    codes = {
        "bgr8": (3, cv2.COLOR_BGR2GRAY),
        "rgb8": (3, cv2.COLOR_RGB2GRAY),
        "bgra8": (4, cv2.COLOR_BGRA2GRAY),
        "rgba8": (4, cv2.COLOR_RGBA2GRAY),
    }
    if enc not in codes:
        raise ValueError(
            f"unsupported image encoding {encoding!r}; use one of {', '.join(SUPPORTED_ENCODINGS)}"
        )
    channels, code = codes[enc]
    if image.ndim != 3 or image.shape[2] != channels or image.dtype != np.uint8:
        raise ValueError(
            f"{enc} needs an (H, W, {channels}) uint8 array, got {image.shape} {image.dtype}"
        )
    return np.asarray(cv2.cvtColor(np.asarray(image, dtype=np.uint8), code), dtype=np.uint8)
