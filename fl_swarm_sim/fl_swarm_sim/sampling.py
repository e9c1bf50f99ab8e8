"""Random start and goal placement that never puts a robot or a goal inside an obstacle.

Pure NumPy geometry on the layout's boxes: a point is *clear* when its distance to every box and
to the perimeter is at least the clearance (robot radius + margin), and a start is also at least
two radii plus the margin away from every other robot in the same arena.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from fl_swarm_sim.layouts import ArenaSpec, Box

FloatArray = npt.NDArray[np.float64]
MAX_ATTEMPTS = 10_000


class PlacementError(RuntimeError):
    """No clear start or goal could be found: the arena is too cramped for the clearances."""


def distance_to_box(points: FloatArray, box: Box) -> FloatArray:
    """(P,) Euclidean distance [m] from (P, 2) points to ``box`` (0 inside it)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    rel = np.atleast_2d(points) - np.asarray(box.center)
    local_x = np.abs(rel[:, 0] * c + rel[:, 1] * s) - box.size[0] / 2.0
    local_y = np.abs(-rel[:, 0] * s + rel[:, 1] * c) - box.size[1] / 2.0
    return np.asarray(np.hypot(np.maximum(local_x, 0.0), np.maximum(local_y, 0.0)))


def clearance_to_solids(points: FloatArray, spec: ArenaSpec) -> FloatArray:
    """(P,) distance [m] from (P, 2) arena-frame points to the nearest wall or obstacle."""
    pts = np.atleast_2d(points)
    to_walls = np.minimum.reduce(
        [pts[:, 0], pts[:, 1], spec.size[0] - pts[:, 0], spec.size[1] - pts[:, 1]]
    )
    out = np.maximum(to_walls, 0.0)
    for box in spec.obstacles:
        out = np.minimum(out, distance_to_box(pts, box))
    return np.asarray(out)


def sample_clear_point(
    spec: ArenaSpec,
    rng: np.random.Generator,
    clearance: float,
    avoid: Sequence[tuple[float, float]] = (),
    avoid_distance: float = 0.0,
    far_from: tuple[float, float] | None = None,
    min_distance: float = 0.0,
    max_distance: float = math.inf,
) -> tuple[float, float]:
    """A uniformly random point ``clearance`` [m] clear of every solid of ``spec``.

    It is also at least ``avoid_distance`` from each point of ``avoid`` (other robots) and at
    least ``min_distance`` and at most ``max_distance`` from ``far_from`` (the start, when
    sampling a goal). Raises :class:`PlacementError` after :data:`MAX_ATTEMPTS` rejections.
    """
    if max_distance < min_distance:
        raise PlacementError(
            f"max_distance {max_distance} m is below min_distance {min_distance} m"
        )
    width, depth = spec.size
    if 2 * clearance >= min(width, depth):
        raise PlacementError(
            f"arena {spec.name!r} ({width} x {depth} m) is too small for clearance {clearance} m"
        )
    avoid_arr = np.asarray(avoid, dtype=np.float64).reshape(-1, 2)
    batch = 64
    for _ in range(MAX_ATTEMPTS // batch):
        pts = np.column_stack(
            [
                rng.uniform(clearance, width - clearance, batch),
                rng.uniform(clearance, depth - clearance, batch),
            ]
        )
        ok = clearance_to_solids(pts, spec) >= clearance
        if len(avoid_arr):
            gaps = np.linalg.norm(pts[:, None, :] - avoid_arr[None, :, :], axis=2)
            ok &= (gaps >= avoid_distance).all(axis=1)
        if far_from is not None:
            distance = np.linalg.norm(pts - np.asarray(far_from), axis=1)
            ok &= (distance >= min_distance) & (distance <= max_distance)
        good = np.flatnonzero(ok)
        if len(good):
            x, y = pts[good[0]]
            return float(x), float(y)
    raise PlacementError(
        f"no point in arena {spec.name!r} is {clearance} m clear of obstacles"
        f"{' and the other robots' if len(avoid_arr) else ''}"
        f"{f' and {min_distance} m from the start' if far_from is not None else ''}"
        f"{f' (at most {max_distance} m)' if far_from and max_distance < math.inf else ''} "
        f"after {MAX_ATTEMPTS} attempts"
    )
