from __future__ import annotations

import numpy as np
import pytest

from fl_swarm_agent.config import ExplorationConfig
from fl_swarm_agent.noise import (
    GaussianNoise,
    OrnsteinUhlenbeckNoise,
    RandomActionExploration,
    decay_reaching,
    exploration_after,
    make_exploration,
)
from fl_swarm_agent.replay_buffer import ReplayBuffer, Transition

LOW, HIGH = np.array([0.0, -1.0]), np.array([0.25, 1.0])


def _transition(i: int, terminated: bool = False, truncated: bool = False) -> Transition:
    return Transition(
        np.full(3, i), np.full(2, -i), float(i), np.full(3, i + 1), terminated, truncated
    )


def test_ring_buffer_wraps_and_keeps_done_and_truncation_apart() -> None:
    # Prepare
    buffer = ReplayBuffer(capacity=4, obs_dim=3, action_dim=2)

    # Execute
    for i in range(6):
        buffer.add(_transition(i, terminated=i == 4, truncated=i == 5))

    # Assert
    assert len(buffer) == 4 and buffer.total_added == 6 and buffer.position == 2
    assert buffer.reward.tolist() == [4.0, 5.0, 2.0, 3.0]
    assert buffer.done.tolist() == [1.0, 0.0, 0.0, 0.0]
    assert buffer.truncated.tolist() == [0.0, 1.0, 0.0, 0.0]
    assert buffer.latest(3)["reward"].tolist() == [3.0, 4.0, 5.0]
    assert buffer.added_since(4)["reward"].tolist() == [4.0, 5.0]


def test_add_batch_validates_shapes() -> None:
    buffer = ReplayBuffer(capacity=8, obs_dim=3, action_dim=2)
    good = {
        "obs": np.zeros((2, 3)),
        "action": np.zeros((2, 2)),
        "reward": np.zeros(2),
        "next_obs": np.zeros((2, 3)),
        "done": np.ones(2),
    }
    assert buffer.add_batch(good) == 2
    with pytest.raises(ValueError, match="'obs' has shape"):
        buffer.add_batch({**good, "obs": np.zeros((2, 4))})
    with pytest.raises(ValueError, match="lacks"):
        buffer.add_batch({"obs": np.zeros((2, 3))})


def test_sample_is_seeded() -> None:
    buffer = ReplayBuffer(capacity=32, obs_dim=3, action_dim=2)
    for i in range(20):
        buffer.add(_transition(i))
    a = buffer.sample(8, np.random.default_rng(1)).reward
    b = buffer.sample(8, np.random.default_rng(1)).reward
    assert np.array_equal(a, b) and set(a.tolist()) <= set(range(20))


def test_random_action_probability_decays_from_0_9() -> None:
    # Prepare
    exploration = make_exploration(ExplorationConfig(), LOW, HIGH)
    rng = np.random.default_rng(0)
    policy = np.array([0.1, 0.0])

    # Execute
    taken = [exploration.perturb(policy, rng) for _ in range(1000)]

    # Assert
    assert isinstance(exploration, RandomActionExploration)
    assert exploration.epsilon == pytest.approx(0.9 * 0.99997**1000)
    randomised = np.mean([not np.array_equal(a, policy) for a in taken])
    assert 0.85 < randomised < 0.93
    assert all(np.all(a >= LOW) and np.all(a <= HIGH) for a in taken)
    assert "epsilon=" in repr(exploration)


def test_gaussian_noise_decays_and_clips() -> None:
    noise = GaussianNoise(low=LOW, high=HIGH, sigma=0.2, decay=0.5, minimum=0.05)
    rng = np.random.default_rng(0)
    samples = np.array([noise.perturb(np.array([0.125, 0.0]), rng) for _ in range(4)])
    assert noise.sigma == pytest.approx(0.05)
    assert np.all(samples >= LOW) and np.all(samples <= HIGH)
    assert repr(noise).startswith("GaussianNoise(sigma=0.05")


def test_ou_noise_is_correlated_and_resets() -> None:
    # Prepare
    noise = OrnsteinUhlenbeckNoise(
        low=-np.ones(1) * 100,
        high=np.ones(1) * 100,
        sigma=0.3,
        theta=0.15,
        dt=0.01,
        decay=1.0,
        minimum=0.0,
    )
    rng = np.random.default_rng(0)

    # Execute
    xs = np.array([noise.perturb(np.zeros(1), rng)[0] for _ in range(2000)])
    noise.reset()

    # Assert: lag-1 autocorrelation close to 1 (white noise would be ≈ 0)
    assert np.corrcoef(xs[:-1], xs[1:])[0, 1] > 0.9
    assert noise.state.tolist() == [0.0]
    assert "theta=0.15" in repr(noise)


@pytest.mark.parametrize(
    "kind, overrides",
    [
        ("random_action", {"random_action_decay": 0.99, "random_action_min": 0.3}),
        ("gaussian", {"sigma": 0.2, "sigma_decay": 0.995, "sigma_min": 0.0}),
        ("ornstein_uhlenbeck", {"sigma": 0.2, "sigma_decay": 0.98, "sigma_min": 0.05}),
    ],
)
def test_exploration_after_matches_the_objects_own_decay(kind, overrides) -> None:
    # Prepare
    config = ExplorationConfig(kind=kind, **overrides)
    exploration = make_exploration(config, LOW, HIGH)
    rng = np.random.default_rng(0)

    # Execute
    levels = []
    for step in range(1, 201):
        exploration.perturb(np.array([0.1, 0.0]), rng)
        levels.append((step, next(iter(exploration.get_state().values()))))

    # Assert: the closed form equals the object's state after every step, floor included.
    for step, level in levels:
        assert exploration_after(config, step) == pytest.approx(level)
    assert exploration_after(ExplorationConfig(kind="none"), 1000) == 0.0


def test_decay_reaching_takes_start_to_end_in_the_given_steps() -> None:
    # Execute
    decay = decay_reaching(0.9, 0.022, 30_000)
    config = ExplorationConfig(random_action_decay=decay)

    # Assert
    assert exploration_after(config, 30_000) == pytest.approx(0.022)
    assert exploration_after(config, 15_000) == pytest.approx((0.9 * 0.022) ** 0.5)
    with pytest.raises(ValueError, match="steps > 0"):
        decay_reaching(0.9, 0.0, 100)
