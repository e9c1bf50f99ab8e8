import numpy as np
from PIL import Image

from fl_swarm_agent.run_log import EpisodeRecord, TransferRecord
from fl_swarm_sim.plots import (
    BarSeries,
    average_over_agents,
    plot_bar_panels,
    plot_bytes,
    plot_outcomes,
    plot_reward_bands,
    plot_reward_curve,
    plot_robot_rewards,
    rewards_by_robot,
    rolling_mean,
)


def records():
    rows = []
    for robot in range(3):
        for episode in range(12):
            outcome = "goal" if episode % 3 == 0 else "collision"
            rows.append(
                EpisodeRecord(
                    robot,
                    episode,
                    float(episode * (robot + 1)),
                    50,
                    outcome,
                    5.0,
                    float(episode),
                    0,
                    0,
                )
            )
    return rows


def test_average_is_over_agents_per_episode():
    rewards = rewards_by_robot(records())
    average = average_over_agents(rewards)
    assert average.shape == (12,)
    np.testing.assert_allclose(average, np.arange(12) * (1 + 2 + 3) / 3)


def test_average_uses_the_episodes_every_agent_finished():
    rewards = {0: np.array([1.0, 2.0, 3.0]), 1: np.array([3.0, 4.0])}
    np.testing.assert_allclose(average_over_agents(rewards), [2.0, 3.0])


def test_rolling_mean_is_trailing():
    np.testing.assert_allclose(rolling_mean(np.array([2.0, 4.0, 6.0, 8.0]), 2), [2, 3, 5, 7])


def test_every_plot_writes_a_real_png(tmp_path):
    transfers = [TransferRecord(float(t), t % 3, "up", "model_upload", t, 1000) for t in range(9)]
    paths = [
        plot_reward_curve(records(), tmp_path / "reward.png"),
        plot_robot_rewards(records(), tmp_path / "robots.png"),
        plot_bytes(transfers, tmp_path / "bytes.png", budget_bytes=20_000),
        plot_outcomes(records(), tmp_path / "outcomes.png"),
    ]
    for path in paths:
        with Image.open(path) as image:
            assert image.format == "PNG" and image.width > 300 and image.height > 200


def test_seed_bands_and_bar_panels_write_real_pngs_with_missing_values(tmp_path):
    # Prepare: one label with two seeds of unequal length, one without any; a NaN bar.
    curves = {"a": [np.arange(12.0), np.arange(10.0) + 1], "none": []}
    bars = {
        "ours": BarSeries([1.0, float("nan")], [0.5, float("nan")]),
        "paper": BarSeries([0.33, 2.0]),
    }

    # Execute
    paths = [
        plot_reward_bands(curves, tmp_path / "bands.png", title="bands"),
        plot_bar_panels(["x", "y"], [("N", "count", bars)], tmp_path / "bars.png"),
    ]

    # Assert
    for path in paths:
        with Image.open(path) as image:
            assert image.format == "PNG" and image.width > 300
            assert image.convert("L").getextrema()[0] < 128  # something dark was drawn
