"""Snapshots of an in-process run: a run stopped and resumed ends exactly as one never stopped."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.robot import Phase
from fl_swarm_agent.run_log import EpisodeRecord, read_records
from fl_swarm_bringup.in_process import InProcessSwarm, final_weights
from fl_swarm_bringup.snapshot import (
    SnapshotError,
    SnapshotSchedule,
    can_snapshot,
    latest_snapshot,
    save_snapshot,
    snapshot_dir,
)
from fl_swarm_sim.arena import Arena, ArenaConfig
from fl_swarm_sim.lidar import LDS_01

torch.set_num_threads(1)

EVERY_30_STEPS = SnapshotSchedule(every_s=1e9, every_steps=30)
NOISY_LIDAR = dataclasses.replace(LDS_01, noise_std=0.01)
"""Lidar noise draws from the arena's own generator, which a snapshot must carry on."""


def tiny_config(strategy: str, *extra: str) -> AgentConfig:
    return apply_overrides(
        AgentConfig(),
        [
            f"federated.strategy={strategy}",
            "seed=5",
            "training.num_robots=2",
            "training.episodes=4",
            "training.steps_per_episode=40",
            "network.hidden_sizes=[24,24]",
            "ddpg.batch_size=16",
            "ddpg.learning_starts=16",
            "federated.min_participants=2",
            "federated.budget_bytes=0",
            "federated.sync_period=1",
            *extra,
        ],
    )


def swarm(config, run_dir, snapshots=None):
    return InProcessSwarm(
        config,
        ArenaConfig(num_robots=2, seed=config.seed, lidar=NOISY_LIDAR),
        run_dir=run_dir,
        tensorboard=False,
        snapshots=snapshots,
    )


def without_wall_time(records):
    return [dataclasses.replace(r, wall_time_s=0.0) for r in records]


def logged(run_dir, robot):
    path = run_dir / f"robot_{robot}" / "episodes.csv"
    return without_wall_time(read_records(path, EpisodeRecord))


LEARNER_OPTIONS = (
    "ddpg.algorithm=td3",
    "observation.history=2",
    "observation.previous_action=true",
    "network.obs_dim=52",
    "training.curriculum=true",
    "training.curriculum_start_m=1.2",
    "training.curriculum_window=1",
    "training.curriculum_success=0.0",
)
"""TD3 on a scan history and the previous command, goals widening every episode: the learner
state a snapshot must carry beyond the paper's (the observation stack, the curriculum)."""


@pytest.mark.parametrize(
    ("strategy", "options"),
    [
        ("iddpg", ()),
        ("flddpg", ()),
        ("seddpg", ()),
        ("snddpg", ()),
        ("flddpg", LEARNER_OPTIONS),
    ],
    ids=["iddpg", "flddpg", "seddpg", "snddpg", "flddpg-td3-history-curriculum"],
)
def test_a_run_stopped_and_resumed_from_its_snapshot_ends_as_one_never_stopped(
    tmp_path, strategy, options
):
    config = tiny_config(strategy, *options)
    whole = swarm(config, tmp_path / "whole").run()

    interrupted = tmp_path / "interrupted"
    # The "crash": the process stops at step 100, 10-40 steps after its last snapshot.
    first = swarm(config, interrupted, EVERY_30_STEPS).run(max_steps=100)
    assert first.snapshots_saved >= 2
    snapshot = latest_snapshot(interrupted)
    assert snapshot is not None
    assert not (snapshot_dir(interrupted) / "step_0000030").exists(), "old snapshots are pruned"

    resumed_swarm = swarm(config, interrupted, EVERY_30_STEPS)
    resume = resumed_swarm.resume()
    assert 0 < resume.step < 100 and resume.snapshot == snapshot.name
    # Restored in the middle of an episode, not only between episodes.
    assert any(c.phase is Phase.RUNNING and c._episode.steps > 0 for c in resumed_swarm.controllers)
    resumed = resumed_swarm.run()

    assert resumed.steps == whole.steps
    assert without_wall_time(resumed.episodes) == without_wall_time(whole.episodes)
    for ours, theirs in zip(
        final_weights(resumed.controllers), final_weights(whole.controllers), strict=True
    ):
        assert ours.keys() == theirs.keys()
        assert all(np.array_equal(ours[k], theirs[k]) for k in ours)
    if strategy == "snddpg":
        ours, theirs = resumed.server.learner.get_weights(), whole.server.learner.get_weights()
        assert all(np.array_equal(ours[k], theirs[k]) for k in ours)
    for robot in (0, 1):
        # The logs hold every episode once, as the uninterrupted run's; what the stop made the
        # robot play again is kept aside.
        assert logged(interrupted, robot) == logged(tmp_path / "whole", robot)
        # The episodes the stop made it play again were the same both times.
        lost = interrupted / f"robot_{robot}" / "episodes.lost.csv"
        if lost.exists():
            replayed = without_wall_time(read_records(lost, EpisodeRecord))
            assert (
                replayed
                == logged(tmp_path / "whole", robot)[replayed[0].episode :][: len(replayed)]
            )
    assert resumed.resumes == [resume]


def test_a_second_resume_remembers_the_first(tmp_path):
    config = tiny_config("flddpg")
    swarm(config, tmp_path, EVERY_30_STEPS).run(max_steps=70)
    once = swarm(config, tmp_path, EVERY_30_STEPS)
    first = once.resume()
    once.run(max_steps=140)
    twice = swarm(config, tmp_path, EVERY_30_STEPS)
    second = twice.resume()
    assert second.step > first.step
    assert twice.run().resumes == [first, second]


def test_the_elapsed_time_goes_on_from_the_snapshot(tmp_path):
    config = tiny_config("iddpg")
    swarm(config, tmp_path, EVERY_30_STEPS).run(max_steps=40)
    state = json.loads((latest_snapshot(tmp_path) / "swarm.json").read_text())
    resumed = swarm(config, tmp_path, EVERY_30_STEPS)
    resumed.resume()
    assert resumed.elapsed() >= state["elapsed_s"] > 0


def test_a_snapshot_waits_for_the_server_to_be_between_rounds(tmp_path):
    config = tiny_config("flddpg")
    open_round = swarm(config, tmp_path / "b")
    # Step by hand until one robot has uploaded to round 1 and the other has not.
    observation = open_round.arena.reset()
    robot_0 = open_round.controllers[0]
    for step in range(1, 200):
        decision = robot_0.on_observation(
            observation.ranges[0],
            open_round.geometry,
            tuple(observation.poses[0]),
            tuple(observation.goals[0]),
            step * open_round.period,
        )
        open_round._handle(robot_0, decision)
        if not can_snapshot(open_round):
            break
        observation = open_round.arena.step(np.zeros((2, 2)))
    assert open_round.server.collector.payloads.keys() == {0}
    with pytest.raises(SnapshotError, match="open round"):
        save_snapshot(open_round, tmp_path / "b", step=step, observation=observation)
    assert latest_snapshot(tmp_path / "b") is None


def test_resuming_refuses_another_runs_snapshot_and_a_run_without_one(tmp_path):
    swarm(tiny_config("flddpg"), tmp_path, EVERY_30_STEPS).run(max_steps=40)
    with pytest.raises(SnapshotError, match="seed 5, this run 6"):
        swarm(tiny_config("flddpg", "seed=6"), tmp_path).resume()
    with pytest.raises(SnapshotError, match="strategy 'flddpg', this run 'iddpg'"):
        swarm(tiny_config("iddpg"), tmp_path).resume()
    with pytest.raises(SnapshotError, match="holds no snapshot"):
        swarm(tiny_config("flddpg"), tmp_path / "empty").resume()


def test_a_torn_snapshot_leaves_the_committed_one(tmp_path):
    config = tiny_config("iddpg")
    swarm(config, tmp_path, EVERY_30_STEPS).run(max_steps=40)
    committed = latest_snapshot(tmp_path)
    (snapshot_dir(tmp_path) / "step_0000060.partial").mkdir()  # a kill while writing
    assert latest_snapshot(tmp_path) == committed
    resumed = swarm(config, tmp_path, EVERY_30_STEPS)
    assert resumed.resume().snapshot == committed.name


def test_schedules_are_checked():
    with pytest.raises(ValueError, match="every_s"):
        SnapshotSchedule(every_s=0)
    with pytest.raises(ValueError, match="every_steps"):
        SnapshotSchedule(every_steps=0)
    schedule = SnapshotSchedule(every_s=60, every_steps=100)
    assert not schedule.due(seconds_since=59, steps_since=99)
    assert schedule.due(seconds_since=60, steps_since=0)
    assert schedule.due(seconds_since=0, steps_since=100)


def test_an_arena_restored_from_its_state_goes_on_as_the_original():
    config = ArenaConfig(num_robots=3, seed=2, lidar=NOISY_LIDAR)
    commands = np.array([[0.2, 0.5], [0.15, -1.0], [0.22, 0.0]])
    with Arena(config) as original, Arena(config) as copy:
        original.reset()
        for _ in range(15):
            original.step(commands)
        copy.load_state_dict(json.loads(json.dumps(original.state_dict())))
        for _ in range(40):
            a, b = original.step(commands), copy.step(commands)
            for field in ("ranges", "poses", "collided", "episode_steps"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
            done = np.flatnonzero(a.done)
            if len(done):
                a, b = original.reset_robots(done), copy.reset_robots(done)
                np.testing.assert_array_equal(a.goals, b.goals)


def test_the_command_line_names_why_an_in_process_run_cannot_resume(tmp_path, capsys):
    # Prepare: a finished tiny run (its snapshot is removed once it finishes).
    from fl_swarm_bringup import cli

    argv = [
        "train", "--in-process", "--strategy", "iddpg", "--robots", "2", "--episodes", "2",
        "--steps", "20", "--set", "network.hidden_sizes=[16,16]", "--set", "ddpg.batch_size=8",
        "--set", "ddpg.learning_starts=8", "--runs-dir", str(tmp_path), "--name", "r",
        "--snapshot-every", "0.01",
    ]  # fmt: skip
    assert cli.main(argv) == 0
    run_dir = tmp_path / "r"
    assert not snapshot_dir(run_dir).exists()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert "resumes" not in summary
    capsys.readouterr()

    # Execute, Assert: a finished run has nothing to resume ...
    assert cli.main([*argv, "--resume"]) == 1
    assert "is a finished run (summary.json): nothing to resume" in capsys.readouterr().err
    # ... and one that stopped before its first snapshot cannot be resumed either.
    (run_dir / "summary.json").unlink()
    assert cli.main([*argv, "--resume"]) == 1
    assert "holds no snapshot: the run stopped before its first one" in capsys.readouterr().err
    assert cli.main([*argv[:-2], "--snapshot-every", "-1", "--name", "other"]) == 1
    assert "--snapshot-every must be >= 0 s, got -1" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()
