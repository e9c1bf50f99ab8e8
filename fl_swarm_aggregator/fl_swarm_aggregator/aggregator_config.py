"""The aggregator node's parameters: names, defaults, descriptions and validation, without ROS.

:class:`AggregatorParams` is the parameter table (:mod:`fl_swarm_msgs_py.parameters`): the node
declares it with :func:`fl_swarm_msgs_py.parameters_ros.declare_parameters` (the descriptions
are what ``ros2 param describe`` shows), which reads the values once into this typed, validated
config; :meth:`AggregatorParams.agent_config` then loads the learning configuration (YAML plus
dotted overrides). Every error is an :class:`AggregatorConfigError` naming the parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fl_swarm_agent.agent_params import dotted_overrides, load_learning_config
from fl_swarm_agent.config import AgentConfig
from fl_swarm_msgs_py.parameters import (
    NodeParameters,
    ParameterError,
    at_least,
    finite_positive,
    parameter,
)
from fl_swarm_msgs_py.swarm_key import SwarmKey, optional_swarm_key, swarm_key_file_problem
from fl_swarm_msgs_py.transport import DDS, DEFAULT_TRANSFER_DEADLINE_S, is_transport
from fl_swarm_msgs_py.wire import DEFAULT_MAX_BYTES


class AggregatorConfigError(ParameterError):
    """A node parameter has a value the aggregator cannot run with; names the parameter."""


@dataclass(frozen=True)
class AggregatorParams(NodeParameters):
    """Typed parameters of ``aggregator_node``, one field per ROS parameter."""

    error = AggregatorConfigError

    config_file: str = parameter(
        "", "YAML file of the learning configuration (AgentConfig); '' = the defaults."
    )
    overrides: tuple[str, ...] = parameter(
        (),
        "Dotted overrides applied after config_file, e.g. "
        "['federated.strategy=flddpg', 'training.num_robots=4'].",
        dotted_overrides,
    )
    run_dir: str = parameter(
        "", "Directory for server_ledger.csv and aggregator/ checkpoints; '' = no files."
    )
    resume: bool = parameter(
        False, "Continue from the checkpoint in run_dir: the round after the last closed one."
    )
    poll_period_s: float = parameter(
        0.1, "Wall-clock seconds between round-timeout checks.", finite_positive
    )
    status_period_s: float = parameter(
        10.0, "Wall-clock seconds between one-line status logs.", finite_positive
    )
    swarm_key_file: str = parameter(
        "",
        "File holding the swarm key: every federated message is HMAC-SHA256 tagged with it and "
        "untagged or wrongly tagged ones are rejected (wire_auth_failed); '' = off.",
        swarm_key_file_problem,
    )
    transport: str = parameter(
        DDS,
        "How federated payloads travel: 'dds' (one reliable DDS sample each; simulation) or "
        "'chunked' (acknowledged chunks for slow or lossy radio links: uploads on "
        "/fl_swarm/<upload>/chunks, each robot's download on /robot_<id>/fl_swarm/<download>/"
        "chunks). Every node of the swarm must use the same.",
        is_transport,
    )
    transfer_deadline_s: float = parameter(
        DEFAULT_TRANSFER_DEADLINE_S,
        "With transport 'chunked': seconds a download to one robot may take before it is "
        "reported failed (counted, logged, in the status line) [s].",
        finite_positive,
    )
    max_payload_bytes: int = parameter(
        DEFAULT_MAX_BYTES,
        "Largest upload decoded or reassembled from chunks; a larger one is rejected "
        "(wire_oversize) before it is parsed [B].",
        at_least(1),
    )

    def validate(self) -> None:
        """Raise :class:`AggregatorConfigError` naming the first bad parameter."""
        super().validate()
        if self.resume and not self.run_dir:
            raise AggregatorConfigError(
                "parameter 'resume' is true but 'run_dir' is empty: there is nothing to resume"
            )

    def swarm_key(self) -> SwarmKey | None:
        """The key of ``swarm_key_file`` (None when it is ''); validation has loaded it once."""
        return optional_swarm_key(self.swarm_key_file)

    def agent_config(self) -> AgentConfig:
        """The learning configuration: ``config_file`` (or the defaults), then ``overrides``."""
        return load_learning_config(self.config_file, self.overrides, AggregatorConfigError)


def parameter_defaults() -> dict[str, Any]:
    """Parameter name → default value (its type is the parameter's type; arrays as lists)."""
    return AggregatorParams.defaults()


PARAMETER_DESCRIPTIONS: dict[str, str] = AggregatorParams.descriptions()
"""What ``ros2 param describe aggregator <name>`` shows."""
