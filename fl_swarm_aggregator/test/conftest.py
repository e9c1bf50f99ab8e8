"""Fixtures of the aggregator tests: small configurations and agents."""

from __future__ import annotations

import importlib
import sys

# pytest's importlib mode registers the outer package folders as namespace packages named like
# the real packages one level down; replace those stand-ins before anything imports from them.
for _name in ("fl_swarm_agent", "fl_swarm_aggregator"):
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)
        importlib.import_module(_name)

from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402

from fl_swarm_agent.config import AgentConfig, from_dict  # noqa: E402


def small_config(**sections: dict[str, Any]) -> AgentConfig:
    """The paper's defaults with small networks, batches and episodes, so tests run fast."""
    data: dict[str, dict[str, Any]] = {
        "network": {"hidden_sizes": [16, 16]},
        "ddpg": {"batch_size": 8, "learning_starts": 8},
        "replay": {"capacity": 128},
        "training": {"steps_per_episode": 10, "episodes": 6},
        "federated": {"shared_memory_capacity": 256},
    }
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return from_dict(data)


@pytest.fixture
def make_config() -> Callable[..., AgentConfig]:
    """``make_config(federated={"strategy": "seddpg"})``: :func:`small_config` as a fixture."""
    torch.set_num_threads(1)
    return small_config
