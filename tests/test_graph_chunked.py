"""``fl-swarm train --transport chunked``: uploads and downloads go as acknowledged chunks, and
the graph still takes exactly the in-process runner's decisions (lockstep is deterministic).
The swarm learns with TD3 on two scans and the previous command, so the agent nodes' observation
and TD3's twin-critic payloads go through the graph too."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from fl_swarm_bringup import cli, training
from fl_swarm_bringup.reports import load_episodes, load_transfers

sys.path.insert(0, str(Path(__file__).resolve().parent))

from swarm_runs import final_weights, run_config

LEARNER_OPTIONS = (
    "ddpg.algorithm=td3",
    "observation.history=2",
    "observation.previous_action=true",
    "network.obs_dim=52",
)


def test_a_chunked_graph_takes_the_in_process_decisions(tmp_path):
    # Prepare
    options = LEARNER_OPTIONS
    graph, inproc = (
        run_config(tmp_path, "graph", 2, 2, 40, *options),
        run_config(tmp_path, "inproc", 2, 2, 40, *options),
    )

    # Execute
    training.train_graph(graph, resume=False, transport="chunked")
    training.train_in_process(inproc)

    # Assert: same rewards, weights and bytes; the federated payloads went as chunks.
    rewards = [
        [(e.robot_id, e.episode, e.reward) for e in load_episodes(r.run_dir)]
        for r in (graph, inproc)
    ]
    assert len(rewards[0]) == 4 and rewards[0] == rewards[1]
    for robot in range(2):
        a, b = (
            final_weights(graph.run_dir, graph.learning, robot),
            final_weights(inproc.run_dir, inproc.learning, robot),
        )
        assert all(np.array_equal(a[k], b[k]) for k in a), f"robot {robot} weights differ"
        assert "critic.q2.fc1.weight" in a and a["actor.fc1.weight"].shape[1] == 52
    transfers = [
        sorted((t.robot_id, t.direction, t.round, t.bytes) for t in load_transfers(r.run_dir))
        for r in (graph, inproc)
    ]
    assert transfers[0] and transfers[0] == transfers[1]
    logs = graph.run_dir / "logs"
    aggregator_log = (logs / "aggregator_node.log").read_text()
    assert "chunked transport" in aggregator_log and "failed within" not in aggregator_log
    for robot in range(2):
        agent_log = (logs / f"agent_node_{robot}.log").read_text()
        assert "upload of round 2 delivered on /fl_swarm/model_upload" in agent_log
        assert "merged GlobalModel of round 2" in agent_log


def test_in_process_runs_refuse_a_transport(tmp_path, capsys):
    code = cli.main(
        ["train", "--in-process", "--transport", "chunked", "--runs-dir", str(tmp_path)]
    )

    assert code == 1
    error = capsys.readouterr().err
    assert "--transport chunked" in error and "in-process run" in error
    assert not any(tmp_path.iterdir()), "nothing may be written for a refused run"
