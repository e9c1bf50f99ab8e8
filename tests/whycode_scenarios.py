"""Synthetic WhyCode arena scenes for the tests and benchmarks (pure; built on
:mod:`whycode_localiser.render`): a test helper, not part of the shipped package."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from whycode_localiser import marker_format as mf
from whycode_localiser.detector import UInt8Array
from whycode_localiser.geometry import CameraModel, FloatArray
from whycode_localiser.localiser import ArenaConfig
from whycode_localiser.render import (
    CameraPose,
    MarkerSpec,
    RenderOptions,
    corner_markers,
    default_camera,
    overhead_pose,
    project_marker_centre,
    render_scene,
    rotation_z,
)


@dataclass(frozen=True)
class RobotTruth:
    marker_id: int
    robot: int
    xyz: FloatArray
    yaw: float


@dataclass(frozen=True)
class ArenaScene:
    camera: CameraModel
    pose: CameraPose
    arena: ArenaConfig
    corners: list[MarkerSpec]
    robots: list[MarkerSpec]
    truth: list[RobotTruth]

    def render(self, options: RenderOptions, rng: np.random.Generator) -> UInt8Array:
        return render_scene(self.camera, self.pose, self.corners + self.robots, options, rng)


def arena_scene(
    rng: np.random.Generator,
    *,
    table: mf.CodeTable,
    n_robots: int = 6,
    arena_size: tuple[float, float] = (4.0, 3.0),
    camera_height: float = 3.6,
    tilt_deg: float = 10.0,
    diameter: float = 0.12,
    raised_height: float = 0.4,
    camera: CameraModel | None = None,
) -> ArenaScene:
    """Four corner markers (IDs 1–4) and ``n_robots`` robots (IDs 5…), every other one raised."""
    cam = camera or default_camera()
    pose = overhead_pose(arena_size, camera_height, tilt_deg)
    corners = corner_markers(
        [table.code_for_id(i) for i in (1, 2, 3, 4)], table.bits, arena_size, diameter
    )
    robots: list[MarkerSpec] = []
    truth: list[RobotTruth] = []
    placed: list[FloatArray] = []
    heights: dict[int, float] = {}
    while len(robots) < n_robots:
        xy = np.array(
            [rng.uniform(0.3, arena_size[0] - 0.3), rng.uniform(0.3, arena_size[1] - 0.3)]
        )
        if any(np.linalg.norm(xy - p) < 3 * diameter for p in placed):
            continue
        k = len(robots)
        marker_id = 5 + k
        z = raised_height if k % 2 else 0.0
        yaw = float(rng.uniform(-np.pi, np.pi))
        pos = np.array([xy[0], xy[1], z])
        robots.append(
            MarkerSpec(table.code_for_id(marker_id), table.bits, diameter, pos, rotation_z(yaw))
        )
        truth.append(RobotTruth(marker_id, k, pos, yaw))
        heights[marker_id] = z
        placed.append(xy)
    arena = ArenaConfig(
        size=arena_size, robots={t.marker_id: t.robot for t in truth}, heights=heights
    )
    return ArenaScene(cam, pose, arena, corners, robots, truth)


@dataclass(frozen=True)
class SoakFrame:
    image: UInt8Array
    camera: CameraModel
    ids: list[int]
    centres_px: list[FloatArray]


def soak_sequence(
    rng: np.random.Generator,
    table: mf.CodeTable,
    frames: int = 5,
    size: tuple[int, int] = (320, 240),
) -> Iterator[SoakFrame]:
    """A small camera watching 1–3 random markers drift for ``frames`` frames, with hard
    imaging (blur, noise, gradient, clutter, tilt up to 30°, random distractor rings)."""
    w, h = size
    cam = default_camera(w, h, hfov_deg=float(rng.uniform(40, 60)))
    height = float(rng.uniform(1.2, 2.0))
    pose = CameraPose.look_at([0.0, 0.0, height], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    n = int(rng.integers(1, 4))
    ids = [int(i) for i in rng.choice(np.arange(1, table.num_ids + 1), size=n, replace=False)]
    half_w = height * np.tan(np.radians(20))
    starts = rng.uniform(-0.6 * half_w, 0.6 * half_w, size=(n, 2)) * np.array([1, h / w])
    vel = rng.uniform(-0.01, 0.01, size=(n, 2))
    yaws = rng.uniform(-np.pi, np.pi, n)
    tilts = np.radians(rng.uniform(0, 30, n))
    axes = rng.uniform(0, 2 * np.pi, n)
    diameter = float(rng.uniform(0.10, 0.14))  # 17–50 px across
    opts = RenderOptions(
        blur_sigma=float(rng.uniform(0.3, 1.2)),
        noise_sigma=float(rng.uniform(1, 5)),
        gradient=float(rng.uniform(0, 0.5)),
        gradient_angle=float(rng.uniform(0, 6.3)),
        clutter=int(rng.integers(0, 15)),
        supersample=3,
    )
    from whycode_localiser.render import tilted_rotation

    for f in range(frames):
        specs = []
        for i in range(n):
            xy = starts[i] + f * vel[i]
            yaw = yaws[i] + 0.02 * f
            specs.append(
                MarkerSpec(
                    table.code_for_id(ids[i]),
                    table.bits,
                    diameter,
                    np.array([xy[0], xy[1], 0.0]),
                    tilted_rotation(yaw, tilts[i], axes[i]),
                )
            )
        img = render_scene(cam, pose, specs, opts, rng)
        yield SoakFrame(img, cam, ids, [project_marker_centre(cam, pose, s) for s in specs])
