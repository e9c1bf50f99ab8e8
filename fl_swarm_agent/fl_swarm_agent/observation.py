"""Observation of the paper's navigation task from a LaserScan-like array and poses.

Observation (26,) float32 = 24 laser sectors + goal distance [m] + goal angle [rad]: the task's
observation, which the reward and the episode's end are computed from. What the policy sees can
add to it (:class:`ObservationStack`): the last ``observation.history`` scans' sectors and the
previous command (``observation.previous_action``), as most lidar navigation learners do.

Laser sectors, for any beam count (360 in sim, 720 on an RPLidar A2) and any angle range:

- Beam i points at ``angle_min + i * angle_increment`` (scan frame, counter-clockwise, 0 ahead).
  Sectors split ``[sector_angle_min, sector_angle_max)`` (default: the full circle starting
  behind the robot at -π) into equal parts; beam angles are wrapped into that span.
- Each sector reads the **minimum** range of its beams, so a thin obstacle seen by one beam is
  not skipped (taking every 15th beam, as a naive subsampling does, would miss it).
- Invalid readings per REP 117: ``+inf`` (no return in range) → far; ``-inf`` (too close to
  measure) → 0 m, i.e. nearest; ``NaN`` (erroneous) → ignored in the minimum. Finite values
  above ``range_max`` are treated as no return (far); finite values below ``range_min`` are
  invalid and ignored (several drivers, the RPLidar's among them, report 0.0 for "no return").
  A sector without any valid beam reads far.
- Ranges are clipped at ``clip_range`` (0.8 m), normalised to [0, 1] and inverted:
  ``s = 1 - min(r, clip) / clip``, so an obstacle at 0 m reads 1 and anything beyond 0.8 m reads 0.

A policy trained on the simulator's LDS-01 (360 beams, 0.12–3.5 m) therefore sees the same
observation from an RPLidar A2 (720 beams, 0.2–10 m) without any rescaling: normalisation is by
``clip_range``, never by ``range_max``, so a 5 m return and a 3.5 m LDS "no return" both read 0;
the beam count only changes how many beams each sector's minimum is taken over. What differs is
``range_min``: the A2 is blind below ~0.2 m (its driver reports "no return" as +inf), so keep
the collision distance and the safety stop above it (``fl_swarm_bringup/config/turtlebot2.yaml``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import ObservationConfig

FloatArray = NDArray[np.float32]


@dataclass(frozen=True)
class ScanGeometry:
    """The LaserScan fields that say where beams point and which ranges are valid."""

    angle_min: float
    """Angle of the first beam [rad]."""
    angle_increment: float
    """Angle between consecutive beams [rad] (may be negative for clockwise scans)."""
    range_min: float
    """Smallest valid range [m]."""
    range_max: float
    """Largest valid range [m]."""


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def clean_ranges(ranges: NDArray[np.floating], geometry: ScanGeometry) -> NDArray[np.float64]:
    """(B,) ranges [m] with REP 117 applied: +inf/too-far → +inf, -inf → 0, invalid → NaN."""
    r = np.array(ranges, dtype=np.float64)
    r[r > geometry.range_max] = np.inf  # +inf too; NaN compares False: it stays NaN (ignored)
    if r.size and not np.fmin.reduce(r) >= geometry.range_min:  # rare: skip when all clear
        too_close = r == -np.inf
        r[(r < geometry.range_min) & ~too_close] = np.nan
        r[too_close] = 0.0
    return r


def min_valid_range(ranges: NDArray[np.floating], geometry: ScanGeometry) -> float:
    """The nearest obstacle distance [m] over all beams (REP 117 as above); inf if none."""
    r = clean_ranges(ranges, geometry)
    valid = r[~np.isnan(r)]
    return float(valid.min()) if valid.size else math.inf


@dataclass(frozen=True)
class _SectorPlan:
    """Which beams each sector takes its minimum over, for one scan geometry."""

    order: NDArray[np.intp]
    """The beams inside the sectors' span, in sector order."""
    run_starts: NDArray[np.intp]
    """Where each sector with beams starts in ``order``."""
    has_beams: NDArray[np.bool_]
    """(num_sectors,) the sector holds at least one beam."""
    every_sector_has_beams: bool
    covers_every_beam: bool
    """Every beam falls in some sector (a full circle of sectors)."""


@functools.lru_cache(maxsize=64)
def _sector_plan(
    num_beams: int,
    angle_min: float,
    angle_increment: float,
    num_sectors: int,
    sector_angle_min: float,
    sector_angle_max: float,
) -> _SectorPlan:
    """The plan of one geometry, computed once (a robot's scans all share it)."""
    span = sector_angle_max - sector_angle_min
    if not 0.0 < span <= 2.0 * math.pi + 1e-9:
        raise ValueError(f"sector span must be in (0, 2π], got {span}")
    angles = angle_min + angle_increment * np.arange(num_beams)
    relative = np.mod(angles - sector_angle_min, 2.0 * math.pi)
    index = np.floor(relative / (span / num_sectors)).astype(np.int64)
    inside = np.flatnonzero((index >= 0) & (index < num_sectors))
    order = inside[np.argsort(index[inside], kind="stable")]
    counts = np.bincount(index[inside], minlength=num_sectors)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    has_beams = counts > 0
    return _SectorPlan(
        order=order,
        run_starts=starts[has_beams],
        has_beams=has_beams,
        every_sector_has_beams=bool(has_beams.all()),
        covers_every_beam=order.size == num_beams,
    )


def _plan(r: NDArray[np.float64], geometry: ScanGeometry, config: ObservationConfig) -> _SectorPlan:
    return _sector_plan(
        r.shape[0],
        geometry.angle_min,
        geometry.angle_increment,
        config.num_sectors,
        config.sector_angle_min,
        config.sector_angle_max,
    )


def _runs(r: NDArray[np.float64], plan: _SectorPlan) -> NDArray[np.float64]:
    """Minimum of each sector that has beams; NaN where all its beams are invalid (fmin skips
    NaN, so a sector of NaN only stays NaN)."""
    return np.fmin.reduceat(r[plan.order], plan.run_starts)


def sector_minima(
    ranges: NDArray[np.floating],
    geometry: ScanGeometry,
    *,
    num_sectors: int = 24,
    sector_angle_min: float = -math.pi,
    sector_angle_max: float = math.pi,
) -> NDArray[np.float64]:
    """(num_sectors,) minimum cleaned range [m] per sector; inf where no valid beam falls."""
    r = clean_ranges(ranges, geometry)
    plan = _sector_plan(
        r.shape[0],
        geometry.angle_min,
        geometry.angle_increment,
        num_sectors,
        sector_angle_min,
        sector_angle_max,
    )
    minima = np.full(num_sectors, np.inf)
    if plan.order.size:
        runs = _runs(r, plan)
        runs[np.isnan(runs)] = np.inf
        minima[plan.has_beams] = runs
    return minima


def laser_features(
    ranges: NDArray[np.floating], geometry: ScanGeometry, config: ObservationConfig
) -> FloatArray:
    """(num_sectors,) inverted normalised readings in [0, 1]: 1 = touching, 0 = ≥ clip_range."""
    return laser_features_and_nearest(ranges, geometry, config)[0]


def laser_features_and_nearest(
    ranges: NDArray[np.floating],
    geometry: ScanGeometry,
    config: ObservationConfig,
    *,
    extra: int = 0,
) -> tuple[FloatArray, float]:
    """:func:`laser_features` and :func:`min_valid_range` of one scan, cleaned once (the step
    every robot and env takes ten times a second: few array operations). ``extra``: leave
    that many uninitialised slots after the features (where the goal goes)."""
    raw = np.asarray(ranges)
    plan = _plan(raw, geometry, config)
    clip = config.clip_range
    if plan.order.size and plan.covers_every_beam and raw.ndim == 1 and clip <= geometry.range_max:
        # The usual scan, without cleaning it: minima are exact in any float width, a reading
        # beyond range_max (+inf, too far) clips to clip_range like the +inf cleaning makes it,
        # and the nearest beam is the nearest sector. Only a reading below range_min (or -inf,
        # or a scan of NaN only: the comparison is False) needs the cleaning below.
        runs = np.fmin.reduceat(raw[plan.order], plan.run_starts)
        nearest = float(np.fmin.reduce(runs))
        if nearest >= geometry.range_min:
            clipped = np.fmin(runs.astype(np.float64), clip)
            if not plan.every_sector_has_beams:
                full = np.full(config.num_sectors, clip)
                full[plan.has_beams] = clipped
                clipped = full
            features = np.empty(config.num_sectors + extra, dtype=np.float32)
            np.subtract(
                1.0, clipped / clip, out=features[: config.num_sectors], casting="same_kind"
            )
            return features, math.inf if nearest > geometry.range_max else nearest
    r = clean_ranges(raw, geometry)
    if plan.order.size:
        runs = _runs(r, plan)
        clipped = np.fmin(runs, clip)  # an all-invalid sector (NaN) reads far, as no return
        if not plan.every_sector_has_beams:
            full = np.full(config.num_sectors, clip)
            full[plan.has_beams] = clipped
            clipped = full
        # With every beam in some sector, the nearest beam is the nearest sector's minimum.
        nearest = float(np.fmin.reduce(runs if plan.covers_every_beam else r))
    else:
        clipped = np.full(config.num_sectors, clip)
        nearest = float(np.fmin.reduce(r)) if r.size else math.inf
    features = np.empty(config.num_sectors + extra, dtype=np.float32)
    np.subtract(1.0, clipped / clip, out=features[: config.num_sectors], casting="same_kind")
    return features, math.inf if math.isnan(nearest) else nearest


def goal_polar(pose: tuple[float, float, float], goal: tuple[float, float]) -> tuple[float, float]:
    """(distance [m], relative angle [rad] in [-π, π)) of ``goal`` (x, y) seen from ``pose``
    (x, y, yaw) in the same frame."""
    x, y, yaw = pose
    dx, dy = goal[0] - x, goal[1] - y
    return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - yaw)


def build_observation(
    ranges: NDArray[np.floating],
    geometry: ScanGeometry,
    pose: tuple[float, float, float],
    goal: tuple[float, float],
    config: ObservationConfig,
) -> FloatArray:
    """(num_sectors + 2,) float32: laser features, goal distance [m], goal angle [rad]."""
    distance, angle = goal_polar(pose, goal)
    laser = laser_features(ranges, geometry, config)
    return np.concatenate([laser, np.array([distance, angle], dtype=np.float32)])


class ObservationStack:
    """One robot's policy observation, built step by step from its task observations.

    Layout (``ObservationConfig.policy_size``): the sectors of the last ``history`` scans, newest
    first, then goal distance and angle, then the previous command if ``previous_action``. At an
    episode's start the history is the first scan repeated and the previous command is zero
    (the robot stands). With the paper's settings (history 1, no previous command) the task's
    observation is passed through unchanged."""

    def __init__(self, config: ObservationConfig, action_dim: int) -> None:
        self.sectors = config.num_sectors
        self.history = config.history
        self.previous_action = config.previous_action
        self.action_dim = action_dim
        self.size = config.policy_size(action_dim)
        self._latest: FloatArray | None = None

    @property
    def passthrough(self) -> bool:
        return self.history == 1 and not self.previous_action

    @property
    def latest(self) -> FloatArray:
        """The policy observation after the last :meth:`start` or :meth:`push`."""
        if self._latest is None:
            raise RuntimeError("no episode yet: call start() first")
        return self._latest

    def start(self, task: FloatArray) -> FloatArray:
        """The first observation of an episode (or after a sensor gap)."""
        self._check(task)
        if self.passthrough:
            self._latest = task
            return task
        scans = np.tile(task[: self.sectors], self.history)
        self._latest = self._assemble(scans, task, np.zeros(self.action_dim))
        return self._latest

    def push(self, task: FloatArray, action: NDArray[np.floating]) -> FloatArray:
        """The observation after a step that executed ``action`` and then saw ``task``."""
        self._check(task)
        if self.passthrough:
            self._latest = task
            return task
        older = self.latest[: (self.history - 1) * self.sectors]
        scans = np.concatenate([task[: self.sectors], older])
        self._latest = self._assemble(scans, task, np.asarray(action).reshape(-1))
        return self._latest

    def resume(self, latest: FloatArray) -> None:
        """Continue an episode whose last policy observation was ``latest`` (a snapshot's)."""
        if latest.shape != (self.size,):
            raise ValueError(f"observation has shape {latest.shape}, expected ({self.size},)")
        self._latest = np.asarray(latest, dtype=np.float32)

    def _assemble(
        self, scans: NDArray[np.floating], task: FloatArray, action: NDArray[np.floating]
    ) -> FloatArray:
        out = np.empty(self.size, dtype=np.float32)
        laser = self.history * self.sectors
        out[:laser] = scans
        out[laser : laser + 2] = task[self.sectors : self.sectors + 2]
        if self.previous_action:
            if action.shape != (self.action_dim,):
                raise ValueError(f"action has shape {action.shape}, expected ({self.action_dim},)")
            out[laser + 2 :] = action
        return out

    def _check(self, task: FloatArray) -> None:
        if task.shape != (self.sectors + 2,):
            raise ValueError(
                f"task observation has shape {task.shape}, expected ({self.sectors + 2},)"
            )
