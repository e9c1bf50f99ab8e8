"""``fl-swarm evaluate RUN``: a GIF of one evaluation episode per layout (``--animate``), and a
time limit other than training's (``--steps``)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from fl_swarm_bringup import cli

TINY = ["network.hidden_sizes=[16,16]", "ddpg.batch_size=8", "ddpg.learning_starts=8"]


@pytest.mark.slow
def test_evaluate_animate_writes_a_gif_of_one_episode_per_layout(tmp_path: Path) -> None:
    # Prepare: a trained two-robot run (one short episode each).
    argv = ["train", "--in-process", "--robots", "2", "--episodes", "1", "--steps", "40"]
    argv += ["--runs-dir", str(tmp_path), "--name", "run"]
    assert cli.main(argv + [a for o in TINY for a in ("--set", o)]) == 0
    run_dir = tmp_path / "run"

    # Execute: 10-step episodes (drawing frames is the slow part).
    code = cli.main(["evaluate", str(run_dir), "--episodes", "2", "--steps", "10", "--animate"])

    # Assert: one GIF per layout, named in the evaluation's JSON, whose frames show robots moving.
    assert code == 0
    evaluation = json.loads((run_dir / "evaluation-steps10.json").read_text())
    for layout in ("train_4x4", "eval_real_4x3-solo", "eval_real_4x3-swarm"):
        assert evaluation["layouts"][layout]["animation"] == f"eval_{layout}-steps10.gif"
        frames = imageio.mimread(run_dir / f"eval_{layout}-steps10.gif")
        # The start, up to 10 steps, and the step on which the last robot's reset is requested.
        assert 2 <= len(frames) <= 10 + 2
        assert not np.array_equal(frames[0], frames[-1])


@pytest.mark.slow
def test_evaluate_steps_sets_the_time_limit_and_keeps_the_runs_own_evaluation(
    tmp_path: Path,
) -> None:
    # Prepare: a trained two-robot run of 40-step episodes, evaluated as trained.
    argv = ["train", "--in-process", "--robots", "2", "--episodes", "1", "--steps", "40"]
    argv += ["--runs-dir", str(tmp_path), "--name", "run"]
    assert cli.main(argv + [a for o in TINY for a in ("--set", o)]) == 0
    run_dir = tmp_path / "run"
    assert cli.main(["evaluate", str(run_dir), "--episodes", "2"]) == 0
    own = (run_dir / "evaluation.json").read_text()

    # Execute: the same policies with a 3-step limit.
    code = cli.main(["evaluate", str(run_dir), "--episodes", "2", "--steps", "3"])

    # Assert: separate files; every episode ended within 3 steps, and the run's own evaluation
    # (40-step limit) is untouched.
    assert code == 0
    assert (run_dir / "evaluation.json").read_text() == own
    short = json.loads((run_dir / "evaluation-steps3.json").read_text())
    assert short["max_steps"] == 3 and short["time_limit_s"] == pytest.approx(0.3)
    assert json.loads(own)["max_steps"] == 40
    for layout in ("train_4x4", "eval_real_4x3-solo", "eval_real_4x3-swarm"):
        result = short["layouts"][layout]
        assert result["picture"] == f"eval_{layout}-steps3.png"
        assert (run_dir / result["picture"]).is_file()
        with open(run_dir / result["episodes_csv"], newline="") as stream:
            rows = list(csv.DictReader(stream))
        assert len(rows) == result["episodes"] == 4
        assert max(int(r["steps"]) for r in rows) <= 3
        assert {r["outcome"] for r in rows} <= {"goal", "collision", "timeout"}
        timeouts = sum(r["outcome"] == "timeout" for r in rows)
        assert result["timeout_rate"] == pytest.approx(timeouts / 4)
        assert 0 <= result["stalled_rate"] <= result["timeout_rate"]
        # Where each episode started, was going and ended, in the episodes' order.
        with open(run_dir / result["paths_csv"], newline="") as stream:
            paths = list(csv.DictReader(stream))
        assert [(p["robot_id"], p["episode"], p["outcome"]) for p in paths] == [
            (r["robot_id"], r["episode"], r["outcome"]) for r in rows
        ]
        for p in paths:
            start, end = (
                (float(p["start_x"]), float(p["start_y"])),
                (float(p["end_x"]), float(p["end_y"])),
            )
            goal = (float(p["goal_x"]), float(p["goal_y"]))
            assert float(p["path_m"]) >= math.dist(start, end) - 1e-9
            assert float(p["path_m"]) <= 3 * 0.25 * 0.1 + 1e-6  # 3 steps at ≤ 0.25 m/s
            assert math.dist(start, goal) > 0.5  # a goal is sampled away from its start
        for robot in ("0", "1"):  # a new goal every episode
            goals = [(p["goal_x"], p["goal_y"]) for p in paths if p["robot_id"] == robot]
            assert len(set(goals)) == len(goals) == 2


def test_evaluate_refuses_a_time_limit_below_one_step(tmp_path: Path) -> None:
    assert cli.main(["evaluate", str(tmp_path), "--steps", "0"]) == 1


def test_a_stall_is_a_timeout_that_ended_where_it_started() -> None:
    from fl_swarm_agent.run_log import EpisodeRecord
    from fl_swarm_bringup.evaluation import STALL_RADIUS_M, stalled_share

    def episode(robot: int, index: int, outcome: str) -> EpisodeRecord:
        return EpisodeRecord(robot, index, 0.0, 10, outcome, 1.0, 1.0, 0, 0)

    near = STALL_RADIUS_M / 2
    records = [
        episode(0, 0, "timeout"),  # stood still: a stall
        episode(0, 1, "timeout"),  # wandered off: not a stall
        episode(1, 0, "collision"),  # crashed where it started: not a stall
        episode(1, 1, "timeout"),  # back at its start: counted too (net displacement)
    ]
    trajectories = {
        0: [[(1.0, 1.0), (1.0 + near, 1.0)], [(1.0, 1.0), (2.0, 1.0)]],
        1: [[(0.5, 0.5), (0.5, 0.5)], [(3.0, 3.0), (2.0, 2.0), (3.0, 3.0 + near)]],
    }

    assert stalled_share(records, trajectories) == pytest.approx(2 / 4)


def _train_tiny(runs_dir: Path, name: str, seed: int) -> Path:
    argv = ["train", "--in-process", "--robots", "2", "--episodes", "1", "--steps", "40"]
    argv += ["--seed", str(seed), "--runs-dir", str(runs_dir), "--name", name]
    assert cli.main(argv + [a for o in TINY for a in ("--set", o)]) == 0
    return runs_dir / name


def _episodes_of(run_dir: Path, entry: dict[str, object]) -> list[tuple[str, ...]]:
    """(robot, start, goal) of every episode of one evaluation, from its paths CSV."""
    with open(run_dir / str(entry["paths_csv"]), newline="") as stream:
        keys = ("robot_id", "start_x", "start_y", "goal_x", "goal_y")
        return [tuple(row[k] for k in keys) for row in csv.DictReader(stream)]


@pytest.mark.slow
def test_evaluation_reports_held_out_test_episodes_in_rooms_solo_and_swarm(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Prepare: two runs of different training seeds.
    first, second = _train_tiny(tmp_path, "a", seed=0), _train_tiny(tmp_path, "b", seed=1)

    # Execute: the default evaluation, and one on validation episodes.
    assert cli.main(["evaluate", str(first), "--episodes", "3"]) == 0
    assert cli.main(["evaluate", str(second), "--episodes", "3"]) == 0
    reported = (first / "evaluation.json").read_text()
    capsys.readouterr()
    assert cli.main(["evaluate", str(first), "--episodes", "3", "--set", "validation"]) == 0

    # Assert: test episodes, every evaluation with its mode, count and Wilson interval.
    test = json.loads(reported)
    assert (test["protocol"], test["episode_set"], test["chooses"]) == (2, "test", False)
    modes = {key: (e["layout"], e["mode"]) for key, e in test["layouts"].items()}
    assert modes == {
        "train_4x4": ("train_4x4", "rooms"),
        "eval_real_4x3-solo": ("eval_real_4x3", "solo"),
        "eval_real_4x3-swarm": ("eval_real_4x3", "swarm"),
    }
    for key, entry in test["layouts"].items():
        assert entry["episodes"] == entry["distinct_episodes"] == 6, key
        low, high = entry["success_interval_95"]
        assert 0.0 <= low <= entry["success_rate"] <= high <= 1.0
        assert entry["successes"] == round(6 * entry["success_rate"])
    assert test["layouts"]["eval_real_4x3-swarm"]["robots_together"] is True
    assert test["layouts"]["eval_real_4x3-solo"]["robots_together"] is False
    # Alone in the unseen arena, each robot has its own episodes.
    solo = _episodes_of(first, test["layouts"]["eval_real_4x3-solo"])
    assert not {e[1:] for e in solo if e[0] == "0"} & {e[1:] for e in solo if e[0] == "1"}
    # Every run is measured on the same episodes where the robots cannot disturb each other.
    other = json.loads((second / "evaluation.json").read_text())
    for key in ("train_4x4", "eval_real_4x3-solo"):
        assert _episodes_of(first, test["layouts"][key]) == _episodes_of(
            second, other["layouts"][key]
        )
    # Validation: its own files and episodes, said to be for choosing; the report is untouched.
    assert (first / "evaluation.json").read_text() == reported
    validation = json.loads((first / "evaluation-validation.json").read_text())
    assert (validation["episode_set"], validation["chooses"]) == ("validation", True)
    assert "for choosing" in capsys.readouterr().err
    for key, entry in validation["layouts"].items():
        assert entry["picture"] == f"eval_{key}-validation.png"
        assert not set(_episodes_of(first, entry)) & set(_episodes_of(first, test["layouts"][key]))


@pytest.mark.slow
def test_more_robots_than_rooms_are_evaluated_each_in_its_own_room_on_the_swarms_episodes(
    tmp_path: Path,
) -> None:
    # Prepare: six robots trained in the four rooms (two rooms hold two), and four.
    from fl_swarm_sim.arena import Arena, ArenaConfig
    from fl_swarm_sim.episode_sets import held_out_seed

    six, four = (tmp_path / "six", tmp_path / "four")
    for run, robots in ((six, 6), (four, 4)):
        argv = ["train", "--in-process", "--robots", str(robots), "--episodes", "1"]
        argv += ["--steps", "40", "--runs-dir", str(tmp_path), "--name", run.name]
        assert cli.main(argv + [a for o in TINY for a in ("--set", o)]) == 0

    # Execute
    for run in (six, four):
        evaluate = ["evaluate", str(run), "--episodes", "2", "--layouts", "train_4x4"]
        assert cli.main(evaluate) == 0

    # Assert: one `rooms` evaluation of all six, robots 0-3 on exactly the four robots' episodes,
    # robots 4 and 5 in rooms 0 and 1 with what they have in the whole six-robot world (not
    # robots 0 and 1's again, nor all six alone in room 0).
    result = json.loads((six / "evaluation.json").read_text())["layouts"]
    assert list(result) == ["train_4x4"] and result["train_4x4"]["mode"] == "rooms"
    episodes = _episodes_of(six, result["train_4x4"])
    assert len(episodes) == 12
    by_four = _episodes_of(
        four, json.loads((four / "evaluation.json").read_text())["layouts"]["train_4x4"]
    )
    assert [e for e in episodes if int(e[0]) < 4] == by_four
    whole = Arena(ArenaConfig(num_robots=6, seed=held_out_seed("test", "train_4x4")))
    assert list(whole.arena_index) == [0, 1, 2, 3, 0, 1]
    whole.reset()  # every robot's first episode
    for robot in (4, 5):
        first = next(e for e in episodes if int(e[0]) == robot)
        start = [float(v) for v in first[1:3]]
        goal = [float(v) for v in first[3:5]]
        assert start == pytest.approx(whole.poses[robot][:2].tolist(), abs=1e-3)
        assert goal == pytest.approx(whole.goals[robot].tolist(), abs=1e-3)
