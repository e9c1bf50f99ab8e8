"""The sim node's parameters: names, defaults, descriptions and validation, without ROS.

:data:`PARAMETER_DESCRIPTIONS` and the defaults of :class:`SimNodeConfig` are what the node
declares; :meth:`SimNodeConfig.from_values`
turns the values read once at start-up into a validated, typed config, raising
:class:`ConfigError` with the parameter's name for a bad value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from fl_swarm_sim.arena import ArenaConfig
from fl_swarm_sim.layouts import LayoutError, load_layout
from fl_swarm_sim.lidar import LidarConfig

if TYPE_CHECKING:
    from fl_swarm_sim.camera import CameraSimConfig

MODES = ("lockstep", "free_run")


class ConfigError(ValueError):
    """A node parameter has a value the simulator cannot run with."""


@dataclass(frozen=True)
class SimNodeConfig:
    """Typed, validated parameters of ``sim_node``: one field per ROS parameter, described in
    :data:`PARAMETER_DESCRIPTIONS` (what ``ros2 param describe`` shows)."""

    num_robots: int = 4
    layout: str = "train_4x4"
    seed: int = 0
    mode: str = "lockstep"
    control_rate_hz: float = 10.0
    physics_rate_hz: float = 50.0
    step_timeout_s: float = 1.0
    start_timeout_s: float = 30.0
    command_timeout_s: float = 0.5
    num_beams: int = 360
    range_min: float = 0.12
    range_max: float = 3.5
    noise_std: float = 0.0
    goal_radius: float = 0.2
    min_start_goal_distance: float = 1.0
    max_episode_steps: int = 0
    camera: bool = False
    camera_rate_hz: float = 5.0
    camera_noise_sigma: float = 2.0
    publish_ground_truth_pose: bool = True

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> SimNodeConfig:
        """Build and validate from parameter values; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ConfigError(f"unknown parameter(s): {sorted(unknown)}")
        config = cls(**values)
        config.validate()
        return config

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first bad parameter."""
        if self.num_robots < 1:
            raise ConfigError(f"parameter 'num_robots' must be >= 1, got {self.num_robots}")
        if self.mode not in MODES:
            raise ConfigError(f"parameter 'mode' must be one of {MODES}, got {self.mode!r}")
        for name in ("control_rate_hz", "physics_rate_hz", "step_timeout_s", "command_timeout_s"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ConfigError(f"parameter '{name}' must be a finite number > 0, got {value}")
        if not (self.start_timeout_s >= 0.0 and math.isfinite(self.start_timeout_s)):
            raise ConfigError(
                f"parameter 'start_timeout_s' must be a finite number >= 0, "
                f"got {self.start_timeout_s}"
            )
        if self.max_episode_steps < 0:
            raise ConfigError(
                f"parameter 'max_episode_steps' must be >= 0, got {self.max_episode_steps}"
            )
        try:
            load_layout(self.layout)
        except LayoutError as exc:
            raise ConfigError(f"parameter 'layout': {exc}") from exc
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
            seed=self.seed,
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
    defaults = SimNodeConfig()
    return {f.name: getattr(defaults, f.name) for f in fields(SimNodeConfig)}


PARAMETER_DESCRIPTIONS = {
    "num_robots": "Robots; robot i is served under /robot_<i> and lives in arena i % arenas.",
    "layout": "Packaged layout name (train_4x4, eval_real_4x3, empty_4x4) or a YAML path.",
    "seed": "Seeds start/goal sampling and lidar noise.",
    "mode": "'lockstep' (step when all robots answered or timed out) or 'free_run' (real time).",
    "control_rate_hz": "Control steps per simulated second (scan, pose and command rate).",
    "physics_rate_hz": "Integration and contact checks per simulated second; multiple of above.",
    "step_timeout_s": "Lockstep: wall seconds to wait for every answer; then zero for the missing.",
    "start_timeout_s": "Lockstep: wall seconds to wait for all agents to connect before step 1.",
    "command_timeout_s": "Free-run: a command older than this (wall clock) is replaced by zero.",
    "num_beams": "Lidar beams per revolution (360: LDS-01, 720: RPLidar A2).",
    "range_min": "Lidar minimum range [m]; closer hits read -inf (REP 117).",
    "range_max": "Lidar maximum range [m]; no hit within it reads +inf.",
    "noise_std": "Gaussian lidar range noise, standard deviation [m].",
    "goal_radius": "Distance [m] within which the goal counts as reached.",
    "min_start_goal_distance": "Smallest start-to-goal distance [m] of sampled episodes.",
    "max_episode_steps": "Sim-side episode limit in control steps; 0 = none (agent resets).",
    "camera": "Publish the overhead camera (1080p mono8 Image + CameraInfo) of a one-room layout, "
    "and every robot's ground_truth_pose.",
    "camera_rate_hz": "Camera frames per simulated second; divides control_rate_hz (a frame on "
    "every k-th step).",
    "camera_noise_sigma": "Camera sensor noise, standard deviation [grey levels].",
    "publish_ground_truth_pose": "Publish each robot's true pose on 'pose'; false = hardware-like: "
    "poses come only from the localiser (needs camera).",
}
