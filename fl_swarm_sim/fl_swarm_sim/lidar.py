"""A 2-D scanning lidar for many robots at once: one ``rayTestBatch`` per step, no per-beam loop.

Geometry split (why two sources of hits):

- Static solids (walls, boxes) live in a dedicated pybullet world of their own (DIRECT mode,
  ``physicsClientId`` on every call), one concave triangle mesh per arena. Bullet's ray test
  against a triangle BVH is exact and ~4x cheaper than against box shapes; robots are *not* in
  this world, so every ray starts at the sensor origin without hitting its own body.
- Other robots are vertical cylinders of the footprint radius, intersected analytically with the
  same rays in NumPy (an exact ray–circle test). Only robots that share an arena see each other.
  (Bullet would cast every one of the 1440 rays against the casting robot's own cylinder, whose
  bounding box contains the ray origin: that alone cost 3–4 ms a step here.)

Output follows REP 117: ``+inf`` where a beam hits nothing within ``range_max``, ``-inf`` where
the hit is closer than ``range_min`` (too close to measure; e.g. a robot touching a wall), else
the distance [m] from the sensor origin. Beam ``k`` points at ``angle_min + k * angle_increment``
counter-clockwise from the robot's forward axis (the LDS-01 convention: ``angle_min = 0``).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pybullet

from fl_swarm_sim.kinematics import BURGER_LIDAR_OFFSET_M
from fl_swarm_sim.layouts import Box

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_HIT_FRACTION = operator.itemgetter(2)  # rayTestBatch result: (body, link, fraction, pos, normal)


@dataclass(frozen=True)
class LidarConfig:
    """A planar 360° lidar: beam count, range limits, noise, and mounting on the base."""

    num_beams: int = 360
    """Beams per revolution, evenly spaced."""
    range_min: float = 0.12
    """Closer hits are reported as ``-inf`` [m]."""
    range_max: float = 3.5
    """Rays end here; no hit within it is reported as ``+inf`` [m]."""
    angle_min: float = 0.0
    """Direction of beam 0 relative to the robot's forward axis [rad], counter-clockwise."""
    noise_std: float = 0.0
    """Standard deviation of additive Gaussian range noise on hits [m]; 0 disables it."""
    offset: tuple[float, float, float] = BURGER_LIDAR_OFFSET_M
    """Sensor origin in the base frame [m] (x forward, y left, z up)."""

    def __post_init__(self) -> None:
        if self.num_beams < 1:
            raise ValueError(f"num_beams must be >= 1, got {self.num_beams}")
        if not 0.0 <= self.range_min < self.range_max or not math.isfinite(self.range_max):
            raise ValueError(
                f"need 0 <= range_min < range_max < inf, got {self.range_min}, {self.range_max}"
            )
        if not (self.noise_std >= 0.0 and math.isfinite(self.noise_std)):
            raise ValueError(f"noise_std must be a finite number >= 0, got {self.noise_std}")
        if self.offset[2] <= 0.0:
            raise ValueError(f"the sensor must be above the floor, got height {self.offset[2]}")

    @property
    def angle_increment(self) -> float:
        """Angle between neighbouring beams [rad]."""
        return 2.0 * math.pi / self.num_beams

    @property
    def angle_max(self) -> float:
        """Direction of the last beam [rad] (``angle_min + (num_beams - 1) * increment``)."""
        return self.angle_min + (self.num_beams - 1) * self.angle_increment

    def beam_angles(self) -> FloatArray:
        """(B,) beam directions [rad] relative to the robot's forward axis."""
        return self.angle_min + np.arange(self.num_beams, dtype=np.float64) * self.angle_increment


LDS_01 = LidarConfig(num_beams=360, range_min=0.12, range_max=3.5)
"""The Turtlebot3's ROBOTIS LDS-01 (what the paper's robots carry)."""
RPLIDAR_A2 = LidarConfig(num_beams=720, range_min=0.2, range_max=10.0)
"""Slamtec RPLidar A2 profile."""
PROFILES = {"lds_01": LDS_01, "rplidar_a2": RPLIDAR_A2}


def box_mesh(box: Box, height: float, origin: tuple[float, float]) -> tuple[FloatArray, list[int]]:
    """(8, 3) vertices [m] and 24 triangle indices of the sides of ``box`` standing on the floor,
    offset by ``origin`` (the arena's position in the world). Beams are horizontal, so they can
    never hit a top or bottom face; leaving those out makes each ray test ~5 % cheaper."""
    corners = box.corners() + np.asarray(origin)
    vertices = np.zeros((8, 3))
    vertices[:4, :2] = corners
    vertices[4:, :2] = corners
    vertices[4:, 2] = height
    # The four sides, wound outwards.
    faces: list[tuple[int, int, int]] = []
    for i in range(4):
        j = (i + 1) % 4
        faces += [(i, j, j + 4), (i, j + 4, i + 4)]
    return vertices, [k for face in faces for k in face]


class RayWorld:
    """A pybullet world holding only the static solids, one triangle mesh per arena."""

    def __init__(self, arenas: Sequence[tuple[Sequence[Box], float, tuple[float, float]]]) -> None:
        """``arenas``: per arena its solids, their height [m] and the arena's world origin [m]."""
        self.client = pybullet.connect(pybullet.DIRECT)
        self.body_ids: list[int] = []
        for solids, height, origin in arenas:
            if not solids:
                continue
            vertices: list[list[float]] = []
            indices: list[int] = []
            for box in solids:
                v, idx = box_mesh(box, height, origin)
                indices += [i + len(vertices) for i in idx]
                vertices += v.tolist()
            shape = pybullet.createCollisionShape(
                pybullet.GEOM_MESH, vertices=vertices, indices=indices, physicsClientId=self.client
            )
            self.body_ids.append(
                pybullet.createMultiBody(
                    0.0, shape, -1, [0.0, 0.0, 0.0], physicsClientId=self.client
                )
            )

    def cast(self, starts: FloatArray, ends: FloatArray) -> FloatArray:
        """(R,) hit fractions along the (R, 3) rays ``starts`` → ``ends``; 1.0 means no hit."""
        if not self.body_ids:
            return np.ones(len(starts))
        hits = pybullet.rayTestBatch(
            np.ascontiguousarray(starts), np.ascontiguousarray(ends), physicsClientId=self.client
        )
        return np.fromiter(map(_HIT_FRACTION, hits), dtype=np.float64, count=len(hits))

    def close(self) -> None:
        if self.client >= 0 and pybullet.isConnected(physicsClientId=self.client):
            pybullet.disconnect(physicsClientId=self.client)
        self.client = -1


def ray_circle_distances(
    origins: FloatArray,
    directions: FloatArray,
    centers: FloatArray,
    radius: float,
    visible: BoolArray,
) -> FloatArray:
    """(N, B) distance [m] along each beam to the nearest visible circle, ``inf`` if none.

    ``origins`` (N, 2) sensor positions, ``directions`` (N, B, 2) unit beam directions,
    ``centers`` (M, 2) circle centres, ``visible`` (N, M) whether robot n can see circle m.
    A sensor inside a circle (robots overlapping) reads 0.
    """
    n, b = directions.shape[:2]
    out = np.full((n, b), np.inf)
    if not visible.any():
        return out
    rel = centers[None, :, :] - origins[:, None, :]  # (N, M, 2)
    dist2 = np.einsum("nmk,nmk->nm", rel, rel)
    along = np.einsum("nbk,nmk->nmb", directions, rel)  # (N, M, B)
    disc = along**2 - (dist2 - radius**2)[:, :, None]
    near = along - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (near >= 0.0) & visible[:, :, None]
    inside = (dist2 < radius**2) & visible
    near = np.where(hit, near, np.inf)
    near = np.where(inside[:, :, None], 0.0, near)
    return np.asarray(near.min(axis=1))


class Lidar:
    """Scans of N robots from one ``rayTestBatch`` in a :class:`RayWorld`."""

    def __init__(self, config: LidarConfig, world: RayWorld) -> None:
        self.config = config
        self.world = world
        angles = config.beam_angles()
        self._cos, self._sin = np.cos(angles), np.sin(angles)
        self._rays = np.empty((2, 0, config.num_beams, 3))

    def _ray_buffer(self, num_robots: int) -> FloatArray:
        """(2, N, B, 3) ray starts and ends, reused from scan to scan (allocating and filling
        the constant z column cost as much as the arithmetic)."""
        if self._rays.shape[1] != num_robots:
            self._rays = np.empty((2, num_robots, self.config.num_beams, 3))
            self._rays[..., 2] = self.config.offset[2]
        return self._rays

    def sensor_origins(self, poses: FloatArray) -> FloatArray:
        """(N, 3) sensor positions [m] of robots at world ``poses`` (N, 3) ``[x, y, yaw]``."""
        ox, oy, oz = self.config.offset
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        out = np.empty((len(poses), 3))
        out[:, 0] = poses[:, 0] + c * ox - s * oy
        out[:, 1] = poses[:, 1] + s * ox + c * oy
        out[:, 2] = oz
        return out

    def true_distances(
        self,
        poses: FloatArray,
        robot_radius: float,
        visible: BoolArray,
    ) -> FloatArray:
        """(N, B) noise-free distances [m] from each sensor origin, ``inf`` beyond ``range_max``.

        ``poses`` (N, 3) world poses; ``visible`` (N, N) which robots see which (False on the
        diagonal: a robot never sees itself).
        """
        n, cfg = len(poses), self.config
        origins = self.sensor_origins(poses)
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        rays = self._ray_buffer(n)  # starts, ends; z is the sensor height throughout
        rays[0, :, :, 0] = origins[:, 0:1]
        rays[0, :, :, 1] = origins[:, 1:2]
        directions = rays[1, :, :, :2]  # filled with cos/sin(yaw + angle), then scaled in place
        np.subtract(c * self._cos, s * self._sin, out=directions[:, :, 0])
        np.add(s * self._cos, c * self._sin, out=directions[:, :, 1])
        unit = directions.copy() if visible.any() else directions
        directions *= cfg.range_max
        directions += origins[:, None, :2]
        starts, ends = rays.reshape(2, -1, 3)
        fraction = self.world.cast(starts, ends).reshape(n, cfg.num_beams)
        dist = np.where(fraction < 1.0, fraction * cfg.range_max, np.inf)
        if visible.any():
            to_robots = ray_circle_distances(
                origins[:, :2], unit, poses[:, :2], robot_radius, visible
            )
            dist = np.minimum(dist, to_robots)
        dist[dist > cfg.range_max] = np.inf
        return dist

    def to_ranges(
        self, distances: FloatArray, rng: np.random.Generator | None = None
    ) -> npt.NDArray[np.float32]:
        """(N, B) float32 ranges per REP 117 from true ``distances``, with noise if configured."""
        cfg = self.config
        out = distances.copy()
        finite = np.isfinite(out)
        if cfg.noise_std > 0.0:
            if rng is None:
                raise ValueError("a noisy lidar needs a random generator")
            out[finite] += rng.normal(0.0, cfg.noise_std, size=int(finite.sum()))
        out[finite & (out > cfg.range_max)] = np.inf
        out[finite & (out < cfg.range_min)] = -np.inf
        return out.astype(np.float32)
