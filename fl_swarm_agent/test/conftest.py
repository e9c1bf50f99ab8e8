"""Fixtures of the agent tests: small configurations and a synthetic transition stream."""

from __future__ import annotations

import importlib
import sys

# pytest's importlib mode imports this file as ``fl_swarm_agent.test.conftest`` and, on the way,
# registers the *outer* folder /work/main/fl_swarm_agent as a namespace package
# ``fl_swarm_agent``, which hides the real package one level down. Replace the stand-in before
# anything imports from the package. (The repository's root conftest could import every package
# up front instead; then this is a no-op.)
if getattr(sys.modules.get("fl_swarm_agent"), "__file__", None) is None:
    sys.modules.pop("fl_swarm_agent", None)
    importlib.import_module("fl_swarm_agent")

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from fl_swarm_agent.config import AgentConfig, from_dict
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.replay_buffer import Transition


def small_config(**sections: dict[str, Any]) -> AgentConfig:
    """The paper's defaults with small networks and batches, so tests run fast."""
    data: dict[str, dict[str, Any]] = {
        "network": {"hidden_sizes": [32, 32]},
        "ddpg": {"batch_size": 16, "learning_starts": 16},
        "replay": {"capacity": 256},
    }
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return from_dict(data)


def run_steps(
    agent: DDPGAgent, steps: int, stream: np.random.Generator, episode_length: int = 25
) -> list[np.ndarray]:
    """Drive ``agent`` with a synthetic observation stream; returns the actions taken."""
    obs_dim = agent.config.network.obs_dim
    actions = []
    obs = stream.uniform(0.0, 1.0, obs_dim)
    for _ in range(steps):
        action = agent.act(obs, explore=True)
        next_obs = stream.uniform(0.0, 1.0, obs_dim)
        terminated = bool(stream.random() < 0.05)
        truncated = (agent.steps + 1) % episode_length == 0 and not terminated
        reward = float(-np.sum(np.square(action)) + next_obs[0])
        agent.observe(Transition(obs, action, reward, next_obs, terminated, truncated))
        agent.update()
        actions.append(action)
        obs = stream.uniform(0.0, 1.0, obs_dim) if terminated or truncated else next_obs
    return actions


@pytest.fixture
def make_config() -> Callable[..., AgentConfig]:
    """``make_config(ddpg={"batch_size": 8})``: :func:`small_config` as a fixture."""
    return small_config


@pytest.fixture
def drive() -> Callable[..., list[np.ndarray]]:
    """``drive(agent, steps, stream)``: :func:`run_steps` as a fixture."""
    return run_steps
