"""From camera frames to robot poses in the arena frame (pure: detector + tracker + arena).

The arena frame (x, y on the floor, z up, origin at the first corner) is fixed by four corner
markers at known arena positions: their centres (averaged over ``calibration_frames``) give the
camera pose by planar PnP (IPPE, then Levenberg-Marquardt), refined by re-deriving each corner's
true projected centre from the estimated floor normal. A robot marker at height ``h`` is then
located by intersecting its centre's camera ray with the plane z = h (a floor homography alone
would be off by h·tan(view angle)), and its yaw comes from the code ring read on that plane.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.planar import yaw_to_quaternion
from whycode_localiser import marker_format as mf
from whycode_localiser.detector import DetectorConfig, MarkerDetector, UInt8Array
from whycode_localiser.geometry import CameraModel, FloatArray, pole_direction, ray_plane
from whycode_localiser.tracker import MarkerTracker, Track, TrackerConfig

_MIN_CORNER_SPREAD_PX = 20.0

DEFAULT_CORNER_IDS = (1, 2, 3, 4)
"""Marker IDs at the arena corners (0,0), (W,0), (W,H), (0,H)."""
DEFAULT_ROBOT_MARKER_IDS = (5, 6, 7, 8, 9, 10)
"""Marker ID carried by robot 0, 1, …: the localiser node's default mapping (and the sim's)."""
MIRROR_PAIR_POLICIES = ("warn", "reject", "allow")


@dataclass(frozen=True)
class ArenaConfig:
    """Arena geometry and the marker → robot mapping."""

    size: tuple[float, float] = (4.0, 3.0)
    """Arena extent along x and y [m]; corners at (0,0), (W,0), (W,H), (0,H)."""
    corner_ids: tuple[int, int, int, int] = DEFAULT_CORNER_IDS
    """Marker IDs at (0,0), (W,0), (W,H), (0,H), in that order."""
    corner_height: float = 0.0
    """Height of the corner markers above the floor [m]."""
    default_height: float = 0.0
    """Height of any other marker whose ID has no entry in ``heights`` [m]."""
    heights: Mapping[int, float] = field(default_factory=dict)
    """Per-ID marker height above the floor [m]."""
    robots: Mapping[int, int] = field(default_factory=dict)
    """Marker ID → robot index (published as /robot_<index>/pose)."""
    calibration_frames: int = 5
    """Frames of corner centres averaged for one calibration."""
    max_residual_px: float = 1.5
    """Corner reprojection RMS above which the calibration is reported as suspect [px]."""
    mirror_pairs: str = "warn"
    """Corner/robot IDs of which one's mirrored print reads as the other (see
    :func:`~whycode_localiser.marker_format.mirror_conflicts`): ``"warn"`` (listed in
    :attr:`Localiser.mirror_conflicts`), ``"reject"`` (``ValueError``) or ``"allow"``."""

    def __post_init__(self) -> None:
        problems = []
        if self.mirror_pairs not in MIRROR_PAIR_POLICIES:
            problems.append(
                f"mirror_pairs must be one of {MIRROR_PAIR_POLICIES}, got {self.mirror_pairs!r}"
            )
        if len(self.size) != 2 or not all(s > 0 and math.isfinite(s) for s in self.size):
            problems.append(f"arena size must be two positive lengths [m], got {self.size}")
        if len(self.corner_ids) != 4 or len(set(self.corner_ids)) != 4:
            problems.append(f"corner_ids must be 4 distinct IDs, got {self.corner_ids}")
        if any(i < 1 for i in self.corner_ids):
            problems.append(f"corner IDs must be >= 1, got {self.corner_ids}")
        clash = set(self.robots) & set(self.corner_ids)
        if clash:
            problems.append(f"marker IDs {sorted(clash)} are both corners and robots")
        if any(i < 1 for i in self.robots):
            problems.append(f"robot marker IDs must be >= 1, got {sorted(self.robots)}")
        if len(set(self.robots.values())) != len(self.robots):
            problems.append(f"two markers map to one robot: {dict(self.robots)}")
        if any(r < 0 for r in self.robots.values()):
            problems.append("robot indices must be >= 0")
        if any(not math.isfinite(h) or abs(h) > 10 for h in self.heights.values()):
            problems.append(f"marker heights must be finite and within ±10 m: {self.heights}")
        if self.calibration_frames < 1:
            problems.append(f"calibration_frames must be >= 1, got {self.calibration_frames}")
        if not self.max_residual_px > 0:
            problems.append(f"max_residual_px must be > 0, got {self.max_residual_px}")
        if problems:
            raise ValueError("invalid arena config: " + "; ".join(problems))

    def corner_positions(self) -> FloatArray:
        """(4, 3) arena coordinates of the corner marker centres [m]."""
        w, h = self.size
        z = self.corner_height
        return np.array([[0, 0, z], [w, 0, z], [w, h, z], [0, h, z]], dtype=np.float64)

    def height_of(self, marker_id: int) -> float:
        if marker_id in self.corner_ids:
            return self.corner_height
        return float(self.heights.get(marker_id, self.default_height))


@dataclass(frozen=True)
class ArenaCalibration:
    """Arena → camera transform ``X_cam = r @ X_arena + t`` and its quality."""

    r: FloatArray
    t: FloatArray
    residual_px: float

    @property
    def camera_centre(self) -> FloatArray:
        return np.asarray(-self.r.T @ self.t, dtype=np.float64)

    @property
    def floor_normal_cam(self) -> FloatArray:
        """Arena +z in the camera frame (points towards the camera)."""
        return np.asarray(self.r[:, 2], dtype=np.float64)


def _pnp(
    obj: FloatArray, img: FloatArray, camera: CameraModel
) -> tuple[FloatArray, FloatArray] | None:
    ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        obj, img.reshape(-1, 1, 2), camera.k, camera.dist, flags=cv2.SOLVEPNP_IPPE
    )
    if not ok or not len(rvecs):
        return None
    rvec, tvec = rvecs[0], tvecs[0]
    rvec, tvec = cv2.solvePnPRefineLM(obj, img.reshape(-1, 1, 2), camera.k, camera.dist, rvec, tvec)
    r, _ = cv2.Rodrigues(rvec)
    return np.asarray(r, dtype=np.float64), np.asarray(tvec, dtype=np.float64).reshape(3)


def calibrate_arena(
    corner_conics: Sequence[FloatArray],
    corner_centres_px: Sequence[FloatArray],
    camera: CameraModel,
    arena: ArenaConfig,
    iterations: int = 3,
) -> ArenaCalibration | None:
    """Camera pose from the four corners' edge conics (normalised) and first-guess centres."""
    obj = arena.corner_positions()
    img = np.asarray(corner_centres_px, dtype=np.float64).reshape(4, 2)
    spread = np.ptp(img, axis=0)
    if spread.min() < _MIN_CORNER_SPREAD_PX:
        return None
    sol = _pnp(obj, img, camera)
    if sol is None:
        return None
    r, t = sol
    for _ in range(iterations):
        normal = r[:, 2]
        rays = np.array([pole_direction(q, normal) for q in corner_conics])
        img = camera.project_directions(rays)
        sol = _pnp(obj, img, camera)
        if sol is None:
            return None
        r, t = sol
    proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(r)[0], t, camera.k, camera.dist)
    residual = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    if float((r @ obj.mean(axis=0) + t)[2]) <= 0:
        return None
    return ArenaCalibration(r, t, residual)


@dataclass
class MarkerObservation:
    """One tracked marker in one frame."""

    track_id: int
    marker_id: int
    """Confirmed ID, or 0 while unconfirmed / in disagreement (never a guessed ID)."""
    centre_px: FloatArray
    quality: float
    arena_xyz: FloatArray | None = None
    yaw: float | None = None
    """Arena yaw [rad] of the marker's bit-0 direction."""
    robot: int | None = None


@dataclass
class FrameResult:
    stamp: float
    observations: list[MarkerObservation]
    robot_poses: dict[int, tuple[float, float, float, float]]
    """robot index → (x, y, z, yaw) in the arena frame."""
    calibrated: bool
    residual_px: float | None
    residual_warning: bool
    searched: bool
    lost_tracks: int
    unconfirmed: int
    processing_s: float

    def to_json(self) -> str:
        """The per-frame summary published on the detections topic (documented in README)."""
        return json.dumps(
            {
                "stamp": self.stamp,
                "calibrated": self.calibrated,
                "residual_px": self.residual_px,
                "residual_warning": self.residual_warning,
                "searched": self.searched,
                "lost_tracks": self.lost_tracks,
                "unconfirmed": self.unconfirmed,
                "processing_ms": round(1000 * self.processing_s, 3),
                "markers": [
                    {
                        "id": o.marker_id,
                        "track": o.track_id,
                        "u": round(float(o.centre_px[0]), 3),
                        "v": round(float(o.centre_px[1]), 3),
                        "quality": round(o.quality, 3),
                        "x": None if o.arena_xyz is None else round(float(o.arena_xyz[0]), 4),
                        "y": None if o.arena_xyz is None else round(float(o.arena_xyz[1]), 4),
                        "z": None if o.arena_xyz is None else round(float(o.arena_xyz[2]), 4),
                        "yaw": None if o.yaw is None else round(o.yaw, 5),
                        "robot": o.robot,
                    }
                    for o in self.observations
                ],
            }
        )


def _pairs_text(pairs: Sequence[tuple[int, int]]) -> str:
    return ", ".join(f"{a}↔{b}" for a, b in pairs)


@dataclass(frozen=True)
class FrameTransform:
    """One parent → child transform (framework-free ``geometry_msgs/TransformStamped``)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    """Child origin in the parent frame [m]."""
    rotation: tuple[float, float, float, float]
    """Unit quaternion (x, y, z, w) of the child's axes in the parent frame."""


def robot_transforms(
    robot_poses: Mapping[int, tuple[float, float, float, float]],
) -> list[FrameTransform]:
    """Arena → ``robot_<i>/whycode_marker`` for each ``robot: (x, y, z, yaw)`` pose, robot order.

    The child is the marker (at its height ``z``), yawed about the arena's z axis; a robot's
    ``base_link`` sits below it by a mounting offset only its description knows."""
    out = []
    for robot in sorted(robot_poses):
        x, y, z, yaw = robot_poses[robot]
        out.append(
            FrameTransform(
                parent=topics.ARENA_FRAME,
                child=f"{topics.ROBOT_NAMESPACE_PREFIX}{robot}/{topics.MARKER_FRAME}",
                translation=(float(x), float(y), float(z)),
                rotation=yaw_to_quaternion(yaw),
            )
        )
    return out


class Localiser:
    """Detector + tracker + arena calibration: frames in, robot poses out."""

    def __init__(
        self,
        detector_config: DetectorConfig | None = None,
        tracker_config: TrackerConfig | None = None,
        arena: ArenaConfig | None = None,
    ) -> None:
        self.arena = arena or ArenaConfig()
        self.detector = MarkerDetector(detector_config)
        n_ids = self.detector.table.num_ids
        bad = [i for i in (*self.arena.corner_ids, *self.arena.robots) if i > n_ids]
        if bad:
            raise ValueError(
                f"marker IDs {bad} do not exist: {self.detector.config.bits} bits with hamming "
                f"{self.detector.config.hamming} give IDs 1..{n_ids}"
            )
        self.mirror_conflicts = mf.mirror_conflicts(
            self.detector.table, (*self.arena.corner_ids, *self.arena.robots)
        )
        """Pairs of configured IDs that a mirrored print of one would make read as the other."""
        if self.mirror_conflicts and self.arena.mirror_pairs == "reject":
            raise ValueError(
                f"marker IDs {_pairs_text(self.mirror_conflicts)} are mirror images of each other"
                f" ({self.detector.config.bits} bits, hamming {self.detector.config.hamming}, "
                f"correction {'on' if self.detector.config.correct_errors else 'off'}): a "
                "mirrored print of one reads as the other; use other IDs"
            )
        self.tracker = MarkerTracker(self.detector, tracker_config)
        self.calibration: ArenaCalibration | None = None
        self._corner_samples: dict[int, list[tuple[FloatArray, FloatArray]]] = {}
        self._live_residual: float | None = None

    def request_recalibration(self) -> None:
        """Forget the arena pose; the next frames with all four corners calibrate again."""
        self.calibration = None
        self._corner_samples = {}
        self._live_residual = None

    def _collect_corners(self, tracks: Sequence[Track], camera: CameraModel) -> None:
        for tr in tracks:
            if tr.publishable and tr.confirmed_id in self.arena.corner_ids:
                assert tr.detection is not None
                self._corner_samples.setdefault(tr.confirmed_id, []).append(
                    (tr.detection.conic, tr.detection.centre_px)
                )
        n = self.arena.calibration_frames
        if all(len(self._corner_samples.get(i, [])) >= n for i in self.arena.corner_ids):
            conics, centres = [], []
            for i in self.arena.corner_ids:
                samples = self._corner_samples[i][-n:]
                q = np.mean([s[0] / np.sign(s[0][2, 2] or 1.0) for s in samples], axis=0)
                conics.append(q)
                centres.append(np.mean([s[1] for s in samples], axis=0))
            self.calibration = calibrate_arena(conics, centres, camera, self.arena)
            self._corner_samples = {}

    def _corner_residual(self, tracks: Sequence[Track], camera: CameraModel) -> float | None:
        cal = self.calibration
        assert cal is not None
        obj = self.arena.corner_positions()
        errs = []
        for tr in tracks:
            if tr.publishable and tr.confirmed_id in self.arena.corner_ids:
                assert tr.detection is not None
                k = self.arena.corner_ids.index(tr.confirmed_id)
                proj = camera.project((cal.r @ obj[k] + cal.t)[None, :])[0]
                errs.append(float(np.hypot(*(proj - tr.detection.centre_px))))
        return float(np.sqrt(np.mean(np.square(errs)))) if errs else None

    def process(self, gray: UInt8Array, camera: CameraModel, stamp: float = 0.0) -> FrameResult:
        t0 = time.perf_counter()
        cal = self.calibration
        prior = cal.floor_normal_cam if cal is not None else None
        frame = self.tracker.process(gray, camera, prior)
        if cal is None:
            self._collect_corners(frame.tracks, camera)
        else:
            res = self._corner_residual(frame.tracks, camera)
            if res is not None:
                prev = self._live_residual
                self._live_residual = res if prev is None else 0.9 * prev + 0.1 * res
        cal = self.calibration
        observations: list[MarkerObservation] = []
        poses: dict[int, tuple[float, float, float, float]] = {}
        unconfirmed = 0
        for tr in frame.tracks:
            d = tr.detection
            if d is None:
                continue
            if not tr.publishable:
                unconfirmed += 1
                observations.append(MarkerObservation(tr.track_id, 0, d.centre_px, d.quality))
                continue
            obs = MarkerObservation(tr.track_id, tr.confirmed_id, d.centre_px, d.quality)
            obs.robot = self.arena.robots.get(tr.confirmed_id)
            if cal is not None and tr.detection is not None:
                h = self.arena.height_of(tr.confirmed_id)
                ray_cam = pole_direction(d.conic, cal.floor_normal_cam)
                p = ray_plane(cal.camera_centre, cal.r.T @ ray_cam, np.array([0.0, 0.0, 1.0]), h)
                if p is not None:
                    obs.arena_xyz = p
                    if d.has_yaw:
                        xa = cal.r.T @ d.rotation[:, 0]
                        obs.yaw = math.atan2(float(xa[1]), float(xa[0]))
                if obs.robot is not None and obs.arena_xyz is not None and obs.yaw is not None:
                    x, y, z = (float(v) for v in obs.arena_xyz)
                    poses[obs.robot] = (x, y, z, obs.yaw)
            observations.append(obs)
        live = self._live_residual
        residual = cal.residual_px if cal is not None else None
        worst = max(v for v in (residual, live) if v is not None) if cal is not None else None
        return FrameResult(
            stamp=stamp,
            observations=observations,
            robot_poses=poses,
            calibrated=cal is not None,
            residual_px=None if worst is None else float(worst),
            residual_warning=worst is not None and worst > self.arena.max_residual_px,
            searched=frame.searched,
            lost_tracks=frame.lost,
            unconfirmed=unconfirmed,
            processing_s=time.perf_counter() - t0,
        )
