import numpy as np
from PIL import Image

from fl_swarm_agent.run_log import EpisodeRecord, TransferRecord
from fl_swarm_bringup.plots import (
    BarSeries,
    average_over_agents,
    outcome_shares,
    plot_bar_panels,
    plot_bytes,
    plot_outcome_panels,
    plot_outcomes,
    plot_reward_bands,
    plot_reward_curve,
    plot_robot_rewards,
    plot_trajectories,
    rewards_by_robot,
    rolling_mean,
)
from fl_swarm_sim.layouts import load_layout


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


def test_outcome_shares_are_per_episode_over_robots_and_sum_to_one():
    # Prepare: 3 robots, 12 episodes (goal every third, else collision); robot 2 has a 13th
    # episode, a timeout, that the others never reached.
    rows = [*records(), EpisodeRecord(2, 12, -5.0, 80, "timeout", 8.0, 12.0, 0, 0)]

    # Execute
    per_episode = outcome_shares(rows, window=1)
    rolled = outcome_shares(rows, window=3)

    # Assert
    assert len(per_episode["goal"]) == 12  # the episode not every robot reached is left out
    assert list(per_episode["goal"][:4]) == [1.0, 0.0, 0.0, 1.0]
    assert not per_episode["timeout"].any()
    assert rolled["goal"][2] == rolled["goal"][5] == 1 / 3
    total = sum(rolled.values())
    assert np.allclose(total, 1.0)


def test_outcome_panels_write_a_real_png_and_skip_labels_without_seeds(tmp_path):
    seeds = [outcome_shares(records(), window=3), outcome_shares(records()[:30], window=3)]

    path = plot_outcome_panels({"a": seeds, "none": []}, tmp_path / "outcomes.png", title="t")

    with Image.open(path) as image:
        assert image.format == "PNG" and image.width > 200
        assert image.convert("L").getextrema()[0] < 128


def test_trajectories_draw_a_missed_goal_where_it_is(tmp_path):
    # Prepare: robot 0 in the first room of the training layout; a success and a timeout that
    # ended 0.4 m short of its goal in the room's upper-right corner.
    layout = load_layout("train_4x4")
    paths = {0: [[(0.5, 0.5), (1.0, 0.6)], [(0.5, 1.5), (3.3, 3.3)]]}
    outcomes = {0: ["goal", "timeout"]}

    # Execute
    without = plot_trajectories(layout, paths, tmp_path / "without.png", outcomes=outcomes)
    marked = plot_trajectories(
        layout,
        paths,
        tmp_path / "marked.png",
        outcomes=outcomes,
        goals={0: [(1.0, 0.6), (3.6, 3.6)]},
    )

    # Assert: the only difference is the missed goal, in the upper right of the first of the
    # four panels (the success's goal is not drawn: its star is where the path ends).
    with Image.open(without) as a, Image.open(marked) as b:
        changed = np.asarray(a.convert("L")) != np.asarray(b.convert("L"))
    height, width = changed.shape
    rows, columns = np.nonzero(changed)
    assert len(rows) > 20
    assert width / 8 < columns.min() and columns.max() < width / 4
    assert rows.max() < height / 2
