"""The arena's overhead camera in simulation: what the WhyCode localiser sees on hardware (pure).

A 1920 × 1080 webcam (:func:`whycode_localiser.render.default_camera`: 80° horizontal field of
view, mild barrel distortion) looks straight down on a one-room layout from the lowest height at
which the four corner markers' paper stays ``margin_px`` inside the frame. Markers are
WhyCode-compatible, with the localiser's default IDs: corners
:data:`~whycode_localiser.localiser.DEFAULT_CORNER_IDS` at (0,0), (W,0), (W,H), (0,H) on the
floor, robot ``i`` carrying :data:`~whycode_localiser.localiser.DEFAULT_ROBOT_MARKER_IDS` ``[i]``
on its top plate (:data:`ROBOT_MARKER_HEIGHT_M` above the floor, centred, bit 0 along its
heading, so the localiser's marker yaw is the robot's yaw). Box tops are drawn as grey
polygons (distractors, never occluders: a marker is always drawn over them).

Lighting: a fixed gradient and vignetting, a per-frame global flicker, Gaussian blur and
sensor noise. The frame is not re-rendered from scratch each time (~100 ms at 1080p): the
static part (floor, boxes, corners, lighting, blur) is rendered once, and a frame redraws only
the robots' marker windows (blurred within the window, which equals blurring the whole frame
there) and adds a window of a pre-drawn noise field at a random offset (spatially white noise
per frame; frames share the field, shifted).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from fl_swarm_sim.kinematics import BURGER_HEIGHT_M
from fl_swarm_sim.layouts import Layout
from whycode_localiser import marker_format as mf
from whycode_localiser.detector import DetectorConfig, MarkerDetector
from whycode_localiser.geometry import CameraModel
from whycode_localiser.localiser import DEFAULT_CORNER_IDS, DEFAULT_ROBOT_MARKER_IDS
from whycode_localiser.render import (
    CameraPose,
    MarkerSpec,
    RenderOptions,
    corner_markers,
    default_camera,
    draw_marker,
    illumination,
    marker_bbox,
    overhead_pose,
    render_reflectance,
    rotation_z,
)

FloatArray = npt.NDArray[np.float64]
UInt8Array = npt.NDArray[np.uint8]

ROBOT_MARKER_HEIGHT_M = BURGER_HEIGHT_M
"""Height of a robot's marker above the floor [m]: on the Burger's top (give the localiser
``default_height`` = this)."""
MAX_CAMERA_ROBOTS = len(DEFAULT_ROBOT_MARKER_IDS)
"""Robots the camera can tell apart with the localiser's default marker IDs."""
CAMERA_FRAME = "overhead_camera"
"""frame_id of the camera's Image and CameraInfo."""
_BOX_TOP_REFLECTANCE = 0.3
_NOISE_PAD_PX = 64


@dataclass(frozen=True)
class CameraSimConfig:
    """How the simulated overhead camera is built; defaults follow the localiser's."""

    width: int = 1920
    """Image width [px]."""
    height: int = 1080
    """Image height [px]."""
    hfov_deg: float = 80.0
    """Horizontal field of view [deg]."""
    margin_px: float = 40.0
    """The corner markers' paper stays this far inside the frame [px] (fixes the height)."""
    marker_diameter: float = DetectorConfig().marker_diameter
    """Outer black disc of every marker [m]."""
    noise_sigma: float = 2.0
    """Sensor noise, standard deviation [grey levels]."""
    flicker: float = 0.02
    """Per-frame global illumination change, relative standard deviation."""
    gradient: float = 0.3
    """Peak-to-peak illumination change across the frame (0.3 = ±15 %)."""
    vignetting: float = 0.2
    """Illumination loss at the frame corners."""
    blur_sigma: float = 0.6
    """Gaussian blur [px] (defocus)."""
    supersample: int = 2
    """Sub-pixel samples per axis when drawing markers (each sample costs an undistortion:
    most of a frame's time)."""
    seed: int = 0
    """Seeds noise and flicker."""

    def __post_init__(self) -> None:
        for name in ("width", "height", "supersample"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise ValueError(f"hfov_deg must be within [10, 150], got {self.hfov_deg}")
        for name in ("margin_px", "noise_sigma", "flicker", "gradient", "vignetting", "blur_sigma"):
            value = getattr(self, name)
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")

    def render_options(self) -> RenderOptions:
        return RenderOptions(
            supersample=self.supersample,
            gradient=self.gradient,
            gradient_angle=0.6,
            vignetting=self.vignetting,
            blur_sigma=self.blur_sigma,
            noise_sigma=self.noise_sigma,
        )


def fit_camera_height(
    camera: CameraModel, arena_size: tuple[float, float], paper_radius: float, margin_px: float
) -> float:
    """Lowest height [m] of a straight-down camera over the arena centre at which a disc of
    ``paper_radius`` [m] around every corner lies ``margin_px`` inside the frame."""
    w, h = arena_size
    th = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    ring = paper_radius * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    corners = np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]])
    points = (corners[:, None, :] + ring[None, :, :]).reshape(-1, 3)

    def fits(height: float) -> bool:
        pose = overhead_pose(arena_size, height)
        px = camera.project(points @ pose.r.T + pose.t)
        inside_x = (px[:, 0] >= margin_px) & (px[:, 0] <= camera.width - 1 - margin_px)
        inside_y = (px[:, 1] >= margin_px) & (px[:, 1] <= camera.height - 1 - margin_px)
        return bool(np.all(inside_x & inside_y))

    low, high = 0.1, 100.0
    if not fits(high):
        raise ValueError(f"a {w} x {h} m arena does not fit the frame even from {high} m")
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if fits(mid) else (mid, high)
    return high


class OverheadCamera:
    """Renders mono8 frames of one arena's robots; see the module docstring."""

    def __init__(self, layout: Layout, config: CameraSimConfig | None = None) -> None:
        if len(layout.arenas) != 1:
            raise ValueError(
                f"the overhead camera watches one shared arena; layout {layout.name!r} has "
                f"{len(layout.arenas)}"
            )
        self.config = cfg = config or CameraSimConfig()
        arena = layout.arenas[0]
        self.arena_size = (float(arena.size[0]), float(arena.size[1]))
        self.model = default_camera(cfg.width, cfg.height, cfg.hfov_deg)
        paper_radius = 0.5 * cfg.marker_diameter * mf.CUT_RADIUS
        self.camera_height = fit_camera_height(
            self.model, self.arena_size, paper_radius, cfg.margin_px
        )
        self.pose: CameraPose = overhead_pose(self.arena_size, self.camera_height)
        detector = DetectorConfig(marker_diameter=cfg.marker_diameter)
        self._table = MarkerDetector(detector).table
        self._bits = detector.bits
        self._options = cfg.render_options()
        self._rng = np.random.default_rng(cfg.seed)
        corners = corner_markers(
            [self._table.code_for_id(i) for i in DEFAULT_CORNER_IDS],
            self._bits,
            self.arena_size,
            cfg.marker_diameter,
        )
        self._reflectance = render_reflectance(self.model, self.pose, [], self._options)
        self._draw_boxes(layout)
        for spec in corners:
            draw_marker(self._reflectance, self.model, self.pose, spec, self._options)
        self._illumination = illumination(self.model, self._options)
        lit = self._lit(self._reflectance, self._illumination)
        self._static = lit.astype(np.float32)
        self._frame = np.empty_like(self._static)
        # +0.5: converting a non-negative float to uint8 truncates, so this rounds.
        noise = self._rng.standard_normal(
            (cfg.height + _NOISE_PAD_PX, cfg.width + _NOISE_PAD_PX), dtype=np.float32
        )
        self._noise = noise * np.float32(cfg.noise_sigma) + np.float32(0.5)
        self._reach = math.ceil(3.0 * cfg.blur_sigma) if cfg.blur_sigma > 0 else 0

    @property
    def camera_matrix(self) -> FloatArray:
        """(3, 3) intrinsics K [px] (CameraInfo ``k``)."""
        return np.asarray(self.model.k, dtype=np.float64)

    @property
    def dist_coeffs(self) -> FloatArray:
        """(5,) plumb_bob distortion k1, k2, p1, p2, k3 (CameraInfo ``d``)."""
        return np.asarray(self.model.dist, dtype=np.float64).reshape(-1)

    def robot_markers(self, poses: npt.ArrayLike) -> list[MarkerSpec]:
        """Markers of robots with (N, 3) ``[x m, y m, yaw rad]`` arena poses (robot i: ID
        ``DEFAULT_ROBOT_MARKER_IDS[i]``)."""
        arr = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if len(arr) > MAX_CAMERA_ROBOTS:
            raise ValueError(
                f"{len(arr)} robots but only {MAX_CAMERA_ROBOTS} marker IDs "
                f"({DEFAULT_ROBOT_MARKER_IDS})"
            )
        return [
            MarkerSpec(
                self._table.code_for_id(DEFAULT_ROBOT_MARKER_IDS[i]),
                self._bits,
                self.config.marker_diameter,
                np.array([x, y, ROBOT_MARKER_HEIGHT_M]),
                rotation_z(float(yaw)),
            )
            for i, (x, y, yaw) in enumerate(arr)
        ]

    def render(self, poses: npt.ArrayLike) -> UInt8Array:
        """(H, W) mono8 frame with the robots at (N, 3) ``poses``; a new noise draw each call."""
        cfg = self.config
        gain = np.float32(1.0 + cfg.flicker * self._rng.standard_normal())
        frame = np.multiply(self._static, gain, out=self._frame)
        for spec in self.robot_markers(poses):
            self._redraw(frame, spec, gain)
        dy, dx = (int(v) for v in self._rng.integers(0, _NOISE_PAD_PX, size=2))
        frame += self._noise[dy : dy + cfg.height, dx : dx + cfg.width]
        np.clip(frame, 0.0, 255.0, out=frame)
        return frame.astype(np.uint8)

    def render_full(self, poses: npt.ArrayLike) -> UInt8Array:
        """The same scene without noise or flicker, rendered whole (the reference :meth:`render`
        is tested against; ~5× slower)."""
        refl = self._reflectance.copy()
        for spec in self.robot_markers(poses):
            draw_marker(refl, self.model, self.pose, spec, self._options)
        return np.clip(np.rint(self._lit(refl, self._illumination)), 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------ helpers
    def _lit(self, reflectance: FloatArray, illum: FloatArray) -> FloatArray:
        img = reflectance * illum * self._options.exposure
        if self._options.blur_sigma > 0:
            img = np.asarray(
                cv2.GaussianBlur(img, (0, 0), self._options.blur_sigma), dtype=np.float64
            )
        return np.asarray(img, dtype=np.float64)

    def _redraw(self, frame: npt.NDArray[np.float32], spec: MarkerSpec, gain: np.float32) -> None:
        bbox = marker_bbox(self.model, self.pose, spec)
        if bbox is None:
            return
        h, w = frame.shape
        r = self._reach
        # Written back: the marker plus the blur's reach; rendered: another reach around it,
        # so the blur sees the same neighbourhood as on the whole frame.
        out = (max(bbox[0] - r, 0), max(bbox[1] - r, 0), min(bbox[2] + r, w), min(bbox[3] + r, h))
        win = (max(out[0] - r, 0), max(out[1] - r, 0), min(out[2] + r, w), min(out[3] + r, h))
        refl = self._reflectance[win[1] : win[3], win[0] : win[2]].copy()
        draw_marker(refl, self.model, self.pose, spec, self._options, offset=(win[0], win[1]))
        lit = refl * self._illumination[win[1] : win[3], win[0] : win[2]] * self._options.exposure
        if self._options.blur_sigma > 0:
            lit = np.asarray(cv2.GaussianBlur(lit, (0, 0), self._options.blur_sigma))
        inner = lit[out[1] - win[1] : out[3] - win[1], out[0] - win[0] : out[2] - win[0]]
        frame[out[1] : out[3], out[0] : out[2]] = inner * gain

    def _draw_boxes(self, layout: Layout) -> None:
        arena = layout.arenas[0]
        top = arena.obstacle_height
        for box in arena.obstacles:
            xy = box.corners()
            pts = np.column_stack([xy, np.full(len(xy), top)])
            px = self.model.project(pts @ self.pose.r.T + self.pose.t)
            cv2.fillPoly(
                self._reflectance,
                [np.round(px).astype(np.int32).reshape(-1, 1, 2)],
                _BOX_TOP_REFLECTANCE,
                cv2.LINE_AA,
            )


def frame_steps(control_rate_hz: float, camera_rate_hz: float) -> int:
    """Control steps per camera frame; raises ValueError unless it is a whole number >= 1."""
    if not (camera_rate_hz > 0.0 and math.isfinite(camera_rate_hz)):
        raise ValueError(f"camera_rate_hz must be a finite number > 0, got {camera_rate_hz}")
    ratio = control_rate_hz / camera_rate_hz
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(
            f"camera_rate_hz ({camera_rate_hz}) must divide control_rate_hz ({control_rate_hz})"
        )
    return round(ratio)


def pose_errors(
    estimated: Sequence[tuple[float, float, float]], truth: Sequence[tuple[float, float, float]]
) -> tuple[FloatArray, FloatArray]:
    """Position errors [m] and absolute yaw errors [rad] of matched ``(x, y, yaw)`` pairs."""
    est = np.asarray(estimated, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    position = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
    yaw = np.abs((est[:, 2] - ref[:, 2] + np.pi) % (2.0 * np.pi) - np.pi)
    return position, yaw
