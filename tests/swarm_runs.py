"""Small graph runs for end-to-end tests: configurations, checkpoints, the nodes' commands.

:func:`graph_specs` gives the launcher's own process specs, so a test can start the swarm
under its own :class:`~fl_swarm_bringup.supervisor.Supervisor` and kill single nodes, which the
supervisor then restarts as the launcher's does (``resume:=true``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.robot import CONTROLLER_STATE_FILE
from fl_swarm_agent.run_artifacts import latest_checkpoint
from fl_swarm_aggregator.server_checkpoint import ROUNDS_CSV
from fl_swarm_bringup import cli, training
from fl_swarm_bringup.run_config import RunConfig, prepare_run_dir, resolve_config
from fl_swarm_bringup.supervisor import ProcessSpec
from fl_swarm_msgs_py.transport import DDS

TINY = [
    "network.hidden_sizes=[32,32]",
    "ddpg.batch_size=16",
    "ddpg.learning_starts=16",
    "federated.budget_bytes=0",
    "federated.sync_period=1",
    "federated.round_timeout_s=20.0",
]
"""test_graph.py's learning configuration: tiny networks, a round after every episode."""


def train_argv(
    tmp_path: Path, name: str, robots: int, episodes: int, steps: int, *extra: str
) -> list[str]:
    """``fl-swarm`` arguments of a seed-7 graph run ``tmp_path/name`` of ``TINY`` + ``extra``."""
    argv = ["train", "--robots", str(robots), "--episodes", str(episodes), "--steps", str(steps)]
    argv += ["--seed", "7", "--runs-dir", str(tmp_path), "--name", name]
    return argv + [item for override in (*TINY, *extra) for item in ("--set", override)]


def run_config(
    tmp_path: Path, name: str, robots: int, episodes: int, steps: int, *extra: str
) -> RunConfig:
    """A prepared run directory ``tmp_path/name`` for a seed-7 run of ``TINY`` + ``extra``."""
    argv = train_argv(tmp_path, name, robots, episodes, steps, *extra)
    run = resolve_config(cli.build_parser().parse_args(argv))
    prepare_run_dir(run, resume=False)
    return run


RUN_FILES = (
    "config.yaml",
    "episodes.csv",
    "communication.csv",
    "summary.json",
    "reward_curve.png",
    "robot_rewards.png",
    "bytes.png",
    "outcomes.png",
)
"""What every finished run directory holds at its top, in-process or through the graph."""
GRAPH_RUN_FILES = (
    "aggregator/rounds.csv",
    "aggregator/server_ledger.csv",
    "logs/sim_node.log",
    "logs/aggregator_node.log",
)
"""What a graph run adds: the aggregator's journals and one log per process."""


def missing_run_files(run_dir: Path, robots: int, *, graph: bool) -> list[str]:
    """The files of a finished run (:data:`RUN_FILES`, per robot its episodes, transfers,
    latest checkpoint and TensorBoard events; a graph run's :data:`GRAPH_RUN_FILES` and agent
    logs) that ``run_dir`` lacks."""
    wanted = [*RUN_FILES, *(GRAPH_RUN_FILES if graph else ())]
    for robot in range(robots):
        wanted += [f"robot_{robot}/{n}" for n in ("episodes.csv", "communication.csv")]
        wanted.append(f"robot_{robot}/checkpoints/latest")
        if graph:
            wanted.append(f"logs/agent_node_{robot}.log")
    missing = [name for name in wanted if not (run_dir / name).is_file()]
    missing += [
        f"robot_{robot}/tensorboard/events.out.tfevents.*"
        for robot in range(robots)
        if not list((run_dir / f"robot_{robot}" / "tensorboard").glob("events.out.tfevents.*"))
    ]
    return missing


def final_weights(run_dir: Path, config: AgentConfig, robot: int) -> dict[str, np.ndarray]:
    """Actor and critic of ``robot``'s latest checkpoint."""
    checkpoint = latest_checkpoint(run_dir, robot)
    assert checkpoint is not None, f"robot {robot} left no checkpoint"
    agent = DDPGAgent(config, robot_id=robot)
    agent.load(str(checkpoint), restore_global_rng=False)
    return dict(agent.get_weights())


def latest_episodes_done(run_dir: Path, robot: int) -> int:
    """``episodes_done`` of ``robot``'s latest checkpoint (0 without one)."""
    latest = latest_checkpoint(run_dir, robot)
    if latest is None:
        return 0
    return int(json.loads((latest / CONTROLLER_STATE_FILE).read_text())["episodes_done"])


def training_over(run: RunConfig) -> bool:
    """Every robot has written its final checkpoint (the launcher then stops the nodes)."""
    episodes = run.learning.training.episodes
    robots = range(run.learning.training.num_robots)
    return all(latest_episodes_done(run.run_dir, robot) >= episodes for robot in robots)


def closed_rounds(run_dir: Path) -> list[dict[str, str]]:
    """The aggregator's ``rounds.csv`` rows so far (``reason``, ``contributors``, ``missing``:
    space-separated robot ids), without a last line still being written."""
    path = run_dir / "aggregator" / ROUNDS_CSV
    if not path.is_file():
        return []
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    return [row for row in rows if row.get("arrivals_s") is not None]


def graph_specs(
    run: RunConfig, step_timeout_s: float = 0.5, **agent_params: Any
) -> list[ProcessSpec]:
    """The launcher's specs of the run's processes (``training.graph_specs``, over DDS, sim
    step timeout ``step_timeout_s``), with ``agent_params`` added to each agent's command and
    its restart command (``resume:=true``)."""
    specs = training.graph_specs(
        run, resume=False, step_timeout_s=step_timeout_s, federated_params={"transport": DDS}
    )
    extra = [item for k, v in agent_params.items() for item in ("-p", f"{k}:={v}")]
    return [
        dataclasses.replace(
            spec,
            argv=[*spec.argv, *extra],
            restart_argv=None if spec.restart_argv is None else [*spec.restart_argv, *extra],
        )
        if spec.name.startswith("agent_node_")
        else spec
        for spec in specs
    ]
