"""The node set of a simulated graph run: one source for ``fl-swarm train`` and the launch file.

``fl-swarm train`` (graph mode) turns each :class:`NodeSpec` into a supervised process with the
command line ``ros2 run`` would execute (:func:`node_argv`); ``launch/sim_swarm.launch.py`` turns
the same specs into ``launch_ros.actions.Node`` actions. Both therefore start the same
executables with the same parameters.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from fl_swarm_agent.config import AgentConfig, flat_items
from fl_swarm_bringup.run_config import LaunchError, RunConfig
from fl_swarm_msgs_py.topics import robot_namespace

AGGREGATOR_RUN_SUBDIR = "aggregator"
"""Where in the run directory the aggregator keeps its ledger and checkpoints."""

DEFAULT_STEP_TIMEOUT_S: Final = 10.0
"""The sim node's ``step_timeout_s`` in a graph run: how long a lockstep step waits for every
agent's command (generous: an agent's update after an episode or a round may take seconds)."""

NODE_ENVIRONMENT: Final[Mapping[str, str]] = {"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
"""Environment of every node process of a graph run: one BLAS thread each (the nodes share
the machine's cores), and log lines as they happen."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the swarm: what ``ros2 run`` starts, where, with which parameters."""

    name: str
    """Unique within the run: the log file's and the supervisor's name for it."""
    package: str
    executable: str
    namespace: str | None
    parameters: Mapping[str, Any]
    restartable: bool
    """An aggregator or agent resumes from its checkpoints (``resume:=true``); the sim node's
    episodes cannot."""

    def start_parameters(self, *, resume: bool) -> dict[str, Any]:
        """The parameters this node starts with: a restartable node's also say whether it
        resumes from its checkpoints."""
        if self.restartable:
            return {**self.parameters, "resume": resume}
        return dict(self.parameters)


def learning_overrides(config: AgentConfig) -> list[str]:
    """The whole learning tree as dotted overrides, so every node gets the same values."""
    items = flat_items(config)
    return [
        f"{key}={json.dumps(list(v) if isinstance(v, tuple) else v)}" for key, v in items.items()
    ]


def graph_nodes(
    run: RunConfig,
    *,
    step_timeout_s: float,
    federated_params: Mapping[str, Any] | None = None,
    agent_params: Mapping[str, Any] | None = None,
) -> list[NodeSpec]:
    """The swarm's nodes: the sim node, the aggregator and one agent per robot, in that order.

    ``federated_params`` go to the aggregator and every agent (transport, swarm key, deadline),
    ``agent_params`` to the agents only (e.g. ``checkpoint_every``).
    """
    learning = run.learning
    overrides = learning_overrides(learning)
    federated = dict(federated_params or {})
    nodes = [
        NodeSpec(
            "sim_node",
            "fl_swarm_sim",
            "sim_node",
            None,
            {**dataclasses.asdict(run.sim), "step_timeout_s": step_timeout_s},
            restartable=False,
        ),
        NodeSpec(
            "aggregator_node",
            "fl_swarm_aggregator",
            "aggregator_node",
            None,
            {
                "overrides": overrides,
                "run_dir": str(run.run_dir / AGGREGATOR_RUN_SUBDIR),
                **federated,
            },
            restartable=True,
        ),
    ]
    for robot in range(learning.training.num_robots):
        params = {
            "robot_id": robot,
            "overrides": overrides,
            "run_dir": str(run.run_dir),
            "use_sim_time": True,
            **(agent_params or {}),
            **federated,
        }
        nodes.append(
            NodeSpec(
                f"agent_node_{robot}",
                "fl_swarm_agent",
                "agent_node",
                robot_namespace(robot),
                params,
                restartable=True,
            )
        )
    return nodes


def node_argv(
    package: str, executable: str, namespace: str | None, params: Mapping[str, Any]
) -> list[str]:
    """The command line ``ros2 run <package> <executable> --ros-args ...`` would execute."""
    from fl_swarm_msgs_py.executables import ExecutableNotFoundError, find_node_executable

    try:
        argv = [str(find_node_executable(package, executable)), "--ros-args"]
    except ExecutableNotFoundError as error:
        raise LaunchError(str(error)) from error
    if namespace:
        argv += ["-r", f"__ns:={namespace}"]
    for name, value in params.items():
        argv += ["-p", f"{name}:={ros_param_value(value)}"]
    return argv


def ros_param_value(value: Any) -> str:
    """``value`` as a ``-p name:=value`` command-line argument writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ",".join(f"'{item}'" for item in value) + "]"
    return str(value)
