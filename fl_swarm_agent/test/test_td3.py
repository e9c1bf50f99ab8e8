"""``ddpg.algorithm: td3``: twin critics, the clipped double-Q target, target policy smoothing,
delayed actor and target steps, and what the larger payload does to the budget."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from fl_swarm_agent.budget import model_tensors, plan
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.networks import Critic, TwinCritic, parameter_count
from fl_swarm_agent.replay_buffer import Transition
from fl_swarm_msgs_py.wire import Encoding

MakeConfig = Callable[..., AgentConfig]
Drive = Callable[..., list[np.ndarray]]
MB = 1_000_000


@pytest.fixture(autouse=True)
def one_thread() -> None:
    torch.set_num_threads(1)


def _td3(make_config: MakeConfig, **ddpg: object) -> AgentConfig:
    return make_config(ddpg={"algorithm": "td3", "precision": "float32", **ddpg})


def _tensors(module: torch.nn.Module) -> list[torch.Tensor]:
    return [t.detach().clone() for t in module.state_dict().values()]


def _changed(before: list[torch.Tensor], module: torch.nn.Module) -> bool:
    return any(
        not torch.equal(a, b) for a, b in zip(before, module.state_dict().values(), strict=True)
    )


def test_td3_has_two_independent_critics_and_sends_both(make_config: MakeConfig) -> None:
    # Prepare
    agent = DDPGAgent(_td3(make_config))
    ddpg = DDPGAgent(make_config())

    # Execute
    payload = agent.get_weights()

    # Assert: the payload names both critics; each is the DDPG critic's shape, initialised apart.
    assert isinstance(agent.critic, TwinCritic) and isinstance(agent.target_critic, TwinCritic)
    assert isinstance(ddpg.critic, Critic)
    critic_keys = [k for k in payload if k.startswith("critic.")]
    single = [k.removeprefix("critic.") for k in ddpg.get_weights() if k.startswith("critic.")]
    assert critic_keys == [f"critic.{q}.{k}" for q in ("q1", "q2") for k in single]
    assert parameter_count(agent.critic) == 2 * parameter_count(ddpg.critic)
    assert not np.array_equal(payload["critic.q1.fc1.weight"], payload["critic.q2.fc1.weight"])
    assert agent.critic(torch.zeros(3, 26), torch.zeros(3, 2)).shape == (3, 1)


def test_the_target_is_the_minimum_of_the_target_twins(make_config: MakeConfig) -> None:
    # Prepare: no learning (lr 0) and no smoothing noise, so the loss can be recomputed by hand;
    # q2's target reads 5 lower everywhere, so the minimum must take it.
    config = _td3(make_config, actor_lr=0.0, critic_lr=0.0, gamma=0.9, target_noise=0.0)
    agent = DDPGAgent(config)
    with torch.no_grad():
        agent.target_critic.q2.fc_out.bias.sub_(5.0)
    rng = np.random.default_rng(3)
    obs, next_obs = rng.uniform(size=(2, 26)).astype(np.float32)
    action = np.array([0.1, 0.3], dtype=np.float32)
    agent.observe(Transition(obs, action, 2.0, next_obs, terminated=False, truncated=False))
    batch = agent.replay.gather(np.array([0]))
    with torch.no_grad():
        s, a, s2 = (torch.from_numpy(x[None]) for x in (obs, action, next_obs))
        q1, q2 = (q.item() for q in agent.critic.pair(s, a))
        next_a = agent.target_actor(s2)
        next_q1, next_q2 = (q.item() for q in agent.target_critic.pair(s2, next_a))

    # Execute
    loss = agent.train_on_batch(batch)["critic_loss"]

    # Assert: both critics regress on y = r + γ min(Q1', Q2').
    assert next_q2 < next_q1
    y = 2.0 + 0.9 * min(next_q1, next_q2)
    assert loss == pytest.approx((q1 - y) ** 2 + (q2 - y) ** 2, rel=1e-5)


def test_target_smoothing_noise_is_clipped_and_stays_within_the_bounds(
    make_config: MakeConfig,
) -> None:
    # Prepare: noise far wider than its clip, so nearly every draw is clipped.
    agent = DDPGAgent(_td3(make_config, target_noise=10.0, target_noise_clip=0.5))
    low, high = agent.actor.action_low, agent.actor.action_high
    half_range = (high - low) / 2
    middle = ((low + high) / 2).expand(4096, 2)
    at_the_top = high.expand(4096, 2)

    # Execute
    around_middle = agent.smoothed_target_action(middle)
    around_top = agent.smoothed_target_action(at_the_top)

    # Assert: |ε| ≤ clip × half range, and the action never leaves the bounds.
    offset = (around_middle - middle) / half_range
    assert offset.abs().max().item() == pytest.approx(0.5)
    assert (offset.abs() == 0.5).float().mean() > 0.9
    assert (around_top <= high).all() and (around_top >= high - 0.5 * half_range - 1e-6).all()
    assert (around_top < high).any()


def test_the_actor_and_polyak_targets_step_once_every_policy_delay_critic_steps(
    make_config: MakeConfig,
) -> None:
    # Prepare: a gradient step every environment step, the actor every third one.
    config = _td3(
        make_config, policy_delay=3, train_every=1, target_update="polyak", polyak_tau=0.5
    )
    agent = DDPGAgent(config)
    rng = np.random.default_rng(0)
    for _ in range(config.ddpg.learning_starts - 1):
        obs = rng.uniform(size=26).astype(np.float32)
        agent.observe(Transition(obs, np.zeros(2), float(rng.normal()), obs, False, False))
    actor_stepped, critic_stepped, targets_stepped, logged_actor = [], [], [], []

    # Execute
    for _ in range(9):
        actor, critic = _tensors(agent.actor), _tensors(agent.critic)
        targets = _tensors(agent.target_actor) + _tensors(agent.target_critic)
        obs = rng.uniform(size=26).astype(np.float32)
        agent.observe(Transition(obs, np.zeros(2), float(rng.normal()), obs, False, False))
        losses = agent.update()
        assert losses is not None
        actor_stepped.append(_changed(actor, agent.actor))
        critic_stepped.append(_changed(critic, agent.critic))
        after = [*agent.target_actor.state_dict().values()]
        after += [*agent.target_critic.state_dict().values()]
        targets_stepped.append(
            any(not torch.equal(a, b) for a, b in zip(targets, after, strict=True))
        )
        logged_actor.append("actor_loss" in losses)

    # Assert
    assert agent.updates == 9
    assert critic_stepped == [True] * 9
    every_third = [False, False, True] * 3
    assert actor_stepped == every_third
    assert targets_stepped == every_third
    assert logged_actor == every_third


def test_ddpg_steps_its_actor_on_every_critic_step(make_config: MakeConfig, drive: Drive) -> None:
    # The delay is TD3's: with the paper's algorithm it is ignored.
    agent = DDPGAgent(make_config(ddpg={"policy_delay": 4, "train_every": 1}))
    drive(agent, 16, np.random.default_rng(0))
    actor = _tensors(agent.actor)
    drive(agent, 1, np.random.default_rng(1))
    assert agent.updates >= 1 and _changed(actor, agent.actor)


def test_td3_is_deterministic_and_resumes_exactly_from_a_checkpoint(
    make_config: MakeConfig, drive: Drive, tmp_path: Path
) -> None:
    # Prepare: the smoothing noise comes from the robot's generator, which the checkpoint holds.
    config = _td3(make_config, train_every=2)
    first, second = DDPGAgent(config, robot_id=1), DDPGAgent(config, robot_id=1)
    actions_1 = drive(first, 60, np.random.default_rng(5))
    actions_2 = drive(second, 60, np.random.default_rng(5))
    first.save(str(tmp_path / "ck"))
    resumed = DDPGAgent(config, robot_id=1)
    resumed.load(str(tmp_path / "ck"))

    # Execute
    after_first = drive(first, 60, np.random.default_rng(6))
    after_resumed = drive(resumed, 60, np.random.default_rng(6))

    # Assert
    assert first.updates > 20
    assert all(np.array_equal(a, b) for a, b in zip(actions_1, actions_2, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(after_first, after_resumed, strict=True))
    for mine, theirs in zip(
        first.get_weights().values(), resumed.get_weights().values(), strict=True
    ):
        assert np.array_equal(mine, theirs)
    for mine, theirs in zip(
        first.target_critic.state_dict().values(),
        resumed.target_critic.state_dict().values(),
        strict=True,
    ):
        assert torch.equal(mine, theirs)


def test_a_td3_merge_averages_both_critics(make_config: MakeConfig) -> None:
    # Prepare
    config = _td3(make_config)
    mine, other = DDPGAgent(config), DDPGAgent(config, robot_id=1)
    average = {k: (v + other.get_weights()[k]) / 2 for k, v in mine.get_weights().items()}
    before = mine.get_weights()

    # Execute: θ ← τθ + (1 - τ)θ_avg with τ = 0.5.
    mine.merge_weights(average, tau=0.5)

    # Assert
    for key in ("critic.q1.fc2.weight", "critic.q2.fc2.weight", "actor.fc1.weight"):
        expected = 0.5 * before[key] + 0.5 * average[key]
        np.testing.assert_allclose(mine.get_weights()[key], expected, rtol=1e-6, atol=1e-7)


def test_td3s_larger_payload_buys_fewer_syncs_under_the_papers_budget() -> None:
    # Prepare: the paper's networks, 120 episodes, 132 MB per robot.
    ddpg = AgentConfig()
    td3 = apply_overrides(AgentConfig(), ["ddpg.algorithm=td3"])

    # Execute
    sizes = [sum(v.size for v in model_tensors(c).values()) for c in (ddpg, td3)]
    plans = [plan("flddpg", c, Encoding.FLOAT32) for c in (ddpg, td3)]

    # Assert: actor 277,506 + one critic 278,017 (DDPG) or two (TD3); the budget then affords
    # a sync every 5 episodes with DDPG but only every 7 with TD3 (3.34 MB a way, 17 syncs).
    assert sizes == [555_523, 277_506 + 2 * 278_017]
    assert [p.period for p in plans] == [5, 7]
    assert [p.syncs for p in plans] == [24, 17]
    assert all(p.total_bytes <= 132 * MB for p in plans)
    assert 24 * plans[1].cycle.total > 132 * MB
