"""The sim node's parameters: names, defaults, descriptions and validation, without ROS.

:class:`SimNodeConfig` is the parameter table (:mod:`fl_swarm_msgs_py.parameters`): the node
declares it with :func:`fl_swarm_msgs_py.parameters_ros.declare_parameters` (the descriptions
are what ``ros2 param describe`` shows), which turns the values read once at start-up into this
validated, typed config, raising :class:`ConfigError` with the parameter's name for a bad value.
The fl-swarm launcher builds the same config from a run's YAML with
:meth:`SimNodeConfig.from_values`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from fl_swarm_msgs_py.parameters import (
    NodeParameters,
    ParameterError,
    at_least,
    finite_at_least_zero,
    finite_positive,
    one_of,
    parameter,
)
from fl_swarm_sim.arena import ArenaConfig
from fl_swarm_sim.episode_sets import EPISODE_SETS, held_out_seed
from fl_swarm_sim.layouts import LayoutError, load_layout
from fl_swarm_sim.lidar import LidarConfig

if TYPE_CHECKING:
    from fl_swarm_sim.camera import CameraSimConfig

MODES = ("lockstep", "free_run")


class ConfigError(ParameterError):
    """A node parameter has a value the simulator cannot run with."""


def known_layout(name: str) -> str | None:
    """A packaged layout name or a layout YAML that loads."""
    try:
        load_layout(name)
    except LayoutError as exc:
        return f": {exc}"
    return None


@dataclass(frozen=True)
class SimNodeConfig(NodeParameters):
    """Typed, validated parameters of ``sim_node``: one field per ROS parameter."""

    error = ConfigError

    num_robots: int = parameter(
        4, "Robots; robot i is served under /robot_<i> and lives in arena i % arenas.", at_least(1)
    )
    layout: str = parameter(
        "train_4x4",
        "Packaged layout name (train_4x4, eval_real_4x3, empty_4x4) or a YAML path.",
        known_layout,
    )
    seed: int = parameter(0, "Seeds start/goal sampling and lidar noise.")
    episode_set: str = parameter(
        "train",
        "Starts and goals: 'train' (from seed) or a held-out set no run trains on, "
        "'validation' or 'test' (fixed seeds of fl_swarm_sim.episode_sets; seed is then unused).",
        one_of(EPISODE_SETS),
    )
    mode: str = parameter(
        "lockstep",
        "'lockstep' (step when all robots answered or timed out) or 'free_run' (real time).",
        one_of(MODES),
    )
    control_rate_hz: float = parameter(
        10.0,
        "Control steps per simulated second (scan, pose and command rate).",
        finite_positive,
    )
    physics_rate_hz: float = parameter(
        50.0,
        "Integration and contact checks per simulated second; multiple of above.",
        finite_positive,
    )
    step_timeout_s: float = parameter(
        1.0,
        "Lockstep: wall seconds to wait for every answer; then zero for the missing.",
        finite_positive,
    )
    start_timeout_s: float = parameter(
        30.0,
        "Lockstep: wall seconds to wait for all agents to connect before step 1.",
        finite_at_least_zero(),
    )
    start_subscribers: int = parameter(
        1,
        "Lockstep: subscribers every robot's scan and pose wait for before step 1 "
        "(2: its agent and a recorder that must not miss step 1).",
        at_least(1),
    )
    command_timeout_s: float = parameter(
        0.5,
        "Free-run: a command older than this (wall clock) is replaced by zero.",
        finite_positive,
    )
    num_beams: int = parameter(360, "Lidar beams per revolution (360: LDS-01, 720: RPLidar A2).")
    range_min: float = parameter(0.12, "Lidar minimum range [m]; closer hits read -inf (REP 117).")
    range_max: float = parameter(3.5, "Lidar maximum range [m]; no hit within it reads +inf.")
    noise_std: float = parameter(0.0, "Gaussian lidar range noise, standard deviation [m].")
    goal_radius: float = parameter(0.2, "Distance [m] within which the goal counts as reached.")
    min_start_goal_distance: float = parameter(
        1.0, "Smallest start-to-goal distance [m] of sampled episodes."
    )
    max_episode_steps: int = parameter(
        0, "Sim-side episode limit in control steps; 0 = none (agent resets).", at_least(0)
    )
    camera: bool = parameter(
        False,
        "Publish the overhead camera (1080p mono8 Image + CameraInfo) of a one-room layout, "
        "and every robot's ground_truth_pose.",
    )
    camera_rate_hz: float = parameter(
        5.0,
        "Camera frames per simulated second; divides control_rate_hz (a frame on every k-th step).",
    )
    camera_noise_sigma: float = parameter(
        2.0, "Camera sensor noise, standard deviation [grey levels]."
    )
    publish_ground_truth_pose: bool = parameter(
        True,
        "Publish each robot's true pose on 'pose'; false = hardware-like: poses come only from "
        "the localiser (needs camera).",
    )

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first bad parameter."""
        super().validate()
        try:
            self.to_arena_config()
        except ValueError as exc:
            raise ConfigError(f"invalid simulator parameters: {exc}") from exc
        self._validate_camera()

    def _validate_camera(self) -> None:
        if not self.publish_ground_truth_pose and not self.camera:
            raise ConfigError(
                "parameter 'publish_ground_truth_pose' is false but 'camera' is off: "
                "no pose would be published (poses then come from the localiser)"
            )
        if not self.camera:
            return
        # Imported here: the camera pulls in OpenCV and the localiser, which runs without it
        # do not need.
        from fl_swarm_sim.camera import MAX_CAMERA_ROBOTS

        arenas = len(load_layout(self.layout).arenas)
        if arenas != 1:
            raise ConfigError(
                f"parameter 'camera': the overhead camera watches one shared arena, layout "
                f"{self.layout!r} has {arenas}"
            )
        if self.num_robots > MAX_CAMERA_ROBOTS:
            raise ConfigError(
                f"parameter 'camera': {self.num_robots} robots, but the markers tell only "
                f"{MAX_CAMERA_ROBOTS} apart"
            )
        try:
            steps = self.camera_frame_steps
            self.camera_config()
        except ValueError as exc:
            raise ConfigError(f"camera parameters: {exc}") from exc
        if not self.publish_ground_truth_pose and self.mode == "lockstep" and steps != 1:
            raise ConfigError(
                f"parameter 'camera_rate_hz' must equal control_rate_hz in lockstep without "
                f"ground-truth poses (agents answer only steps with a pose), got "
                f"{self.camera_rate_hz} vs {self.control_rate_hz}"
            )

    @property
    def camera_frame_steps(self) -> int:
        """Control steps per camera frame (a frame on every k-th step)."""
        from fl_swarm_sim.camera import frame_steps

        return frame_steps(self.control_rate_hz, self.camera_rate_hz)

    def camera_config(self) -> CameraSimConfig:
        from fl_swarm_sim.camera import CameraSimConfig

        return CameraSimConfig(noise_sigma=self.camera_noise_sigma, seed=self.seed)

    @property
    def control_period_ns(self) -> int:
        """Simulated nanoseconds per control step (an integer, so stamps never drift)."""
        return round(1e9 / self.control_rate_hz)

    def lidar_config(self) -> LidarConfig:
        return LidarConfig(
            num_beams=self.num_beams,
            range_min=self.range_min,
            range_max=self.range_max,
            noise_std=self.noise_std,
        )

    def to_arena_config(self) -> ArenaConfig:
        """The in-process simulator configuration this node runs."""
        return ArenaConfig(
            num_robots=self.num_robots,
            layout=self.layout,
            seed=(
                self.seed
                if self.episode_set == "train"
                else held_out_seed(self.episode_set, self.layout)  # type: ignore[arg-type]
            ),
            control_rate_hz=self.control_rate_hz,
            physics_rate_hz=self.physics_rate_hz,
            lidar=self.lidar_config(),
            goal_radius=self.goal_radius,
            min_start_goal_distance=self.min_start_goal_distance,
            max_episode_steps=self.max_episode_steps,
            freeze_done_robots=False,
        )


def parameter_defaults() -> dict[str, Any]:
    """Parameter name → default value (its type is the parameter's type)."""
    return SimNodeConfig.defaults()


PARAMETER_DESCRIPTIONS: dict[str, str] = SimNodeConfig.descriptions()
"""What ``ros2 param describe sim_node <name>`` shows."""
