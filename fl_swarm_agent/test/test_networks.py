from __future__ import annotations

import math

import pytest
import torch

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.networks import Actor, Critic, parameter_count


def test_paper_sizes_and_parameter_count() -> None:
    # Prepare
    config = AgentConfig().network

    # Execute
    actor = Actor.from_config(config)
    critic = Critic.from_config(config)

    # Assert: 26-512-512-2 actor; critic 26-512, (512+2)-512, 512-1
    assert parameter_count(actor) == 26 * 512 + 512 + 512 * 512 + 512 + 512 * 2 + 2
    assert parameter_count(critic) == 26 * 512 + 512 + 514 * 512 + 512 + 512 + 1
    assert critic.fc2.in_features == 514


def test_navigation_head_bounds_and_saturation() -> None:
    # Prepare
    torch.manual_seed(0)
    actor = Actor.from_config(AgentConfig().network)
    with torch.no_grad():
        actor.fc_out.bias.copy_(torch.tensor([50.0, -50.0]))

    # Execute
    high_v_low_w = actor(torch.zeros(1, 26))[0]
    with torch.no_grad():
        actor.fc_out.bias.zero_()
        actor.fc_out.weight.zero_()
    centre = actor(torch.rand(4, 26))

    # Assert: v = 0.25 σ(x), ω = π/2 tanh(x)
    assert high_v_low_w[0].item() == pytest.approx(0.25)
    assert high_v_low_w[1].item() == pytest.approx(-math.pi / 2)
    assert torch.allclose(centre[:, 0], torch.full((4,), 0.125))
    assert torch.allclose(centre[:, 1], torch.zeros(4), atol=1e-7)


def test_the_action_bounds_are_settings_kept_out_of_the_state_dict() -> None:
    # Prepare
    actor = Actor(
        obs_dim=3,
        action_dim=1,
        hidden_sizes=(8, 8),
        action_low=(-2.0,),
        action_high=(2.0,),
        head=("tanh",),
    )

    # Execute: load a state dict of zeros; the bounds and heads stay the constructor's
    # (never averaged, never rounded by a wire encoding).
    state = actor.state_dict()
    actor.load_state_dict({k: torch.zeros_like(v) for k, v in state.items()})
    out = actor(torch.zeros(1, 3))

    # Assert
    assert "action_low" not in state and "action_high" not in state
    assert actor.action_low.tolist() == [-2.0] and actor.action_high.tolist() == [2.0]
    assert out.item() == pytest.approx(0.0)  # tanh(0) scaled into (-2, 2)
    assert "sigmoid_mask" not in state and actor.sigmoid_mask.tolist() == [0.0]


def test_actions_stay_in_bounds_for_random_inputs() -> None:
    torch.manual_seed(1)
    actor = Actor.from_config(AgentConfig().network)
    actions = actor(torch.randn(256, 26) * 100)
    assert bool((actions[:, 0] >= 0).all() and (actions[:, 0] <= 0.25).all())
    assert bool((actions[:, 1].abs() <= math.pi / 2).all())
