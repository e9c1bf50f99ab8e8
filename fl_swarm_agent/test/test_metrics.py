from __future__ import annotations

import math

import numpy as np
import pytest

from fl_swarm_agent.metrics import (
    EvaluationEpisode,
    average_reward,
    catastrophic_interference,
    completion_time,
    failed_agents,
    mean_failed_agents,
    success_rate,
    wilson_interval,
)


def test_average_reward_over_agents() -> None:
    rewards = [[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]]
    assert average_reward(rewards).tolist() == [2.0, 3.0, 4.0]


def test_catastrophic_interference_counts_big_jumps() -> None:
    # Prepare: range is 100 - 0 = 100, threshold 50. Changes: +10, +60 (event), -70 (event),
    # +20, +80 (event), -5.
    curve = [0.0, 10.0, 70.0, 0.0, 20.0, 100.0, 95.0]

    # Execute / Assert
    assert catastrophic_interference(curve) == 3
    assert catastrophic_interference(curve, drops_only=True) == 1
    assert catastrophic_interference(np.linspace(0, 100, 50)) == 0
    assert catastrophic_interference([5.0]) == 0


def test_failed_agents_on_constructed_curves() -> None:
    # Prepare: agent 0 learns; agent 1 is flat (±0.5 noise); agent 2 is flat but has one spike;
    # agent 3 drifts by 1.2 within a 1.4 range.
    episodes = 40
    rng = np.random.default_rng(0)
    learning = np.linspace(-50, 80, episodes)
    flat = -3.0 + rng.uniform(-0.5, 0.5, episodes)
    spiky = flat.copy()
    spiky[20] = 30.0
    drifting = np.concatenate([np.full(20, 0.0), np.full(20, 1.2)]) + np.linspace(0, 0.2, 40)
    rewards = np.stack([learning, flat, spiky, drifting])

    # Execute
    failed = failed_agents(rewards, k=10)

    # Assert
    assert failed == [1]
    assert mean_failed_agents([rewards, rewards[:2], rewards[[0]]], k=10) == pytest.approx(2 / 3)


def test_success_rate_and_completion_time() -> None:
    episodes = [
        EvaluationEpisode(reached_goal=True, collided=False, time_s=20.0),
        EvaluationEpisode(reached_goal=True, collided=False, time_s=30.0),
        EvaluationEpisode(reached_goal=False, collided=True, time_s=5.0),
        EvaluationEpisode(reached_goal=True, collided=False, time_s=99.0, timed_out=True),
    ]
    assert success_rate(episodes) == 0.5
    assert completion_time(episodes) == 25.0
    assert math.isnan(completion_time(episodes[2:]))
    assert math.isnan(success_rate([]))


@pytest.mark.parametrize(
    ("successes", "trials", "expected"),
    [  # Wilson's 95 % score interval to 4 decimals, as published tables give it
        (0, 10, (0.0, 0.2775)),
        (5, 10, (0.2366, 0.7634)),
        (10, 10, (0.7225, 1.0)),
        (33, 50, (0.5215, 0.7756)),
    ],
)
def test_wilson_interval_matches_the_score_interval(
    successes: int, trials: int, expected: tuple[float, float]
) -> None:
    low, high = wilson_interval(successes, trials)
    assert (low, high) == pytest.approx(expected, abs=5e-5)
    assert low <= successes / trials <= high


def test_wilson_interval_of_nothing_is_nan_and_impossible_counts_are_refused() -> None:
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)
