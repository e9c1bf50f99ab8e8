"""The aggregator node's parameters: names, defaults, descriptions and validation, without ROS.

The node declares one ROS parameter per field of :class:`AggregatorParams` (described in
:data:`PARAMETER_DESCRIPTIONS`, what ``ros2 param describe`` shows), reads them once, and
builds this typed, validated config; :meth:`AggregatorParams.agent_config` then loads the
learning configuration (YAML plus dotted overrides). Every error is an
:class:`AggregatorConfigError` naming the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import yaml

from fl_swarm_agent.config import AgentConfig, ConfigError, apply_overrides, load_yaml
from fl_swarm_msgs_py.swarm_key import SwarmKey, SwarmKeyError, load_swarm_key
from fl_swarm_msgs_py.transport import DDS, DEFAULT_TRANSFER_DEADLINE_S, transport_parameter_problem
from fl_swarm_msgs_py.wire import DEFAULT_MAX_BYTES


class AggregatorConfigError(ValueError):
    """A node parameter has a value the aggregator cannot run with; names the parameter."""


@dataclass(frozen=True)
class AggregatorParams:
    """Typed parameters of ``aggregator_node``, one field per ROS parameter."""

    config_file: str = ""
    """YAML file of the learning configuration (AgentConfig); '' = the defaults."""
    overrides: tuple[str, ...] = ()
    """Dotted overrides applied after ``config_file``, e.g. ``federated.strategy=flddpg``."""
    run_dir: str = ""
    """Directory for the ledger CSV and checkpoints; '' = write no files."""
    resume: bool = False
    """Continue from the checkpoint in ``run_dir`` (the round after the last closed one)."""
    poll_period_s: float = 0.1
    """Wall-clock seconds between checks of the round timeout."""
    status_period_s: float = 10.0
    """Wall-clock seconds between one-line status logs."""
    swarm_key_file: str = ""
    """File holding the swarm key that tags and verifies every federated message; '' = off."""
    transport: str = DDS
    """How federated payloads travel: 'dds' or 'chunked' (see :mod:`fl_swarm_msgs_py.transport`)."""
    transfer_deadline_s: float = DEFAULT_TRANSFER_DEADLINE_S
    """With 'chunked': seconds a download to one robot may take before it counts as failed."""
    max_payload_bytes: int = DEFAULT_MAX_BYTES
    """Largest upload decoded or reassembled from chunks; a larger one is ``wire_oversize``."""

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> AggregatorParams:
        """Build and validate from parameter values; unknown names are an error."""
        known = {f.name for f in fields(cls)}
        if unknown := sorted(set(values) - known):
            raise AggregatorConfigError(f"unknown parameter(s): {unknown}")
        data = dict(values)
        if "overrides" in data:
            overrides = data["overrides"]
            if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides):
                raise AggregatorConfigError(
                    f"parameter 'overrides' must be a list of strings, got {overrides!r}"
                )
            data["overrides"] = tuple(overrides)
        params = cls(**data)
        params.validate()
        return params

    def validate(self) -> None:
        """Raise :class:`AggregatorConfigError` naming the first bad parameter."""
        for name in ("poll_period_s", "status_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise AggregatorConfigError(
                    f"parameter '{name}' must be a finite number > 0, got {value}"
                )
        if self.resume and not self.run_dir:
            raise AggregatorConfigError(
                "parameter 'resume' is true but 'run_dir' is empty: there is nothing to resume"
            )
        for override in self.overrides:
            if "=" not in override:
                raise AggregatorConfigError(
                    f"parameter 'overrides': {override!r} must look like 'section.key=value'"
                )
        problem = transport_parameter_problem(self.transport, self.transfer_deadline_s)
        if problem is not None:
            raise AggregatorConfigError(problem)
        if self.max_payload_bytes < 1:
            raise AggregatorConfigError(
                f"parameter 'max_payload_bytes' must be >= 1, got {self.max_payload_bytes}"
            )
        self.swarm_key()

    def swarm_key(self) -> SwarmKey | None:
        """The key of ``swarm_key_file`` (None when it is ''); an error naming the parameter."""
        if not self.swarm_key_file:
            return None
        try:
            return load_swarm_key(self.swarm_key_file)
        except SwarmKeyError as exc:
            raise AggregatorConfigError(f"parameter 'swarm_key_file': {exc}") from exc

    def agent_config(self) -> AgentConfig:
        """The learning configuration: ``config_file`` (or the defaults), then ``overrides``."""
        if self.config_file:
            try:
                base = load_yaml(self.config_file)
            except (OSError, yaml.YAMLError, ConfigError) as exc:
                raise AggregatorConfigError(f"parameter 'config_file': {exc}") from exc
        else:
            base = AgentConfig()
        try:
            return apply_overrides(base, self.overrides)
        except (ConfigError, yaml.YAMLError) as exc:
            raise AggregatorConfigError(f"parameter 'overrides': {exc}") from exc


def parameter_defaults() -> dict[str, Any]:
    """Parameter name → default value (its type is the parameter's type)."""
    defaults = AggregatorParams()
    return {f.name: getattr(defaults, f.name) for f in fields(AggregatorParams)}


PARAMETER_DESCRIPTIONS = {
    "config_file": "YAML file of the learning configuration (AgentConfig); '' = the defaults.",
    "overrides": (
        "Dotted overrides applied after config_file, e.g. "
        "['federated.strategy=flddpg', 'training.num_robots=4']."
    ),
    "run_dir": "Directory for server_ledger.csv and aggregator/ checkpoints; '' = no files.",
    "resume": "Continue from the checkpoint in run_dir: the round after the last closed one.",
    "poll_period_s": "Wall-clock seconds between round-timeout checks.",
    "status_period_s": "Wall-clock seconds between one-line status logs.",
    "swarm_key_file": (
        "File holding the swarm key: every federated message is HMAC-SHA256 tagged with it and "
        "untagged or wrongly tagged ones are rejected (wire_auth_failed); '' = off."
    ),
    "transport": (
        "How federated payloads travel: 'dds' (one reliable DDS sample each; simulation) or "
        "'chunked' (acknowledged chunks for slow or lossy radio links: uploads on "
        "/fl_swarm/<upload>/chunks, each robot's download on /robot_<id>/fl_swarm/<download>/"
        "chunks). Every node of the swarm must use the same."
    ),
    "transfer_deadline_s": (
        "With transport 'chunked': seconds a download to one robot may take before it is "
        "reported failed (counted, logged, in the status line) [s]."
    ),
    "max_payload_bytes": (
        "Largest upload decoded or reassembled from chunks; a larger one is rejected "
        "(wire_oversize) before it is parsed [B]."
    ),
}
"""What ``ros2 param describe aggregator <name>`` shows."""
