"""Policy packages: the actor and the configuration it needs, and what a robot takes from it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.policy_package import (
    PolicyError,
    driving_config,
    is_policy_package,
    load_policy,
    policy_differences,
    save_policy,
)

TRAINED_WITH = ["ddpg.algorithm=td3", "observation.previous_action=true", "network.obs_dim=28"]


def test_a_package_round_trips_the_actor_and_the_configuration(tmp_path: Path) -> None:
    # Prepare
    config = apply_overrides(AgentConfig(), [*TRAINED_WITH, "seed=4"])
    agent = DDPGAgent(config)

    # Execute
    save_policy(tmp_path / "p", config, agent.get_actor_weights(), {"layout": "train_4x4"})
    package = load_policy(tmp_path / "p")

    # Assert: the paper-size actor alone (~1.1 MB), bit for bit, and the whole configuration.
    assert is_policy_package(tmp_path / "p") and not is_policy_package(tmp_path)
    assert package.learning == config and package.sim == {"layout": "train_4x4"}
    actor = agent.get_actor_weights()
    assert list(package.weights) == sorted(actor)
    assert all(np.array_equal(package.weights[k], actor[k]) for k in actor)
    assert (tmp_path / "p" / "actor.safetensors").stat().st_size < 1.2e6
    driver = DDPGAgent(config, robot_id=3)
    driver.set_weights(package.weights, targets_too=True)
    obs = np.random.default_rng(0).uniform(size=28).astype(np.float32)
    assert np.array_equal(driver.policy(obs), agent.policy(obs))


def test_a_robot_driving_a_package_takes_its_inputs_and_keeps_its_own_settings(
    tmp_path: Path,
) -> None:
    policy = load_policy(_saved(tmp_path))
    robot = apply_overrides(AgentConfig(), ["reward.collision_distance=0.25", "seed=9"])

    driving = driving_config(robot, policy)

    assert driving.network.obs_dim == 28 and driving.observation.previous_action
    assert driving.ddpg.algorithm == "td3"
    assert driving.reward.collision_distance == 0.25 and driving.seed == 9
    assert set(policy_differences(robot, policy)) == {
        "network.obs_dim: 26 -> 28",
        "observation.previous_action: False -> True",
        "ddpg.algorithm: 'ddpg' -> 'td3'",
    }


def _saved(path: Path) -> Path:
    config = apply_overrides(AgentConfig(), TRAINED_WITH)
    return save_policy(path, config, DDPGAgent(config).get_actor_weights())


def test_what_is_not_a_package_is_refused_saying_why(tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match="not a policy package"):
        load_policy(tmp_path)
    _saved(tmp_path / "p")
    (tmp_path / "p" / "policy.yaml").write_text("format: something-else\n")
    with pytest.raises(PolicyError, match="not an fl-swarm-policy file"):
        load_policy(tmp_path / "p")
    with pytest.raises(PolicyError, match="actor's tensors"):
        save_policy(tmp_path / "q", AgentConfig(), {"critic.fc1.weight": np.zeros(2)})
