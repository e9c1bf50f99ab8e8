"""The in-process swarm: deterministic, and a hard FLDDPG round really averages the robots."""

import numpy as np
import pytest
import torch

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.run_log import EpisodeRecord, TransferRecord, read_records
from fl_swarm_bringup.in_process import InProcessSwarm, final_weights
from fl_swarm_msgs_py.wire import GlobalModel, ModelUpload, encoded_size
from fl_swarm_sim.arena import ArenaConfig

torch.set_num_threads(1)


def tiny_config(*extra: str) -> AgentConfig:
    return apply_overrides(
        AgentConfig(),
        [
            "training.num_robots=2",
            "training.episodes=2",
            "training.steps_per_episode=40",
            "network.hidden_sizes=[24,24]",
            "ddpg.batch_size=16",
            "ddpg.learning_starts=16",
            "federated.min_participants=2",
            "federated.budget_bytes=0",
            *extra,
        ],
    )


def run(config, tmp_path=None):
    swarm = InProcessSwarm(config, ArenaConfig(num_robots=2, seed=config.seed), run_dir=tmp_path)
    return swarm.run(max_steps=5_000)


def test_the_same_seed_gives_the_same_run():
    first, second = run(tiny_config("seed=3")), run(tiny_config("seed=3"))
    assert [e.reward for e in first.episodes] == [e.reward for e in second.episodes]
    for a, b in zip(
        final_weights(first.controllers), final_weights(second.controllers), strict=True
    ):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    different = run(tiny_config("seed=4"))
    assert [e.reward for e in first.episodes] != [e.reward for e in different.episodes]


def test_a_hard_round_leaves_every_robot_with_the_average_of_the_uploads():
    # One episode each, then round 1 with τ = 0: the merge is the last thing that happens.
    config = tiny_config("training.episodes=1", "federated.soft_update_tau=0.0")
    result = run(config)
    (closed,) = result.server.history
    uploads = [closed.payloads[i] for i in (0, 1)]
    assert all(isinstance(u, ModelUpload) for u in uploads)
    for controller in result.controllers:
        weights = controller.agent.get_weights()
        for name, value in weights.items():
            expected = (uploads[0].tensors[name].astype(np.float64) + uploads[1].tensors[name]) / 2
            np.testing.assert_allclose(value, expected, rtol=0, atol=1e-7)
    # The robots had trained apart: the average differs from each upload.
    name = (
        "actor.fc1.weight"
        if "actor.fc1.weight" in uploads[0].tensors
        else next(iter(uploads[0].tensors))
    )
    assert not np.array_equal(uploads[0].tensors[name], uploads[1].tensors[name])


def test_the_run_directory_logs_episodes_and_exact_bytes(tmp_path):
    config = tiny_config("training.episodes=2")
    result = run(config, tmp_path)
    episodes = [
        record
        for robot in (0, 1)
        for record in read_records(tmp_path / f"robot_{robot}" / "episodes.csv", EpisodeRecord)
    ]
    transfers = [
        record
        for robot in (0, 1)
        for record in read_records(
            tmp_path / f"robot_{robot}" / "communication.csv", TransferRecord
        )
    ]
    assert sorted(episodes, key=str) == sorted(result.episodes, key=str) and len(episodes) == 4
    assert list((tmp_path / "robot_0" / "tensorboard").glob("events.out.tfevents.*"))
    ups = [t for t in transfers if t.direction == "up"]
    downs = [t for t in transfers if t.direction == "down"]
    assert len(ups) == 4 and len(downs) == 4  # 2 rounds × 2 robots, each way
    (round_one, round_two) = result.server.history
    assert round_one.payloads == {}  # only the latest round's uploads are kept
    assert sorted(t.round for t in ups) == [1, 1, 2, 2]
    for t in ups:
        if t.round == 2:
            assert t.bytes == encoded_size(round_two.payloads[t.robot_id])
    assert {t.kind for t in downs} == {GlobalModel.KIND.value}


@pytest.mark.parametrize("strategy", ["iddpg", "snddpg", "seddpg"])
def test_every_strategy_completes(strategy):
    result = run(tiny_config(f"federated.strategy={strategy}"))
    assert len(result.episodes) == 4
    sent = sum(c.ledger.spent() for c in result.controllers)
    assert (sent == 0) == (strategy == "iddpg")


def test_a_curriculum_places_each_training_goal_within_the_robots_reach():
    # Prepare: promote after every episode (window 1, any success rate), 1.2 m then +0.4 m.
    config = tiny_config(
        "training.episodes=4",
        "training.curriculum=true",
        "training.curriculum_start_m=1.2",
        "training.curriculum_step_m=0.4",
        "training.curriculum_window=1",
        "training.curriculum_success=0.0",
    )
    starts: dict[tuple[int, int], float] = {}

    def note_new_episodes(observation):
        for i, episode in enumerate(observation.episode_ids):
            distance = float(np.linalg.norm(observation.poses[i, :2] - observation.goals[i]))
            starts.setdefault((i, int(episode)), distance)

    # Execute
    swarm = InProcessSwarm(
        config, ArenaConfig(num_robots=2, seed=1), on_observation=note_new_episodes
    )
    result = swarm.run(max_steps=5_000)

    # Assert: episode k of each robot had its goal within 1.2 + 0.4 k m of its start.
    assert sorted(starts) == [(i, k) for i in (0, 1) for k in range(4)]
    for (robot, episode), distance in starts.items():
        assert 1.0 <= distance <= 1.2 + 0.4 * episode + 1e-9, (robot, episode, distance)
    assert [c.curriculum.promotions for c in result.controllers] == [4, 4]
