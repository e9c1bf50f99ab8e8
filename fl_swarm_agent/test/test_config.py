from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from fl_swarm_agent.config import (
    DEFAULT_YAML_PATH,
    AgentConfig,
    ConfigError,
    apply_overrides,
    flat_docs,
    flat_items,
    from_dict,
    load_yaml,
    render_yaml,
    to_dict,
)


def test_defaults_are_the_paper_table() -> None:
    # Execute
    config = AgentConfig()

    # Assert
    assert config.training.episodes == 120
    assert config.training.steps_per_episode == 1024
    assert config.training.num_robots == 4
    assert config.ddpg.gamma == 0.99
    assert config.federated.soft_update_tau == 0.5
    assert config.reward.goal_reward == 100.0
    assert config.reward.collision_penalty == -100.0
    assert config.reward.progress_factor == 4.0
    assert config.reward.approach_lambda == math.log(2.0)
    assert config.network.action_high == (0.25, math.pi / 2)


def test_shipped_yaml_equals_dataclass_defaults() -> None:
    # Execute
    loaded = load_yaml(DEFAULT_YAML_PATH)
    raw = yaml.safe_load(DEFAULT_YAML_PATH.read_text(encoding="utf-8"))

    # Assert
    assert loaded == AgentConfig()
    assert raw == to_dict(AgentConfig())
    assert DEFAULT_YAML_PATH.read_text(encoding="utf-8") == render_yaml()


def test_every_field_has_a_docstring() -> None:
    # Execute
    docs = flat_docs()

    # Assert
    assert set(docs) == set(flat_items(AgentConfig()))
    assert all(docs.values()), [k for k, v in docs.items() if not v]


def test_dotted_overrides_from_strings_and_mapping() -> None:
    # Execute
    from_cli = apply_overrides(AgentConfig(), ["ddpg.batch_size=256", "network.head=[tanh, tanh]"])
    from_params = apply_overrides(AgentConfig(), {"federated.strategy": "seddpg"})

    # Assert
    assert from_cli.ddpg.batch_size == 256
    assert from_cli.network.head == ("tanh", "tanh")
    assert from_params.federated.strategy == "seddpg"
    assert AgentConfig().ddpg.batch_size == 512


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"ddpg": {"batch_sise": 3}}, "ddpg.batch_sise"),
        ({"ddpg": {"batch_size": "large"}}, "ddpg.batch_size: expected an int"),
        ({"ddpg": {"batch_size": 2.5}}, "ddpg.batch_size: expected an int"),
        ({"federated": {"weighted_by_samples": 1}}, "expected a bool"),
        ({"federated": {"strategy": "fedprox"}}, "federated.strategy: expected one of"),
        ({"network": {"action_low": [0.0]}}, "network.action_low has 1 entries"),
        ({"ddpg": {"gamma": 1.5}}, "ddpg.gamma must be in [0, 1]"),
        ({"bogus": {}}, "unknown key(s) bogus"),
    ],
)
def test_bad_values_are_rejected_with_the_key(data: dict[str, object], fragment: str) -> None:
    # Execute / Assert
    with pytest.raises(ConfigError) as info:
        from_dict(data)
    assert fragment in str(info.value)


def test_override_of_unknown_key_is_rejected() -> None:
    with pytest.raises(ConfigError, match=r"unknown key 'ddpg\.lr'"):
        apply_overrides(AgentConfig(), ["ddpg.lr=0.1"])


def test_yaml_file_with_a_subset(tmp_path: Path) -> None:
    # Prepare
    path = tmp_path / "pendulum.yaml"
    path.write_text(
        "network:\n  obs_dim: 3\n  action_dim: 1\n  action_low: [-2]\n"
        "  action_high: [2]\n  head: [tanh]\n",
        encoding="utf-8",
    )

    # Execute
    config = load_yaml(path)

    # Assert
    assert config.network.action_low == (-2.0,)
    assert config.ddpg == AgentConfig().ddpg


def test_float_field_accepts_int_and_stays_float() -> None:
    config = from_dict({"reward": {"goal_reward": 50}})
    assert isinstance(config.reward.goal_reward, float)
