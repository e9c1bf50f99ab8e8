from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from fl_swarm_agent.checkpoint import CheckpointError, checkpoint_name
from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.ddpg import DDPGAgent, inverting_gradient, td_target
from fl_swarm_agent.replay_buffer import Transition

MakeConfig = Callable[..., AgentConfig]
Drive = Callable[..., list[np.ndarray]]


@pytest.fixture(autouse=True)
def one_thread() -> None:
    torch.set_num_threads(1)


def _weights_equal(a: DDPGAgent, b: DDPGAgent) -> bool:
    wa, wb = a.get_weights(), b.get_weights()
    return list(wa) == list(wb) and all(np.array_equal(wa[k], wb[k]) for k in wa)


def test_td_target_does_not_bootstrap_from_terminal() -> None:
    # Prepare
    reward = torch.tensor([[1.0], [1.0]])
    done = torch.tensor([[1.0], [0.0]])
    next_q = torch.tensor([[10.0], [10.0]])

    # Execute
    y = td_target(reward, done, next_q, 0.9)

    # Assert: terminal → r, non-terminal → r + γ Q'
    assert y.flatten().tolist() == pytest.approx([1.0, 10.0])


def test_learner_critic_loss_uses_terminal_flag_not_time_limit(make_config: MakeConfig) -> None:
    # Prepare: learning rates 0 so the networks stay fixed and the loss can be recomputed.
    config = make_config(ddpg={"actor_lr": 0.0, "critic_lr": 0.0, "gamma": 0.9})
    agent = DDPGAgent(config)
    rng = np.random.default_rng(3)
    obs, next_obs = rng.uniform(size=(2, 26)).astype(np.float32)
    action = np.array([0.1, 0.3], dtype=np.float32)
    agent.observe(Transition(obs, action, 2.0, next_obs, terminated=True, truncated=False))
    agent.observe(Transition(obs, action, 2.0, next_obs, terminated=False, truncated=True))
    batch_terminal = agent.replay.gather(np.array([0]))
    batch_timeout = agent.replay.gather(np.array([1]))
    with torch.no_grad():
        s, a, s2 = (torch.from_numpy(x[None]) for x in (obs, action, next_obs))
        q = agent.critic(s, a).item()
        q_next = agent.target_critic(s2, agent.target_actor(s2)).item()

    # Execute
    loss_terminal = agent.train_on_batch(batch_terminal)["critic_loss"]
    loss_timeout = agent.train_on_batch(batch_timeout)["critic_loss"]

    # Assert
    assert batch_terminal.done.tolist() == [1.0] and batch_timeout.done.tolist() == [0.0]
    assert loss_terminal == pytest.approx((q - 2.0) ** 2, rel=1e-5)
    assert loss_timeout == pytest.approx((q - (2.0 + 0.9 * q_next)) ** 2, rel=1e-5)


def test_training_and_target_schedule(make_config: MakeConfig) -> None:
    # Prepare: t_train = 5, t_target = 10, training starts at 16 stored transitions.
    config = make_config(ddpg={"train_every": 5, "target_update_every": 10, "learning_starts": 16})
    agent = DDPGAgent(config)
    zeros = np.zeros(26, dtype=np.float32)
    trained_at = []
    target_changed_at = []
    differs_from_online = []
    previous_target = [t.clone() for t in agent.target_critic.state_dict().values()]

    # Execute
    for step in range(1, 41):
        agent.observe(Transition(zeros, np.zeros(2), 1.0, zeros, False))
        if agent.update() is not None:
            trained_at.append(step)
        assert agent.update() is None  # a second call at the same step does nothing
        target = list(agent.target_critic.state_dict().values())
        if not all(torch.equal(a, b) for a, b in zip(target, previous_target, strict=True)):
            target_changed_at.append(step)
        if not _same(agent.target_critic, agent.critic):
            differs_from_online.append(step)
        previous_target = [t.clone() for t in target]

    # Assert: the first training step (20) coincides with a copy; later ones lag until 30, 40.
    assert trained_at == [20, 25, 30, 35, 40]
    assert agent.updates == 5
    assert target_changed_at == [20, 30, 40]
    assert differs_from_online == [25, 26, 27, 28, 29, 35, 36, 37, 38, 39]


def _same(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    return all(
        torch.equal(x, y)
        for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True)
    )


def test_polyak_targets_move_by_tau(make_config: MakeConfig) -> None:
    # Prepare
    config = make_config(ddpg={"target_update": "polyak", "polyak_tau": 0.25, "train_every": 1})
    agent = DDPGAgent(config)
    before = agent.target_critic.fc_out.bias.clone()
    with torch.no_grad():
        agent.critic.fc_out.bias.add_(4.0)

    # Execute
    agent.polyak_targets(0.25)

    # Assert
    assert torch.allclose(agent.target_critic.fc_out.bias, before + 1.0)


def test_same_seed_same_actions_and_weights(make_config: MakeConfig, drive: Drive) -> None:
    # Prepare
    config = make_config(ddpg={"train_every": 2})
    first, second, other_robot = DDPGAgent(config), DDPGAgent(config), DDPGAgent(config, robot_id=1)

    # Execute
    actions_1 = drive(first, 80, np.random.default_rng(0))
    actions_2 = drive(second, 80, np.random.default_rng(0))
    actions_3 = drive(other_robot, 80, np.random.default_rng(0))

    # Assert
    assert first.updates > 20
    assert all(np.array_equal(a, b) for a, b in zip(actions_1, actions_2, strict=True))
    assert _weights_equal(first, second)
    assert not _weights_equal(first, other_robot)
    assert not all(np.array_equal(a, b) for a, b in zip(actions_1, actions_3, strict=True))


@pytest.mark.parametrize("kind", ["random_action", "ornstein_uhlenbeck"])
def test_checkpoint_resumes_exactly(
    make_config: MakeConfig, drive: Drive, tmp_path: Path, kind: str
) -> None:
    # Prepare
    config = make_config(ddpg={"train_every": 2}, exploration={"kind": kind})
    original = DDPGAgent(config, robot_id=2)
    drive(original, 60, np.random.default_rng(5))
    path = tmp_path / checkpoint_name(2, original.episodes, original.steps)
    original.save(str(path))
    resumed = DDPGAgent(config, robot_id=2)

    # Execute
    resumed.load(str(path))
    actions_original = drive(original, 60, np.random.default_rng(6))
    actions_resumed = drive(resumed, 60, np.random.default_rng(6))

    # Assert
    assert sorted(p.name for p in path.iterdir()) == ["state.json", "tensors.safetensors"]
    assert all(np.array_equal(a, b) for a, b in zip(actions_original, actions_resumed, strict=True))
    assert _weights_equal(original, resumed)
    assert _same(original.target_actor, resumed.target_actor)
    assert original.counters() == resumed.counters()
    assert np.array_equal(original.replay.obs, resumed.replay.obs)


def test_checkpoint_rejects_other_network(make_config: MakeConfig, tmp_path: Path) -> None:
    DDPGAgent(make_config()).save(str(tmp_path / "ck"))
    other = DDPGAgent(make_config(network={"hidden_sizes": [16, 16]}))
    with pytest.raises(CheckpointError, match="network config"):
        other.load(str(tmp_path / "ck"))


def test_weights_payload_names_and_roundtrip(make_config: MakeConfig) -> None:
    # Prepare
    a, b = DDPGAgent(make_config()), DDPGAgent(make_config(), robot_id=7)

    # Execute
    weights = a.get_weights()
    b.set_weights(weights)

    # Assert
    assert all(k.startswith(("actor.", "critic.")) for k in weights)
    assert "actor.fc1.weight" in weights and "critic.fc2.weight" in weights
    assert "actor.action_high" not in weights  # the bounds are settings: never sent
    assert all(v.dtype == np.float32 for v in weights.values())
    assert _weights_equal(a, b)


def test_set_weights_rejects_wrong_shape(make_config: MakeConfig) -> None:
    agent = DDPGAgent(make_config())
    weights = agent.get_weights()
    weights["actor.fc1.weight"] = np.zeros((3, 3), dtype=np.float32)
    with pytest.raises(ValueError, match=r"actor\.fc1\.weight has shape"):
        agent.set_weights(weights)


@pytest.mark.parametrize("policy", ["soft_update", "copy_online", "keep"])
def test_soft_weight_update_merge(make_config: MakeConfig, policy: str) -> None:
    # Prepare
    agent = DDPGAgent(make_config())
    mine = agent.get_weights()
    target_before = agent.target_critic.fc1.weight.detach().clone()
    average = {k: v + 2.0 for k, v in mine.items()}

    # Execute: θ ← 0.5θ + 0.5(θ + 2) = θ + 1
    agent.merge_weights(average, tau=0.5, targets=policy)  # type: ignore[arg-type]

    # Assert
    merged = agent.get_weights()
    assert all(np.allclose(merged[k], mine[k] + 1.0) for k in mine)
    target_after = agent.target_critic.fc1.weight.detach()
    expected = {
        "soft_update": target_before + 1.0,
        "copy_online": agent.critic.fc1.weight.detach(),
        "keep": target_before,
    }[policy]
    assert torch.allclose(target_after, expected)


def test_shared_experience_goes_to_the_buffer_not_the_step_count(make_config: MakeConfig) -> None:
    agent = DDPGAgent(make_config())
    n = 5
    arrays = {
        "obs": np.ones((n, 26), np.float32),
        "action": np.zeros((n, 2), np.float32),
        "reward": np.arange(n, dtype=np.float32),
        "next_obs": np.ones((n, 26), np.float32),
        "done": np.zeros(n, np.float32),
    }
    assert agent.add_experience(arrays) == n
    assert len(agent.replay) == n and agent.steps == 0


def test_act_without_exploration_is_the_policy(make_config: MakeConfig) -> None:
    agent = DDPGAgent(make_config())
    obs = np.full(26, 0.5)
    assert np.array_equal(agent.act(obs, explore=False), agent.policy(obs))


def test_a_checkpoint_that_still_holds_the_action_bounds_loads(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # Prepare: a checkpoint as older versions wrote it, with the bounds among the tensors.
    from safetensors.numpy import load_file, save_file

    from fl_swarm_agent.checkpoint import TENSORS_FILE

    agent = DDPGAgent(make_config())
    agent.save(str(tmp_path / "ckpt"))
    tensors = load_file(str(tmp_path / "ckpt" / TENSORS_FILE))
    for prefix in ("actor", "target_actor"):
        tensors[f"{prefix}.action_high"] = np.array([9.0, 9.0], np.float32)
    save_file(tensors, str(tmp_path / "ckpt" / TENSORS_FILE))

    # Execute
    loaded = DDPGAgent(make_config())
    loaded.load(str(tmp_path / "ckpt"))

    # Assert: the weights came back; the bounds are the config's, not the file's.
    assert _weights_equal(agent, loaded)
    assert loaded.actor.action_high.tolist() == pytest.approx(make_config().network.action_high)


@pytest.mark.parametrize("penalty", [0.0, 0.01])
def test_the_preactivation_penalty_revives_a_saturated_speed_head(
    make_config: MakeConfig, drive: Drive, penalty: float
) -> None:
    # Prepare: a replay buffer of steps, then the v head pushed to pre ≈ -30 (v ≡ 0, gradient
    # ~e^-30), the critic frozen so only the actor moves.
    config = make_config(
        ddpg={"critic_lr": 0.0, "actor_lr": 1e-2, "actor_preactivation_penalty": penalty}
    )
    agent = DDPGAgent(config)
    drive(agent, 64, np.random.default_rng(0))
    with torch.no_grad():
        agent.actor.fc_out.bias[0] -= 30.0
    batch = agent.replay.sample(64, np.random.default_rng(1))
    obs = torch.from_numpy(batch.obs)
    with torch.no_grad():
        before = agent.actor.pre_activation(obs)[:, 0].mean().item()

    # Execute
    for _ in range(50):
        agent.train_on_batch(batch)

    # Assert: only the penalty brings the head back to its live range (v > 0 again); without
    # it the shared layers drift (the ω head trains them) but v stays stuck at 0.
    with torch.no_grad():
        after = agent.actor.pre_activation(obs)[:, 0].mean().item()
    print(f"v pre-activation {before:.1f} -> {after:.1f}")
    assert before < -25.0
    if penalty:
        assert after > -5.0
    else:
        assert after < -15.0


def test_inverting_gradient_is_damped_only_towards_the_bound_pushed_to() -> None:
    # Prepare: v ∈ (0, 0.25) near its floor and near its ceiling, the critic asking up or down.
    low, high = torch.tensor([0.0]), torch.tensor([0.25])
    action = torch.tensor([[0.0025], [0.2475], [0.0025], [0.2475]])
    dq_da = torch.tensor([[2.0], [2.0], [-2.0], [-2.0]])

    # Execute
    grad = inverting_gradient(dq_da, action, low, high)

    # Assert: loss gradient = -dQ/da · span · room: a full step away from the near bound, ~0
    # into it (descent on pre moves against the gradient's sign).
    expected = [-2.0 * 0.25 * 0.99, -2.0 * 0.25 * 0.01, 2.0 * 0.25 * 0.01, 2.0 * 0.25 * 0.99]
    assert grad.flatten().tolist() == pytest.approx(expected)


@pytest.mark.parametrize("gradient", ["chain", "inverting"])
def test_inverting_gradients_let_a_saturated_speed_head_follow_its_critic(
    make_config: MakeConfig, drive: Drive, gradient: str
) -> None:
    # Prepare: the v head at pre ≈ -30 (v at its floor), and a frozen critic whose Q rises
    # with v everywhere: it asks for speed, which the chain rule passes on as ~e^-30.
    config = make_config(ddpg={"critic_lr": 0.0, "actor_lr": 1e-2, "actor_gradient": gradient})
    agent = DDPGAgent(config)
    drive(agent, 64, np.random.default_rng(0))
    hidden = agent.critic.fc1.out_features
    with torch.no_grad():
        agent.actor.fc_out.bias[0] -= 30.0
        agent.critic.fc2.weight.zero_()
        agent.critic.fc2.weight[:, hidden] = 1.0  # the v column of [features, v, ω]
        agent.critic.fc2.bias.fill_(1.0)
        agent.critic.fc_out.weight.fill_(1.0)
    batch = agent.replay.sample(64, np.random.default_rng(1))
    obs = torch.from_numpy(batch.obs)

    # Execute
    for _ in range(50):
        agent.train_on_batch(batch)

    # Assert: only the inverting gradient brings v up from the floor.
    with torch.no_grad():
        v = agent.actor(obs)[:, 0].mean().item()
    v_max = config.network.action_high[0]
    print(f"{gradient}: mean v {v:.3f} m/s of {v_max}")
    if gradient == "inverting":
        assert v > 0.5 * v_max
    else:
        assert v < 0.01 * v_max
