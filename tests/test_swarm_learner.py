"""The batched learner of ``benchmarks/bench_learning.py`` equals N independent learners."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from fl_swarm_agent.config import AgentConfig, from_dict
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.replay_buffer import Transition

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from swarm_learner import SwarmLearner

MakeConfig = Callable[..., AgentConfig]


@pytest.fixture
def make_config() -> MakeConfig:
    """Small networks and batches, as the agent package's tests use."""

    def small_config(**sections: dict[str, Any]) -> AgentConfig:
        data: dict[str, dict[str, Any]] = {
            "network": {"hidden_sizes": [32, 32]},
            "ddpg": {"batch_size": 16, "learning_starts": 16},
            "replay": {"capacity": 256},
        }
        for name, values in sections.items():
            data.setdefault(name, {}).update(values)
        return from_dict(data)

    return small_config


def _step_all(agents: list[DDPGAgent], streams: list[np.random.Generator]) -> None:
    for agent, stream in zip(agents, streams, strict=True):
        obs = stream.uniform(size=26)
        action = agent.act(obs)
        next_obs = stream.uniform(size=26)
        terminated = bool(stream.random() < 0.05)
        agent.observe(Transition(obs, action, float(next_obs[0] - action[0]), next_obs, terminated))


@pytest.mark.parametrize(
    ("target_update", "penalty"), [("hard", 0.0), ("polyak", 0.0), ("hard", 0.01)]
)
def test_batched_updates_equal_independent_learners(
    make_config: MakeConfig, target_update: str, penalty: float
) -> None:
    # Prepare
    torch.set_num_threads(1)
    config = make_config(
        ddpg={
            "train_every": 2,
            "target_update": target_update,
            "actor_preactivation_penalty": penalty,
        }
    )
    independent = [DDPGAgent(config, robot_id=i) for i in range(3)]
    together = [DDPGAgent(config, robot_id=i) for i in range(3)]
    swarm = SwarmLearner(together)
    streams_a = [np.random.default_rng(i) for i in range(3)]
    streams_b = [np.random.default_rng(i) for i in range(3)]

    # Execute
    for _ in range(70):
        _step_all(independent, streams_a)
        for agent in independent:
            agent.update()
        _step_all(together, streams_b)
        swarm.update()

    # Assert
    for a, b in zip(independent, together, strict=True):
        assert a.updates == b.updates > 20
        wa, wb = a.get_weights(), b.get_weights()
        for name in wa:
            np.testing.assert_allclose(wa[name], wb[name], atol=1e-5, err_msg=name)
        for x, y in zip(a.target_critic.parameters(), b.target_critic.parameters(), strict=True):
            torch.testing.assert_close(x, y, atol=1e-5, rtol=0)
    assert not np.allclose(
        together[0].get_weights()["actor.fc1.weight"], together[1].get_weights()["actor.fc1.weight"]
    )


def test_agents_see_swarm_weights_and_checkpoint_after_sync(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # Prepare
    config = make_config(ddpg={"train_every": 1})
    agents = [DDPGAgent(config, robot_id=i) for i in range(2)]
    swarm = SwarmLearner(agents)
    streams = [np.random.default_rng(i) for i in range(2)]
    for _ in range(30):
        _step_all(agents, streams)
        swarm.update()

    # Execute: weights written through the agent API land in the stacked tensors.
    weights = agents[1].get_weights()
    agents[1].set_weights({k: np.zeros_like(v) for k, v in weights.items()})
    swarm.sync_optimizers_to_agents()
    agents[0].save(str(tmp_path / "ck"))
    resumed = DDPGAgent(config, robot_id=0)
    resumed.load(str(tmp_path / "ck"))

    # Assert
    assert float(swarm.actor[0][1].detach().abs().sum()) == 0.0
    assert resumed.actor_optimizer.state_dict()["state"][0]["step"] == agents[0].updates
    r, a = resumed.get_weights(), agents[0].get_weights()
    assert all(np.array_equal(r[k], a[k]) for k in r)
