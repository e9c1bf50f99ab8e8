"""The localiser node's parameters: names, defaults, descriptions and validation, without ROS.

:class:`LocaliserNodeConfig` is the parameter table (:mod:`fl_swarm_msgs_py.parameters`): the node
declares it with :func:`fl_swarm_msgs_py.parameters_ros.declare_parameters`, which reads the
values once into this typed, validated config. It builds the localiser's own configurations
(:meth:`~LocaliserNodeConfig.detector_config`, :meth:`~LocaliserNodeConfig.tracker_config`,
:meth:`~LocaliserNodeConfig.arena_config`), whose checks are theirs: a value they refuse is a
:class:`LocaliserConfigError` too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fl_swarm_msgs_py.parameters import (
    NodeParameters,
    ParameterError,
    finite_at_least_zero,
    finite_positive,
    length,
    parameter,
)
from whycode_localiser.detector import DetectorConfig
from whycode_localiser.localiser import (
    DEFAULT_CORNER_IDS,
    DEFAULT_ROBOT_MARKER_IDS,
    MIRROR_PAIR_POLICIES,
    ArenaConfig,
)
from whycode_localiser.tracker import TrackerConfig


class LocaliserConfigError(ParameterError):
    """A node parameter has a value the localiser cannot run with."""


def marker_pairs(keys: Sequence[int], values: Sequence[float], what: str) -> dict[int, float]:
    """Parallel ID / value arrays as a dict; ``[0]`` / ``[0.0]`` (the defaults) mean none."""
    if list(keys) == [0] and list(values) == [0.0]:
        return {}
    if len(keys) != len(values):
        raise LocaliserConfigError(f"{what}: {len(keys)} marker IDs but {len(values)} values")
    if any(k < 1 for k in keys):
        raise LocaliserConfigError(f"{what}: marker IDs must be >= 1, got {list(keys)}")
    return dict(zip(keys, values, strict=True))


@dataclass(frozen=True)
class LocaliserNodeConfig(NodeParameters):
    """Typed, validated parameters of ``localiser_node``, one field per ROS parameter."""

    error = LocaliserConfigError

    marker_diameter: float = parameter(0.12, "outer black disc diameter of the markers [m]")
    bits: int = parameter(12, "code bits of the WhyCode markers")
    hamming: int = parameter(3, "minimum Hamming distance of the ID table")
    correct_errors: bool = parameter(True, "correct up to (hamming-1)//2 misread bits")
    arena_size: tuple[float, ...] = parameter(
        (4.0, 3.0), "arena extent along x and y [m]", length(2, "values [m]")
    )
    corner_ids: tuple[int, ...] = parameter(
        DEFAULT_CORNER_IDS, "marker IDs at corners (0,0) (W,0) (W,H) (0,H)", length(4, "IDs")
    )
    corner_height: float = parameter(0.0, "height of the corner markers above the floor [m]")
    default_height: float = parameter(
        0.0, "height of markers without an entry in heights_marker_ids [m]"
    )
    heights_marker_ids: tuple[int, ...] = parameter(
        (0,), "marker IDs with their own height (0 = none), see heights_m"
    )
    heights_m: tuple[float, ...] = parameter(
        (0.0,), "heights above the floor of heights_marker_ids [m]"
    )
    robot_ids: tuple[int, ...] = parameter(
        tuple(range(len(DEFAULT_ROBOT_MARKER_IDS))), "robot indices, published as /robot_<i>/pose"
    )
    robot_marker_ids: tuple[int, ...] = parameter(
        DEFAULT_ROBOT_MARKER_IDS, "marker ID carried by each of robot_ids"
    )
    search_period: int = parameter(15, "full-frame search every N frames while tracking")
    reacquire_period: int = parameter(3, "full-frame search period while markers are missing")
    expected_markers: int = parameter(-1, "markers normally in view (-1 = corners + robots)")
    max_misses: int = parameter(3, "frames a track survives undetected")
    search_scale: float = parameter(0.5, "downscale factor of the full-frame search")
    min_radius_px: float = parameter(6.0, "smallest marker radius to detect [px]")
    max_radius_px: float = parameter(250.0, "largest marker radius to detect [px]")
    calibration_frames: int = parameter(5, "frames of corner centres averaged per calibration")
    max_residual_px: float = parameter(1.5, "corner reprojection RMS that raises a warning [px]")
    debug_image_period: float = parameter(
        1.0, "seconds between debug images (0 = never)", finite_at_least_zero(" (0 = never)")
    )
    reliable_frames: bool = parameter(
        False,
        "subscribe to the camera reliably (a publisher offering reliable, e.g. the sim node)",
    )
    mirror_pairs: str = parameter(
        "warn", f"corner/robot IDs whose mirrored prints read as each other: {MIRROR_PAIR_POLICIES}"
    )
    publish_tf: bool = parameter(
        False, "also publish arena -> robot_<i>/whycode_marker on /tf (tf2_msgs)"
    )
    video_source: str = parameter(
        "", "'' = subscribe to the camera topics; else a device index or file"
    )
    video_fps: float = parameter(30.0, "frame rate at which video_source is read", finite_positive)
    camera_matrix: tuple[float, ...] = parameter(
        (0.0,), "row-major 3x3 K for video_source (unused with camera_info)"
    )
    dist_coeffs: tuple[float, ...] = parameter(
        (0.0,), "OpenCV distortion coefficients for video_source"
    )

    def validate(self) -> None:
        super().validate()
        if len(self.robot_ids) != len(self.robot_marker_ids):
            raise LocaliserConfigError(
                f"robot_ids ({len(self.robot_ids)}) and robot_marker_ids "
                f"({len(self.robot_marker_ids)}) must have the same length"
            )
        if self.video_source and len(self.camera_matrix) != 9:
            raise LocaliserConfigError(
                "video_source needs camera_matrix (9 values, row-major K), got "
                f"{list(self.camera_matrix)}"
            )
        try:
            self.detector_config()
            self.tracker_config()
            self.arena_config()
        except LocaliserConfigError:
            raise
        except ValueError as exc:
            raise LocaliserConfigError(f"invalid localiser parameters: {exc}") from exc

    def arena_config(self) -> ArenaConfig:
        width, height = self.arena_size
        c0, c1, c2, c3 = self.corner_ids
        return ArenaConfig(
            size=(width, height),
            corner_ids=(c0, c1, c2, c3),
            corner_height=self.corner_height,
            default_height=self.default_height,
            heights=marker_pairs(self.heights_marker_ids, self.heights_m, "heights"),
            robots=dict(zip(self.robot_marker_ids, self.robot_ids, strict=True)),
            calibration_frames=self.calibration_frames,
            max_residual_px=self.max_residual_px,
            mirror_pairs=self.mirror_pairs,
        )

    def detector_config(self) -> DetectorConfig:
        return DetectorConfig(
            bits=self.bits,
            hamming=self.hamming,
            correct_errors=self.correct_errors,
            marker_diameter=self.marker_diameter,
            search_scale=self.search_scale,
            min_radius_px=self.min_radius_px,
            max_radius_px=self.max_radius_px,
        )

    def tracker_config(self) -> TrackerConfig:
        expected = self.expected_markers
        if expected < 0:  # the four corners and one marker per robot
            expected = 4 + len(set(self.robot_marker_ids))
        return TrackerConfig(
            search_period=self.search_period,
            reacquire_period=self.reacquire_period,
            expected_markers=expected,
            max_misses=self.max_misses,
        )
