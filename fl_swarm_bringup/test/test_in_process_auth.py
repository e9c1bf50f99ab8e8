"""The in-process runner with a swarm key: same decisions, every message charged with its tag."""

import numpy as np
import torch

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_bringup import cli
from fl_swarm_bringup.in_process import InProcessSwarm, final_weights
from fl_swarm_msgs_py import wire
from fl_swarm_sim.arena import ArenaConfig

torch.set_num_threads(1)
TAG_OVERHEAD = wire.TAG_BYTES + len(f'"{wire.AUTH_HMAC_SHA256}"') - len("null")
"""A tagged payload's extra bytes: the tag, and "auth":"hmac-sha256" instead of "auth":null."""


def tiny_config() -> AgentConfig:
    return apply_overrides(
        AgentConfig(),
        [
            "seed=5",
            "training.num_robots=2",
            "training.episodes=2",
            "training.steps_per_episode=30",
            "network.hidden_sizes=[16,16]",
            "ddpg.batch_size=8",
            "ddpg.learning_starts=8",
            "federated.min_participants=2",
            "federated.sync_period=1",
            "federated.budget_bytes=0",
        ],
    )


def run(auth_key):
    config = tiny_config()
    swarm = InProcessSwarm(config, ArenaConfig(num_robots=2, seed=5), auth_key=auth_key)
    return swarm.run(max_steps=2_000)


def test_a_keyed_run_decides_the_same_and_charges_exactly_the_tagged_sizes():
    # Execute
    plain, keyed = run(None), run(b"s" * 32)
    # Assert: the key changes bytes, never decisions.
    assert [e.reward for e in plain.episodes] == [e.reward for e in keyed.episodes]
    weights = zip(final_weights(plain.controllers), final_weights(keyed.controllers), strict=True)
    for a, b in weights:
        assert all(np.array_equal(a[k], b[k]) for k in a)
    for p, k in zip(plain.controllers, keyed.controllers, strict=True):
        plain_rows, keyed_rows = p.ledger.rows(), k.ledger.rows()
        assert len(keyed_rows) == len(plain_rows) == 4  # two rounds, up and down
        for pr, kr in zip(plain_rows, keyed_rows, strict=True):
            assert kr["bytes"] == pr["bytes"] + TAG_OVERHEAD


def test_the_launcher_refuses_an_unusable_key_file(tmp_path, capsys):
    empty = tmp_path / "empty.key"
    empty.write_bytes(b"")
    argv = ["train", "--in-process", "--runs-dir", str(tmp_path), "--name", "r", "--robots", "2"]
    assert cli.main([*argv, "--swarm-key", str(empty)]) == 1
    err = capsys.readouterr().err
    assert "--swarm-key" in err and "is empty" in err
