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
from pathlib import Path
from typing import Any, Final

from fl_swarm_agent.config import AgentConfig, flat_items
from fl_swarm_bringup.run_config import LaunchError, RunConfig
from fl_swarm_msgs_py.topics import robot_namespace

RECORDER_NODE = "recorder_node"
SIM_NODE = "sim_node"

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


@dataclass(frozen=True)
class RecordingRequest:
    """A recorder node for the graph: where its MCAP goes, its size cap, the file it writes
    once it hears every command writer (the launcher holds the sim back until then) and the one
    it keeps its progress in (the launcher waits for the last step before stopping it)."""

    path: Path
    max_megabytes: float
    ready_file: Path
    progress_file: Path


def recorder_parameters(run: RunConfig, recording: RecordingRequest) -> dict[str, Any]:
    """The recorder node's parameters for ``run``: its robots, layout and metadata (what a
    reader needs to draw the recording, :func:`fl_swarm_bringup.recording.arena_metadata`)."""
    # Imported here: the recording module brings mcap and rosbags, which a launch without a
    # recorder never needs.
    from fl_swarm_bringup.recording import arena_metadata
    from fl_swarm_sim.layouts import load_layout

    metadata = {
        **arena_metadata(load_layout(run.sim.layout), run.sim.to_arena_config()),
        "source": "graph run",
        "run": run.run_dir.name,
        "robots": str(run.learning.training.num_robots),
        "strategy": run.learning.federated.strategy,
        "seed": str(run.learning.seed),
    }
    return {
        "path": str(recording.path),
        "num_robots": run.learning.training.num_robots,
        "layout": run.sim.layout,
        "max_megabytes": recording.max_megabytes,
        "lockstep": run.sim.mode == "lockstep",
        "metadata": json.dumps(metadata),
        "ready_file": str(recording.ready_file),
        "progress_file": str(recording.progress_file),
        "use_sim_time": True,
    }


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
    recording: RecordingRequest | None = None,
) -> list[NodeSpec]:
    """The swarm's nodes: the sim node, the aggregator and one agent per robot, in that order,
    then the recorder node if ``recording``.

    ``federated_params`` go to the aggregator and every agent (transport, swarm key, deadline),
    ``agent_params`` to the agents only (e.g. ``checkpoint_every``). With a recorder, the sim
    waits for two subscribers (agent and recorder) on every robot's scan and pose before step 1.
    """
    learning = run.learning
    overrides = learning_overrides(learning)
    federated = dict(federated_params or {})
    nodes = [
        NodeSpec(
            SIM_NODE,
            "fl_swarm_sim",
            "sim_node",
            None,
            {
                **dataclasses.asdict(run.sim),
                "step_timeout_s": step_timeout_s,
                **({"start_subscribers": 2} if recording is not None else {}),
            },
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
    if recording is not None:
        nodes.append(
            NodeSpec(
                RECORDER_NODE,
                "fl_swarm_bringup",
                "recorder_node",
                None,
                recorder_parameters(run, recording),
                restartable=False,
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
    if isinstance(value, str) and value and _yaml_reads(value) != value:
        # rcl reads the value as YAML: a JSON text would be a mapping; quote it as a string.
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def _yaml_reads(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return None
