"""Synthetic overhead-camera renderer for WhyCode markers (pure NumPy/OpenCV, no ROS).

Every marker is rendered by inverse mapping: each of ``supersample²`` sub-pixel samples is
undistorted into a camera ray, intersected with the marker's plane, and shaded by the printed
pattern, so perspective, tilt and lens distortion are exact up to the supersampling. The
background (floor with a lighting gradient and clutter) is drawn at pixel resolution, then blur,
noise and 8-bit quantisation are applied to the whole frame.

World frame = arena frame (x, y on the floor, z up). A marker's rotation has columns
(x = direction of the start of bit 0, y, z = normal of the printed face).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from whycode_localiser import marker_format as mf
from whycode_localiser.geometry import CameraModel, FloatArray

UInt8Array = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class CameraPose:
    """World → camera transform: ``X_cam = r @ X_world + t``."""

    r: FloatArray
    t: FloatArray

    @property
    def centre(self) -> FloatArray:
        """(3,) camera centre in the world frame."""
        return np.asarray(-self.r.T @ self.t, dtype=np.float64)

    @staticmethod
    def look_at(eye: npt.ArrayLike, target: npt.ArrayLike, up: npt.ArrayLike) -> CameraPose:
        """A camera at ``eye`` looking at ``target``; image "up" (−y) towards ``up``."""
        eye_a = np.asarray(eye, dtype=np.float64)
        z = np.asarray(target, dtype=np.float64) - eye_a
        z /= np.linalg.norm(z)
        up_a = np.asarray(up, dtype=np.float64)
        x = np.cross(z, up_a)
        if np.linalg.norm(x) < 1e-9:
            raise ValueError("look_at: up is parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        r = np.vstack([x, y, z])
        return CameraPose(r, -r @ eye_a)


def rotation_z(yaw: float) -> FloatArray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tilted_rotation(yaw: float, tilt: float, tilt_axis_angle: float) -> FloatArray:
    """Yaw about +z, then a tilt by ``tilt`` about the horizontal axis at ``tilt_axis_angle``."""
    axis = np.array([np.cos(tilt_axis_angle), np.sin(tilt_axis_angle), 0.0])
    rvec = axis * tilt
    rt, _ = cv2.Rodrigues(rvec)
    return np.asarray(rt @ rotation_z(yaw), dtype=np.float64)


@dataclass(frozen=True)
class MarkerSpec:
    """One printed marker placed in the world."""

    code: int
    """The code printed (``CodeTable.code_for_id``)."""
    bits: int
    diameter: float
    """Outer black disc diameter [m]."""
    position: FloatArray
    """(3,) marker centre in the world frame [m]."""
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    """(3, 3) columns: bit-0 direction, y, printed-face normal."""
    mirrored: bool = False
    """Printed mirror-image (e.g. seen through a transparency)."""
    negative: bool = False
    """Black and white swapped over the whole marker disc."""
    paper_radius: float = mf.CUT_RADIUS
    """White paper around the disc, as a multiple of the outer radius."""


@dataclass(frozen=True)
class RenderOptions:
    """Image-formation settings; reflectances in [0, 1], noise in grey levels."""

    supersample: int = 4
    black: float = 0.06
    white: float = 0.88
    floor: float = 0.45
    exposure: float = 255.0
    gradient: float = 0.0
    """Peak-to-peak relative illumination change across the frame (0.3 = ±15 %)."""
    gradient_angle: float = 0.0
    vignetting: float = 0.0
    """Relative illumination loss at the frame corners."""
    blur_sigma: float = 0.0
    """Gaussian blur [px] (defocus / motion)."""
    noise_sigma: float = 0.0
    clutter: int = 0
    """Number of random distractor shapes (discs, rings, bars, lines) on the floor."""


def marker_reflectance(
    a: FloatArray, b: FloatArray, spec: MarkerSpec, black: float, white: float
) -> tuple[FloatArray, FloatArray]:
    """Reflectance and coverage of marker-plane points (a, b) in outer radii (a along bit 0).

    Returns ``(value, alpha)``: alpha is 1 on the paper (inside ``paper_radius``), 0 outside.
    """
    rho = np.hypot(a, b)
    theta = np.arctan2(b, a)
    if spec.mirrored:
        theta = -theta
    theta = np.mod(theta, 2 * np.pi)
    sector_f = theta / (2 * np.pi) * spec.bits
    sector = np.minimum(sector_f.astype(np.int64), spec.bits - 1)
    first_half = (sector_f - sector) < 0.5
    bit_values = np.array(mf.code_bits(spec.code, spec.bits), dtype=bool)
    bit = bit_values[sector]
    code_white = np.where(first_half, bit, ~bit)
    is_white = np.where(
        rho < mf.CODE_INNER_RADIUS,
        True,
        np.where(rho < mf.RING_INNER_RADIUS, code_white, rho >= mf.OUTER_RADIUS),
    )
    if spec.negative:
        is_white = np.where(rho < mf.OUTER_RADIUS, ~is_white, is_white)
    value = np.where(is_white, white, black)
    alpha = (rho < spec.paper_radius).astype(np.float64)
    return value, alpha


def project_marker_centre(camera: CameraModel, pose: CameraPose, spec: MarkerSpec) -> FloatArray:
    """(2,) distorted pixel of the marker's true centre (the ground truth of detection)."""
    return np.asarray(camera.project((pose.r @ spec.position + pose.t)[None, :])[0])


def _marker_bbox(
    camera: CameraModel, pose: CameraPose, spec: MarkerSpec
) -> tuple[int, int, int, int] | None:
    th = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    rad = 0.5 * spec.diameter * spec.paper_radius
    pts_w = spec.position + rad * (
        np.cos(th)[:, None] * spec.rotation[:, 0] + np.sin(th)[:, None] * spec.rotation[:, 1]
    )
    pts_c = pts_w @ pose.r.T + pose.t
    if np.any(pts_c[:, 2] <= 1e-3):
        return None
    px = camera.project(pts_c)
    x0 = int(np.floor(px[:, 0].min())) - 2
    x1 = int(np.ceil(px[:, 0].max())) + 3
    y0 = int(np.floor(px[:, 1].min())) - 2
    y1 = int(np.ceil(px[:, 1].max())) + 3
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, camera.width), min(y1, camera.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def _illumination(camera: CameraModel, options: RenderOptions) -> FloatArray:
    h, w = camera.height, camera.width
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    u = (xs - w / 2) / w
    v = (ys - h / 2) / h
    illum = 1.0 + options.gradient * (
        u * np.cos(options.gradient_angle) + v * np.sin(options.gradient_angle)
    )
    if options.vignetting:
        illum *= 1.0 - options.vignetting * (u * u + v * v) / 0.5
    return np.asarray(illum, dtype=np.float64)


def _draw_clutter(img: FloatArray, n: int, rng: np.random.Generator, scale_px: float) -> None:
    h, w = img.shape
    for _ in range(n):
        kind = int(rng.integers(0, 5))
        val = float(rng.choice([rng.uniform(0.02, 0.2), rng.uniform(0.6, 0.95)]))
        cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = int(rng.uniform(0.3, 2.0) * scale_px) + 2
        if kind == 0:  # solid disc
            cv2.circle(img, (cx, cy), size, val, -1, cv2.LINE_AA)
        elif kind == 1:  # plain ring (a codeless marker look-alike)
            cv2.circle(img, (cx, cy), size, val, max(2, size // 3), cv2.LINE_AA)
        elif kind == 2:  # rectangle
            cv2.rectangle(img, (cx, cy), (cx + size, cy + size // 2), val, -1, cv2.LINE_AA)
        elif kind == 3:  # line / cable
            ex, ey = cx + int(rng.integers(-4, 5) * size), cy + int(rng.integers(-4, 5) * size)
            cv2.line(img, (cx, cy), (ex, ey), val, max(1, size // 8), cv2.LINE_AA)
        else:  # ellipse
            cv2.ellipse(
                img,
                (cx, cy),
                (size, max(2, size // 2)),
                float(rng.uniform(0, 180)),
                0,
                360,
                val,
                -1,
                cv2.LINE_AA,
            )


def marker_bbox(
    camera: CameraModel, pose: CameraPose, spec: MarkerSpec
) -> tuple[int, int, int, int] | None:
    """Pixel window ``(x0, y0, x1, y1)`` (end-exclusive) that holds the marker's paper, or None
    when it is behind the camera or outside the frame."""
    return _marker_bbox(camera, pose, spec)


def draw_marker(
    img: FloatArray,
    camera: CameraModel,
    pose: CameraPose,
    spec: MarkerSpec,
    options: RenderOptions,
    offset: tuple[int, int] = (0, 0),
) -> None:
    """Composite ``spec`` into the reflectance image ``img`` in place.

    ``img`` is the window of ``camera``'s frame whose top-left pixel is ``offset`` = (x, y), so
    a caller can redraw one marker into a small window of a frame it keeps.
    """
    bbox = _marker_bbox(camera, pose, spec)
    if bbox is None:
        return
    ox, oy = offset
    x0, y0 = max(bbox[0], ox), max(bbox[1], oy)
    x1, y1 = min(bbox[2], ox + img.shape[1]), min(bbox[3], oy + img.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    ss = max(1, int(options.supersample))
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    cam_centre = pose.centre
    gy, gx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
    sx = (gx[:, :, None, None] + offs[None, None, None, :]).repeat(ss, axis=2)
    sy = (gy[:, :, None, None] + offs[None, None, :, None]).repeat(ss, axis=3)
    pts = np.column_stack([sx.reshape(-1), sy.reshape(-1)])
    rays_c = camera.pixel_rays(pts)
    rays_w = rays_c @ pose.r  # r.T @ ray for each row
    normal = spec.rotation[:, 2]
    denom = rays_w @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((spec.position - cam_centre) @ normal) / denom
    hit = cam_centre + s[:, None] * rays_w - spec.position
    radius = 0.5 * spec.diameter
    a = hit @ spec.rotation[:, 0] / radius
    b = hit @ spec.rotation[:, 1] / radius
    value, alpha = marker_reflectance(a, b, spec, options.black, options.white)
    valid = np.isfinite(s) & (s > 0)
    alpha = np.where(valid, alpha, 0.0)
    value = np.where(valid, value, 0.0)
    shape = (y1 - y0, x1 - x0, ss * ss)
    cover = alpha.reshape(shape).mean(axis=2)
    shade = (alpha * value).reshape(shape).mean(axis=2)
    patch = img[y0 - oy : y1 - oy, x0 - ox : x1 - ox]
    img[y0 - oy : y1 - oy, x0 - ox : x1 - ox] = shade + (1.0 - cover) * patch


def render_reflectance(
    camera: CameraModel,
    pose: CameraPose,
    markers: Sequence[MarkerSpec],
    options: RenderOptions,
    rng: np.random.Generator | None = None,
) -> FloatArray:
    """(H, W) float reflectance image (before lighting, blur and noise)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    img = np.full((camera.height, camera.width), options.floor, dtype=np.float64)
    if options.clutter:
        _draw_clutter(img, options.clutter, rng, 0.015 * max(camera.width, camera.height))
    for spec in markers:
        draw_marker(img, camera, pose, spec, options)
    return img


def illumination(camera: CameraModel, options: RenderOptions) -> FloatArray:
    """(H, W) relative illumination (gradient and vignetting) of ``options``."""
    return _illumination(camera, options)


def render_scene(
    camera: CameraModel,
    pose: CameraPose,
    markers: Sequence[MarkerSpec],
    options: RenderOptions | None = None,
    rng: np.random.Generator | None = None,
) -> UInt8Array:
    """(H, W) mono8 image of ``markers`` seen by ``camera`` at ``pose``."""
    options = options or RenderOptions()
    rng = rng if rng is not None else np.random.default_rng(0)
    refl = render_reflectance(camera, pose, markers, options, rng)
    if options.gradient or options.vignetting:
        refl = refl * _illumination(camera, options)
    img = refl * options.exposure
    if options.blur_sigma > 0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), options.blur_sigma), dtype=np.float64)
    if options.noise_sigma > 0:
        img = img + rng.normal(0.0, options.noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def default_camera(width: int = 1920, height: int = 1080, hfov_deg: float = 80.0) -> CameraModel:
    """A webcam-like camera: square pixels, centred principal point, mild barrel distortion."""
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    k = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    return CameraModel.create(k, [-0.08, 0.02, 0.0, 0.0, 0.0], width, height)


def overhead_pose(
    arena_size: tuple[float, float], height: float, tilt_deg: float = 0.0
) -> CameraPose:
    """A camera ``height`` above the arena centre, tilted by ``tilt_deg`` about the arena x axis.

    Arena +x appears to the right in the image, +y up.
    """
    cx, cy = arena_size[0] / 2, arena_size[1] / 2
    tilt = np.radians(tilt_deg)
    eye = np.array([cx, cy - height * np.sin(tilt), height * np.cos(tilt)])
    target = np.array([cx, cy, 0.0])
    # Image up (−y) should point along +y of the arena.
    return CameraPose.look_at(eye, target, up=[0.0, 1.0, 0.0])


def corner_markers(
    codes: Sequence[int],
    bits: int,
    arena_size: tuple[float, float],
    diameter: float,
    height: float = 0.0,
) -> list[MarkerSpec]:
    """Markers printing ``codes`` at arena corners (0,0), (W,0), (W,H), (0,H), bit 0 along +x."""
    w, h = arena_size
    pos = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
    return [
        MarkerSpec(code, bits, diameter, np.array([x, y, height]))
        for code, (x, y) in zip(codes, pos, strict=True)
    ]


@dataclass(frozen=True)
class CropScene:
    """A marker rendered into a window of a bigger camera's frame (for fast tests).

    ``camera`` is the window's camera: the full camera's intrinsics and distortion with the
    principal point shifted by the window offset, so the window behaves exactly like that part
    of the full frame. World frame = camera frame.
    """

    image: UInt8Array
    camera: CameraModel
    spec: MarkerSpec
    centre_px: FloatArray
    """(2,) true projected centre in window pixels."""
    normal: FloatArray
    """(3,) true printed-face normal in the camera frame."""
    tilt_deg: float
    """Angle between the marker normal and the camera's optical axis."""


def random_crop_scene(
    rng: np.random.Generator,
    code: int,
    bits: int,
    *,
    full_camera: CameraModel | None = None,
    diameter: float = 0.12,
    distance: tuple[float, float] = (2.5, 3.5),
    max_tilt_deg: float = 30.0,
    yaw: float | None = None,
    options: RenderOptions | None = None,
    mirrored: bool = False,
    negative: bool = False,
    margin: float = 1.8,
) -> CropScene:
    """One marker at a random image position, distance, tilt and yaw, rendered in a window."""
    cam = full_camera or default_camera()
    u = rng.uniform(0.1, 0.9) * cam.width
    v = rng.uniform(0.1, 0.9) * cam.height
    ray = cam.pixel_rays(np.array([[u, v]]))[0]
    dist = rng.uniform(*distance)
    centre = ray * dist / ray[2]
    tilt = np.radians(rng.uniform(0.0, max_tilt_deg))
    axis_angle = rng.uniform(0, 2 * np.pi)
    yaw_v = rng.uniform(-np.pi, np.pi) if yaw is None else yaw
    # Marker frame: face normal towards the camera (−z of the camera), tilted, then yawed.
    base = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # x → x, normal → −z
    rot = base @ tilted_rotation(yaw_v, tilt, axis_angle)
    spec = MarkerSpec(code, bits, diameter, centre, rot, mirrored=mirrored, negative=negative)
    pose = CameraPose(np.eye(3), np.zeros(3))
    c_px = cam.project(centre[None, :])[0]
    f = float(cam.k[0, 0])
    half = int(np.ceil(margin * 0.5 * diameter * f / centre[2] * mf.CUT_RADIUS)) + 4
    x0, y0 = int(np.floor(c_px[0])) - half, int(np.floor(c_px[1])) - half
    k = cam.k.copy()
    k[0, 2] -= x0
    k[1, 2] -= y0
    win = CameraModel.create(k, cam.dist, 2 * half, 2 * half)
    img = render_scene(win, pose, [spec], options or RenderOptions(), rng)
    return CropScene(
        img,
        win,
        spec,
        win.project(centre[None, :])[0],
        rot[:, 2],
        float(np.degrees(np.arccos(np.clip(-rot[2, 2], -1, 1)))),
    )
