"""Marker tracking across frames with per-track ID voting and hysteresis (pure, no ROS).

Known markers are re-detected in a window around their constant-velocity prediction; the
full-frame search (downscaled) runs only every ``search_period`` frames, or every
``reacquire_period`` frames while fewer than ``expected_markers`` are tracked or a track was
just lost. A track's ID is *confirmed* once its decayed vote reaches ``confirm_votes`` and
dominates all other IDs; a frame is publishable only when that frame's own decode agrees with
the confirmed ID, so a misread never reaches a publisher, and a persistent disagreement
un-confirms the track until the votes settle again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from whycode_localiser.detector import Detection, MarkerDetector, RoughEllipse, UInt8Array
from whycode_localiser.geometry import CameraModel, FloatArray


@dataclass(frozen=True)
class TrackerConfig:
    """Tracking and voting settings."""

    search_period: int = 15
    """Full-frame search every this many frames even when all markers are tracked."""
    reacquire_period: int = 3
    """Full-frame search period while markers are missing (fewer than expected, or lost)."""
    expected_markers: int = 0
    """Markers normally in view (0 = unknown: only ``search_period`` applies once tracking)."""
    max_misses: int = 3
    """Frames a track survives without a detection."""
    max_tracks: int = 64
    max_undecoded_frames: int = 10
    """A track that has not decoded once in this many frames is dropped as clutter; its place
    is skipped by the next few searches."""
    junk_memory_searches: int = 4
    confirm_votes: float = 2.5
    """Decayed vote an ID needs before it is published (3 exact reads in a row)."""
    dominance: float = 3.0
    """The leading ID's vote must exceed this multiple of all other IDs' votes together."""
    vote_decay: float = 0.9
    corrected_vote_weight: float = 0.5
    """Vote of a reading that needed error correction (an exact read counts 1)."""

    def __post_init__(self) -> None:
        problems = []
        if self.search_period < 1:
            problems.append(f"search_period must be >= 1, got {self.search_period}")
        if self.reacquire_period < 1:
            problems.append(f"reacquire_period must be >= 1, got {self.reacquire_period}")
        if self.expected_markers < 0:
            problems.append(f"expected_markers must be >= 0, got {self.expected_markers}")
        if self.max_misses < 0:
            problems.append(f"max_misses must be >= 0, got {self.max_misses}")
        if self.max_undecoded_frames < 1 or self.junk_memory_searches < 0:
            problems.append("max_undecoded_frames must be >= 1 and junk_memory_searches >= 0")
        if self.max_tracks < 1:
            problems.append(f"max_tracks must be >= 1, got {self.max_tracks}")
        if not self.confirm_votes > 0:
            problems.append(f"confirm_votes must be > 0, got {self.confirm_votes}")
        if not self.dominance >= 1:
            problems.append(f"dominance must be >= 1, got {self.dominance}")
        if not 0 < self.vote_decay <= 1:
            problems.append(f"vote_decay must be in (0, 1], got {self.vote_decay}")
        if not 0 <= self.corrected_vote_weight <= 1:
            problems.append(
                f"corrected_vote_weight must be in [0, 1], got {self.corrected_vote_weight}"
            )
        if problems:
            raise ValueError("invalid tracker config: " + "; ".join(problems))


@dataclass
class Track:
    """One marker followed over frames."""

    track_id: int
    centre: FloatArray
    radius: float
    velocity: FloatArray = field(default_factory=lambda: np.zeros(2))
    votes: dict[int, float] = field(default_factory=dict)
    confirmed_id: int = 0
    misses: int = 0
    age: int = 0
    detection: Detection | None = None
    """This frame's detection (None when missed this frame)."""
    detection_hint: RoughEllipse | None = None
    """Last frame's edge ellipse: the next frame starts its edge search there."""

    @property
    def predicted(self) -> FloatArray:
        return np.asarray(self.centre + self.velocity, dtype=np.float64)

    @property
    def publishable(self) -> bool:
        """Confirmed, seen this frame, and this frame's decode agrees with the confirmed ID."""
        d = self.detection
        return bool(self.confirmed_id and d is not None and d.marker_id == self.confirmed_id)

    def vote(self, det: Detection, cfg: TrackerConfig) -> None:
        if det.marker_id == 0:
            return
        for k in self.votes:
            self.votes[k] *= cfg.vote_decay
        w = 1.0 if det.corrected_bits == 0 else cfg.corrected_vote_weight
        self.votes[det.marker_id] = self.votes.get(det.marker_id, 0.0) + w
        top = max(self.votes, key=lambda k: self.votes[k])
        others = sum(v for k, v in self.votes.items() if k != top)
        if self.confirmed_id == 0:
            if self.votes[top] >= cfg.confirm_votes and self.votes[top] > cfg.dominance * others:
                self.confirmed_id = top
        elif top != self.confirmed_id:
            self.confirmed_id = 0  # disagreement: stop publishing until the votes settle


@dataclass
class TrackerFrame:
    """What one call to :meth:`MarkerTracker.process` saw."""

    tracks: list[Track]
    """Tracks alive after this frame (``detection`` is None for those missed)."""
    searched: bool
    lost: int
    """Tracks dropped this frame."""
    seconds: float


class MarkerTracker:
    """Frame-to-frame tracker around a :class:`MarkerDetector`."""

    def __init__(self, detector: MarkerDetector, config: TrackerConfig | None = None) -> None:
        self.detector = detector
        self.config = config or TrackerConfig()
        self.tracks: list[Track] = []
        self.frame_index = 0
        self._next_id = 1
        self._force_search = True
        self.total_lost = 0
        self._junk: list[tuple[FloatArray, float, int]] = []
        """(centre, radius, searches left) of dropped never-decoded blobs."""

    def reset(self) -> None:
        self.tracks = []
        self._force_search = True

    def _want_search(self) -> bool:
        cfg = self.config
        if self._force_search or not self.tracks:
            return self._force_search or self.frame_index % cfg.reacquire_period == 0
        if self.frame_index % cfg.search_period == 0:
            return True
        missing = cfg.expected_markers and len(self.tracks) < cfg.expected_markers
        return bool(missing and self.frame_index % cfg.reacquire_period == 0)

    def process(
        self, gray: UInt8Array, camera: CameraModel, plane_normal: FloatArray | None = None
    ) -> TrackerFrame:
        """Track, search when due, and vote; returns the live tracks."""
        t0 = time.perf_counter()
        cfg = self.config
        det_ = self.detector
        for tr in self.tracks:
            tr.detection = None
            d = None
            if tr.detection_hint is not None:
                (cx, cy), axes, ang = tr.detection_hint
                hint = ((cx + float(tr.velocity[0]), cy + float(tr.velocity[1])), axes, ang)
                d = det_.refine_from_ellipse(gray, camera, hint, plane_normal)
                if d is not None and np.hypot(*(d.centre_px - tr.predicted)) > 0.5 * tr.radius:
                    d = None  # the edges locked onto something else: take the full path
            if d is None:
                d = det_.refine(gray, camera, tr.predicted, tr.radius, plane_normal)
            if d is None:
                # Not where predicted: look for it in a wider window before counting a miss.
                half = 3.0 * tr.radius + 2.0 * float(np.hypot(*tr.velocity)) + 8.0
                for cand in det_.search_window(gray, tr.predicted, half)[:2]:
                    d = det_.refine(gray, camera, cand.centre, cand.radius, plane_normal)
                    if d is not None:
                        break
            if d is None:
                tr.misses += 1
                tr.centre = tr.predicted  # coast
                tr.detection_hint = None
                continue
            tr.detection_hint = d.rough_ellipse
            new_centre = d.centre_px
            vel = new_centre - tr.centre
            tr.velocity = vel if tr.age == 0 else 0.5 * tr.velocity + 0.5 * vel
            tr.centre = new_centre
            tr.radius = d.radius_px
            tr.misses = 0
            tr.age += 1
            tr.detection = d
            tr.vote(d, cfg)
        junk = [t for t in self.tracks if not t.votes and t.age >= cfg.max_undecoded_frames]
        for t in junk:
            self._junk.append((t.centre.copy(), t.radius, cfg.junk_memory_searches))
        self.tracks = [t for t in self.tracks if t.votes or t.age < cfg.max_undecoded_frames]
        before = len(self.tracks)
        self.tracks = [t for t in self.tracks if t.misses <= cfg.max_misses]
        self._dedupe()
        lost = before - len(self.tracks)
        self.total_lost += lost
        relost = lost > 0 and self.frame_index % cfg.reacquire_period == 0
        searched = self._want_search() or relost
        if lost:
            self._force_search = True
        if searched:
            self._force_search = False
            self._junk = [(c, r, n - 1) for c, r, n in self._junk if n > 0]
            for cand in det_.search(gray):
                if any(np.hypot(*(c - cand.centre)) < r for c, r, _ in self._junk):
                    continue
                if len(self.tracks) >= cfg.max_tracks:
                    break
                if any(
                    np.hypot(*(t.centre - cand.centre)) < max(t.radius, cand.radius)
                    for t in self.tracks
                ):
                    continue
                # The candidate's bounding box usually brackets the edge well enough for the
                # edge stage; thresholding the window is the fallback.
                d = det_.refine_from_ellipse(gray, camera, cand.ellipse, plane_normal)
                if d is None or d.marker_id == 0:
                    d = det_.refine(gray, camera, cand.centre, cand.radius, plane_normal)
                if d is None:
                    continue
                if any(np.hypot(*(t.centre - d.centre_px)) < t.radius for t in self.tracks):
                    continue
                tr = Track(
                    self._next_id,
                    d.centre_px.copy(),
                    d.radius_px,
                    detection=d,
                    detection_hint=d.rough_ellipse,
                )
                self._next_id += 1
                tr.vote(d, cfg)
                self.tracks.append(tr)
        self.frame_index += 1
        return TrackerFrame(list(self.tracks), searched, lost, time.perf_counter() - t0)

    def _dedupe(self) -> None:
        """Two tracks on one marker: keep the older."""
        keep: list[Track] = []
        for tr in sorted(self.tracks, key=lambda t: -t.age):
            if any(np.hypot(*(k.centre - tr.centre)) < 0.5 * k.radius for k in keep):
                continue
            keep.append(tr)
        self.tracks = sorted(keep, key=lambda t: t.track_id)
