"""The agent node's parameters: names, defaults, descriptions and validation, without ROS.

:class:`AgentNodeConfig` is the parameter table (:mod:`fl_swarm_msgs_py.parameters`): the node
declares it with :func:`fl_swarm_msgs_py.parameters_ros.declare_parameters`, which reads the
values once into this typed, validated config; a bad value raises :class:`ParameterError` naming
the parameter, and the node exits non-zero with that message.

:func:`load_learning_config` turns the ``config_file`` and ``overrides`` parameters the agent and
the aggregator share into the learning configuration.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fl_swarm_agent.config import AgentConfig, ConfigError, apply_overrides, load_yaml
from fl_swarm_msgs_py import parameters
from fl_swarm_msgs_py.parameters import (
    NodeParameters,
    at_least,
    finite_at_least_zero,
    finite_positive,
    one_of,
    parameter,
)
from fl_swarm_msgs_py.swarm_key import SwarmKey, optional_swarm_key, swarm_key_file_problem
from fl_swarm_msgs_py.transport import DDS, DEFAULT_TRANSFER_DEADLINE_S, is_transport
from fl_swarm_msgs_py.wire import DEFAULT_MAX_BYTES

MODES = ("train", "eval")


class ParameterError(parameters.ParameterError):
    """A node parameter has a value the agent cannot run with."""


def existing_file(path: str) -> str | None:
    """'' or the path of a file."""
    return None if not path or Path(path).is_file() else f": no such file {path!r}"


def existing_checkpoint(path: str) -> str | None:
    """'' or a directory: a checkpoint is one (fl_swarm_agent.checkpoint); loading checks the
    rest."""
    return None if not path or Path(path).is_dir() else f": no such checkpoint directory {path!r}"


def dotted_overrides(overrides: Sequence[str]) -> str | None:
    """Every override of the learning configuration looks like ``section.key=value``."""
    for override in overrides:
        if "=" not in override:
            return f": {override!r} must look like 'section.key=value'"
    return None


def load_learning_config(
    config_file: str, overrides: Sequence[str], error: type[parameters.ParameterError]
) -> AgentConfig:
    """The learning configuration of a node's ``config_file`` (or the defaults) and its
    ``overrides``; ``error`` naming the parameter that is wrong."""
    if config_file:
        try:
            base = load_yaml(config_file)
        except (OSError, yaml.YAMLError, ConfigError) as exc:
            raise error(f"parameter 'config_file': {exc}") from exc
    else:
        base = AgentConfig()
    try:
        return apply_overrides(base, overrides)
    except (ConfigError, yaml.YAMLError) as exc:
        raise error(f"parameter 'overrides': {exc}") from exc


@dataclass(frozen=True)
class AgentNodeConfig(NodeParameters):
    """Typed, validated parameters of ``agent_node``, one field per ROS parameter."""

    error = ParameterError

    robot_id: int = parameter(
        0, "This robot's id: its seed offset and its id in federated messages.", at_least(0)
    )
    mode: str = parameter(
        "train",
        "'train' (learn with the configured strategy) or 'eval' (run 'policy', no learning).",
        one_of(MODES),
    )
    config_file: str = parameter(
        "",
        "YAML learning configuration (see fl_swarm_agent/config/default.yaml); '' = defaults.",
        existing_file,
    )
    overrides: tuple[str, ...] = parameter(
        (),
        "Dotted overrides of the learning configuration, e.g. ['ddpg.batch_size=256'].",
        dotted_overrides,
    )
    run_dir: str = parameter(
        "",
        "Directory for this robot's episode and communication CSVs, checkpoints, "
        "TensorBoard events; '' = write nothing.",
    )
    policy: str = parameter(
        "",
        "Checkpoint directory to load (e.g. <run>/robot_<i>/checkpoints/robot_<i>_ep.../) or "
        "a policy package (actor.safetensors + policy.yaml, e.g. the shipped one): the policy "
        "in eval mode, a warm start in train mode. A package also sets the network and "
        "observation it was trained with.",
        existing_checkpoint,
    )
    resume: bool = parameter(False, "Continue from this robot's latest checkpoint in run_dir.")
    lockstep: bool = parameter(
        True,
        "Answer every scan on cmd_vel_stamped with its stamp (the sim's lockstep); "
        "false on hardware.",
    )
    checkpoint_every: int = parameter(
        10,
        "Save a checkpoint every this many episodes (0 = only at the end).",
        at_least(0, " (0 = only at the end)"),
    )
    max_sensor_age_s: float = parameter(
        0.5,
        "Stop the robot (zero Twist) when scan or pose is older than this [s].",
        finite_positive,
    )
    watchdog_period_s: float = parameter(
        0.05, "How often the sensor-age watchdog runs [s].", finite_positive
    )
    safety_stop_distance: float = parameter(
        0.0,
        "Forbid forward motion when an obstacle is nearer than this [m] "
        "(0 = off; on for hardware).",
        finite_at_least_zero(" (0 = off)"),
    )
    max_linear_speed: float = parameter(
        0.22, "Clamp of |v| sent to the base [m/s] (Turtlebot3 Burger: 0.22).", finite_positive
    )
    max_angular_speed: float = parameter(
        2.84, "Clamp of |ω| sent to the base [rad/s] (Turtlebot3 Burger: 2.84).", finite_positive
    )
    max_pose_jump_m: float = parameter(
        0.5,
        "With lockstep false: a pose farther than this from the previous one [m] is "
        "implausible; the robot stops and learns nothing until poses agree again (0 = off).",
        finite_at_least_zero(" (0 = off)"),
    )
    swarm_key_file: str = parameter(
        "",
        "File holding the swarm key: every federated message is HMAC-SHA256 tagged with it and "
        "untagged or wrongly tagged ones are rejected; '' = off.",
        swarm_key_file_problem,
    )
    transport: str = parameter(
        DDS,
        "How federated payloads travel: 'dds' (one reliable DDS sample each; simulation) or "
        "'chunked' (acknowledged chunks for slow or lossy radio links: uploads on "
        "/fl_swarm/<upload>/chunks, downloads on /robot_<id>/fl_swarm/<download>/chunks). "
        "Every node of the swarm must use the same.",
        is_transport,
    )
    transfer_deadline_s: float = parameter(
        DEFAULT_TRANSFER_DEADLINE_S,
        "With transport 'chunked': seconds an upload may take before it is reported failed "
        "(counted and logged; the robot then waits for the round's close as when an upload is "
        "lost) [s].",
        finite_positive,
    )
    max_payload_bytes: int = parameter(
        DEFAULT_MAX_BYTES,
        "Largest federated payload this robot decodes or reassembles from chunks; a larger one "
        "is rejected (oversize) before it is parsed [B].",
        at_least(1),
    )

    def validate(self) -> None:
        super().validate()
        if self.mode == "eval" and not self.policy:
            raise ParameterError(
                "parameter 'policy' (a checkpoint directory) is required in eval mode"
            )
        if self.resume and not self.run_dir:
            raise ParameterError("parameter 'resume' needs 'run_dir' (where the checkpoints are)")

    def swarm_key(self) -> SwarmKey | None:
        """The key of ``swarm_key_file`` (None when it is ''); validation has loaded it once."""
        return optional_swarm_key(self.swarm_key_file)

    def learning_config(self) -> AgentConfig:
        """The learning configuration: ``config_file`` (or the defaults) plus ``overrides``."""
        return load_learning_config(self.config_file, self.overrides, ParameterError)


PARAMETER_DESCRIPTIONS: dict[str, str] = AgentNodeConfig.descriptions()


def parameter_defaults() -> dict[str, Any]:
    """Every parameter's default, in declaration order (string arrays as lists)."""
    return AgentNodeConfig.defaults()
