"""``fl-swarm train --swarm-key``: the graph and the in-process runner, both authenticated,
take the same decisions and charge the same bytes (the tagged sizes: test_in_process_auth)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fl_swarm_sim import launcher
from fl_swarm_sim.reports import load_episodes, load_transfers

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TINY = [
    "network.hidden_sizes=[32,32]",
    "ddpg.batch_size=16",
    "ddpg.learning_starts=16",
    "federated.budget_bytes=0",
    "federated.sync_period=1",
    "federated.round_timeout_s=20.0",
]


def run_config(tmp_path: Path, name: str) -> launcher.RunConfig:
    argv = ["train", "--robots", "2", "--episodes", "2", "--steps", "40", "--seed", "7"]
    argv += ["--runs-dir", str(tmp_path), "--name", name]
    argv += [item for override in TINY for item in ("--set", override)]
    run = launcher.resolve_config(launcher.build_parser().parse_args(argv))
    launcher.prepare_run_dir(run, resume=False)
    return run


def test_an_authenticated_graph_matches_the_authenticated_in_process_run(tmp_path):
    # Prepare
    key = tmp_path / "swarm.key"
    key.write_bytes(b"graph swarm key, 32 bytes long!!")
    key.chmod(0o600)
    graph, inproc = run_config(tmp_path, "graph"), run_config(tmp_path, "inproc")
    # Execute
    launcher.train_graph(graph, resume=False, swarm_key_file=str(key))
    launcher.train_in_process(inproc, swarm_key_file=str(key))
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
