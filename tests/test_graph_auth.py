"""``fl-swarm train --swarm-key``: the graph and the in-process runner, both authenticated,
take the same decisions and charge the same bytes (the tagged sizes: test_in_process_auth)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from fl_swarm_bringup import training
from fl_swarm_bringup.reports import load_episodes, load_transfers

sys.path.insert(0, str(Path(__file__).resolve().parent))

from swarm_runs import run_config

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_an_authenticated_graph_matches_the_authenticated_in_process_run(tmp_path):
    # Prepare
    key = tmp_path / "swarm.key"
    key.write_bytes(b"graph swarm key, 32 bytes long!!")
    key.chmod(0o600)
    graph, inproc = (
        run_config(tmp_path, "graph", 2, 2, 40),
        run_config(tmp_path, "inproc", 2, 2, 40),
    )
    # Execute
    training.train_graph(graph, resume=False, swarm_key_file=str(key))
    training.train_in_process(inproc, swarm_key_file=str(key))
    # Assert: same rewards, same bytes, and those are the tagged sizes.
    rewards = [
        [(e.robot_id, e.episode, e.reward) for e in load_episodes(r.run_dir)]
        for r in (graph, inproc)
    ]
    assert len(rewards[0]) == 4 and rewards[0] == rewards[1]
    transfers = [
        sorted((t.robot_id, t.direction, t.round, t.bytes) for t in load_transfers(r.run_dir))
        for r in (graph, inproc)
    ]
    assert transfers[0] and transfers[0] == transfers[1]
    log = (graph.run_dir / "logs" / "aggregator_node.log").read_text()
    assert "federated messages authenticated" in log and "auth_failed" not in log
