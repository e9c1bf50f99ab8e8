"""The agent node's parameters: names, defaults, descriptions and validation, without ROS.

The node declares every field of :class:`AgentNodeConfig` with the description in
:data:`PARAMETER_DESCRIPTIONS`, reads them once, and builds the validated config with
:meth:`AgentNodeConfig.from_values`; a bad value raises :class:`ParameterError` naming the
parameter, and the node exits non-zero with that message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from fl_swarm_agent.config import AgentConfig, ConfigError, apply_overrides, load_yaml
from fl_swarm_msgs_py.swarm_key import SwarmKey, SwarmKeyError, load_swarm_key
from fl_swarm_msgs_py.transport import DDS, DEFAULT_TRANSFER_DEADLINE_S, transport_parameter_problem
from fl_swarm_msgs_py.wire import DEFAULT_MAX_BYTES

MODES = ("train", "eval")


class ParameterError(ValueError):
    """A node parameter has a value the agent cannot run with."""


@dataclass(frozen=True)
class AgentNodeConfig:
    """Typed, validated parameters of ``agent_node``, one field per ROS parameter."""

    robot_id: int = 0
    mode: str = "train"
    config_file: str = ""
    overrides: tuple[str, ...] = ()
    run_dir: str = ""
    policy: str = ""
    resume: bool = False
    lockstep: bool = True
    checkpoint_every: int = 10
    max_sensor_age_s: float = 0.5
    watchdog_period_s: float = 0.05
    safety_stop_distance: float = 0.0
    max_linear_speed: float = 0.22
    max_angular_speed: float = 2.84
    max_pose_jump_m: float = 0.5
    swarm_key_file: str = ""
    transport: str = DDS
    transfer_deadline_s: float = DEFAULT_TRANSFER_DEADLINE_S
    max_payload_bytes: int = DEFAULT_MAX_BYTES

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> AgentNodeConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(f"unknown parameter(s): {unknown}")
        converted = dict(values)
        if "overrides" in converted:
            converted["overrides"] = tuple(converted["overrides"])
        config = cls(**converted)
        config.validate()
        return config

    def validate(self) -> None:
        if self.robot_id < 0:
            raise ParameterError(f"parameter 'robot_id' must be >= 0, got {self.robot_id}")
        if self.mode not in MODES:
            raise ParameterError(f"parameter 'mode' must be one of {MODES}, got {self.mode!r}")
        if self.mode == "eval" and not self.policy:
            raise ParameterError(
                "parameter 'policy' (a checkpoint directory) is required in eval mode"
            )
        if self.policy and not Path(self.policy).is_dir():
            # A checkpoint is a directory (fl_swarm_agent.checkpoint); loading checks the rest.
            raise ParameterError(
                f"parameter 'policy': no such checkpoint directory {self.policy!r}"
            )
        if self.config_file and not Path(self.config_file).is_file():
            raise ParameterError(f"parameter 'config_file': no such file {self.config_file!r}")
        if self.checkpoint_every < 0:
            raise ParameterError("parameter 'checkpoint_every' must be >= 0 (0 = only at the end)")
        positive = ("max_sensor_age_s", "watchdog_period_s", "max_linear_speed")
        for name in (*positive, "max_angular_speed"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ParameterError(f"parameter '{name}' must be a finite number > 0, got {value}")
        if not (self.safety_stop_distance >= 0.0 and math.isfinite(self.safety_stop_distance)):
            raise ParameterError("parameter 'safety_stop_distance' must be >= 0 (0 = off)")
        if not (self.max_pose_jump_m >= 0.0 and math.isfinite(self.max_pose_jump_m)):
            raise ParameterError("parameter 'max_pose_jump_m' must be >= 0 (0 = off)")
        if self.resume and not self.run_dir:
            raise ParameterError("parameter 'resume' needs 'run_dir' (where the checkpoints are)")
        problem = transport_parameter_problem(self.transport, self.transfer_deadline_s)
        if problem is not None:
            raise ParameterError(problem)
        if self.max_payload_bytes < 1:
            raise ParameterError(
                f"parameter 'max_payload_bytes' must be >= 1, got {self.max_payload_bytes}"
            )
        self.swarm_key()

    def swarm_key(self) -> SwarmKey | None:
        """The key of ``swarm_key_file`` (None when it is ''); ParameterError if unusable."""
        if not self.swarm_key_file:
            return None
        try:
            return load_swarm_key(self.swarm_key_file)
        except SwarmKeyError as error:
            raise ParameterError(f"parameter 'swarm_key_file': {error}") from error

    def learning_config(self) -> AgentConfig:
        """The learning configuration: ``config_file`` (or the defaults) plus ``overrides``."""
        try:
            base = load_yaml(self.config_file) if self.config_file else AgentConfig()
            return apply_overrides(base, list(self.overrides))
        except ConfigError as error:
            raise ParameterError(f"learning configuration: {error}") from error


PARAMETER_DESCRIPTIONS: dict[str, str] = {
    "robot_id": "This robot's id: its seed offset and its id in federated messages.",
    "mode": "'train' (learn with the configured strategy) or 'eval' (run 'policy', no learning).",
    "config_file": "YAML learning configuration (see fl_swarm_agent/config/default.yaml); "
    "'' = defaults.",
    "overrides": "Dotted overrides of the learning configuration, e.g. ['ddpg.batch_size=256'].",
    "run_dir": "Directory for this robot's episode and communication CSVs, checkpoints, "
    "TensorBoard events; '' = write nothing.",
    "policy": "Checkpoint directory to load (e.g. <run>/robot_<i>/checkpoints/robot_<i>_ep..."
    "/): the policy in eval mode, a warm start in train mode.",
    "resume": "Continue from this robot's latest checkpoint in run_dir.",
    "lockstep": "Answer every scan on cmd_vel_stamped with its stamp (the sim's lockstep); "
    "false on hardware.",
    "checkpoint_every": "Save a checkpoint every this many episodes (0 = only at the end).",
    "max_sensor_age_s": "Stop the robot (zero Twist) when scan or pose is older than this [s].",
    "watchdog_period_s": "How often the sensor-age watchdog runs [s].",
    "safety_stop_distance": "Forbid forward motion when an obstacle is nearer than this [m] "
    "(0 = off; on for hardware).",
    "max_linear_speed": "Clamp of |v| sent to the base [m/s] (Turtlebot3 Burger: 0.22).",
    "max_angular_speed": "Clamp of |ω| sent to the base [rad/s] (Turtlebot3 Burger: 2.84).",
    "max_pose_jump_m": "With lockstep false: a pose farther than this from the previous one "
    "[m] is implausible; the robot stops and learns nothing until poses agree again (0 = off).",
    "swarm_key_file": "File holding the swarm key: every federated message is HMAC-SHA256 "
    "tagged with it and untagged or wrongly tagged ones are rejected; '' = off.",
    "transport": "How federated payloads travel: 'dds' (one reliable DDS sample each; "
    "simulation) or 'chunked' (acknowledged chunks for slow or lossy radio links: uploads on "
    "/fl_swarm/<upload>/chunks, downloads on /robot_<id>/fl_swarm/<download>/chunks). Every "
    "node of the swarm must use the same.",
    "transfer_deadline_s": "With transport 'chunked': seconds an upload may take before it is "
    "reported failed (counted and logged; the robot then waits for the round's close as when "
    "an upload is lost) [s].",
    "max_payload_bytes": "Largest federated payload this robot decodes or reassembles from "
    "chunks; a larger one is rejected (oversize) before it is parsed [B].",
}


def parameter_defaults() -> dict[str, Any]:
    """Every parameter's default, in declaration order (string arrays as lists)."""
    defaults = AgentNodeConfig()
    return {
        f.name: list(getattr(defaults, f.name))
        if f.name == "overrides"
        else getattr(defaults, f.name)
        for f in fields(AgentNodeConfig)
    }
