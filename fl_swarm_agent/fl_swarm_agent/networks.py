"""Actor and critic of the paper (Section "Neural Network Architecture").

Actor: obs → 512 → 512 → action_dim, ReLU between layers; each output is squashed by sigmoid or
tanh and scaled to its bounds. The paper's navigation head is sigmoid for v and tanh for ω, scaled
to v ∈ (0, 0.25) m/s and ω ∈ (-π/2, π/2) rad/s. The bounds and the head kind are settings, not
weights: non-persistent buffers set from the configuration, so they are not in the state_dict
and are never sent, averaged or quantised; a checkpoint saves the network configuration and
refuses to load into an agent whose configuration differs.

Critic: obs → 512, ReLU; the action is concatenated after this first layer → 512, ReLU → 1.
With ``ddpg.algorithm: td3`` the critic is a :class:`TwinCritic`, two such networks ``q1`` and
``q2`` (state_dict keys ``q1.fc1.weight``, ...), so checkpoints and federated payloads carry both.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from fl_swarm_agent.config import AlgorithmName, NetworkConfig


class Actor(nn.Module):
    """Deterministic policy π(s): (B, obs_dim) → (B, action_dim) actions within the bounds."""

    action_low: torch.Tensor
    action_high: torch.Tensor
    sigmoid_mask: torch.Tensor

    def __init__(
        self,
        *,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int] = (512, 512),
        action_low: Sequence[float],
        action_high: Sequence[float],
        head: Sequence[str],
    ) -> None:
        super().__init__()
        h1, h2 = hidden_sizes
        self.fc1 = nn.Linear(obs_dim, h1)
        self.fc2 = nn.Linear(h1, h2)
        self.fc_out = nn.Linear(h2, action_dim)
        if not len(action_low) == len(action_high) == len(head) == action_dim:
            raise ValueError("action_low, action_high and head need action_dim entries each")
        if any(kind not in ("sigmoid", "tanh") for kind in head):
            raise ValueError(f"head entries must be 'sigmoid' or 'tanh', got {list(head)}")
        # Settings, not weights: kept out of the state dict, so they are never averaged with
        # other robots' nor rounded by a float16/int8 wire encoding (an int8 swarm ended at
        # v_max 0.2474 m/s when they were), and checkpoints take them from the config.
        self.register_buffer(
            "action_low", torch.tensor(action_low, dtype=torch.float32), persistent=False
        )
        self.register_buffer(
            "action_high", torch.tensor(action_high, dtype=torch.float32), persistent=False
        )
        self.register_buffer(
            "sigmoid_mask",
            torch.tensor([k == "sigmoid" for k in head], dtype=torch.float32),
            persistent=False,
        )

    @classmethod
    def from_config(cls, config: NetworkConfig) -> Actor:
        return cls(
            obs_dim=config.obs_dim,
            action_dim=config.action_dim,
            hidden_sizes=config.hidden_sizes,
            action_low=config.action_low,
            action_high=config.action_high,
            head=config.head,
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.squash(self.pre_activation(obs))

    def pre_activation(self, obs: torch.Tensor) -> torch.Tensor:
        """The output layer before the sigmoid/tanh heads (what saturates)."""
        x = torch.relu(self.fc1(obs))
        x = torch.relu(self.fc2(x))
        pre: torch.Tensor = self.fc_out(x)
        return pre

    def squash(self, pre: torch.Tensor) -> torch.Tensor:
        return squash_to_bounds(pre, self.sigmoid_mask, self.action_low, self.action_high)


def squash_to_bounds(
    pre: torch.Tensor, sigmoid_mask: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> torch.Tensor:
    """Sigmoid (mask 1) or tanh (mask 0) per dimension, mapped affinely onto (low, high)."""
    unit = sigmoid_mask * torch.sigmoid(pre) + (1.0 - sigmoid_mask) * (torch.tanh(pre) + 1.0) * 0.5
    return low + (high - low) * unit


class Critic(nn.Module):
    """Action value Q(s, a): (B, obs_dim), (B, action_dim) → (B, 1)."""

    def __init__(
        self, *, obs_dim: int, action_dim: int, hidden_sizes: Sequence[int] = (512, 512)
    ) -> None:
        super().__init__()
        h1, h2 = hidden_sizes
        self.fc1 = nn.Linear(obs_dim, h1)
        self.fc2 = nn.Linear(h1 + action_dim, h2)
        self.fc_out = nn.Linear(h2, 1)

    @classmethod
    def from_config(cls, config: NetworkConfig) -> Critic:
        return cls(
            obs_dim=config.obs_dim, action_dim=config.action_dim, hidden_sizes=config.hidden_sizes
        )

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.fc1(obs))
        x = torch.relu(self.fc2(torch.cat([x, action], dim=-1)))
        q: torch.Tensor = self.fc_out(x)
        return q


class TwinCritic(nn.Module):
    """TD3's clipped double Q: two independent critics ``q1`` and ``q2`` of the same shape.

    ``forward`` is ``q1`` (the one the actor climbs, as in TD3); :meth:`pair` gives both for the
    critic loss and :meth:`minimum` their elementwise minimum for the TD target."""

    def __init__(
        self, *, obs_dim: int, action_dim: int, hidden_sizes: Sequence[int] = (512, 512)
    ) -> None:
        super().__init__()
        self.q1 = Critic(obs_dim=obs_dim, action_dim=action_dim, hidden_sizes=hidden_sizes)
        self.q2 = Critic(obs_dim=obs_dim, action_dim=action_dim, hidden_sizes=hidden_sizes)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        q: torch.Tensor = self.q1(obs, action)
        return q

    def pair(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.q1(obs, action), self.q2(obs, action)

    def minimum(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.minimum(*self.pair(obs, action))


def make_critic(config: NetworkConfig, algorithm: AlgorithmName = "ddpg") -> Critic | TwinCritic:
    """The critic ``algorithm`` trains: one Q network (DDPG) or a twin pair (TD3)."""
    kind = TwinCritic if algorithm == "td3" else Critic
    return kind(
        obs_dim=config.obs_dim, action_dim=config.action_dim, hidden_sizes=config.hidden_sizes
    )


def parameter_count(module: nn.Module) -> int:
    """Trainable parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())
