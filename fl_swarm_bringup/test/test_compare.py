"""``fl-swarm compare``: the table and the side-by-side figures of several runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fl_swarm_agent.run_log import (
    COMMUNICATION_CSV,
    EPISODES_CSV,
    CsvLog,
    EpisodeRecord,
    TransferRecord,
)
from fl_swarm_bringup.compare import (
    BYTES_PNG,
    EVALUATION_JSON,
    EVALUATION_PNG,
    REWARD_CURVES_PNG,
    bytes_by_episode,
    cumulative_bytes,
    evaluation_panels,
    write_comparison,
)
from fl_swarm_bringup.reports import write_report


def episode(robot: int, index: int, sent: int, received: int) -> EpisodeRecord:
    return EpisodeRecord(
        robot, index, -10.0 + index, 30, "timeout", 3.0, 1.0 + index, sent, received
    )


def fake_run(root: Path, name: str, upload: int, evaluation: dict | None = None) -> Path:
    """A finished 2-robot, 3-episode run: one upload of ``upload`` B and one download of
    ``upload + 1`` B per robot and episode; summary and plots by ``write_report``."""
    run_dir = root / name
    for robot in range(2):
        directory = run_dir / f"robot_{robot}"
        directory.mkdir(parents=True)
        with CsvLog(directory / EPISODES_CSV, EpisodeRecord) as episodes:
            for k in range(3):
                episodes.write(episode(robot, k, upload * (k + 1), (upload + 1) * (k + 1)))
        with CsvLog(directory / COMMUNICATION_CSV, TransferRecord) as transfers:
            for k in range(3):
                at = 1.0 + k + 0.1 * robot
                transfers.write(TransferRecord(at, robot, "up", "model_upload", k + 1, upload))
                transfers.write(
                    TransferRecord(at + 0.05, robot, "down", "global_model", k + 1, upload + 1)
                )
    write_report(run_dir, extra={"strategy": "flddpg", "seed": 0})
    if evaluation is not None:
        (run_dir / EVALUATION_JSON).write_text(json.dumps(evaluation))
    return run_dir


def layouts(**results: tuple[float, float]) -> dict:
    return {
        "layouts": {
            name: {"episodes": 20, "success_rate": rate, "completion_time_s": time}
            for name, (rate, time) in results.items()
        }
    }


def test_bytes_add_up_over_time_and_over_episodes(tmp_path):
    run_dir = fake_run(tmp_path, "a", upload=100)
    from fl_swarm_bringup.reports import load_episodes, load_transfers

    times, total = cumulative_bytes(load_transfers(run_dir))
    assert np.all(np.diff(times) >= 0)
    assert total[-1] == 2 * 3 * (100 + 101)
    np.testing.assert_array_equal(
        bytes_by_episode(load_episodes(run_dir)), [2 * 201 * (k + 1) for k in range(3)]
    )


def test_bytes_by_episode_stops_at_the_episodes_every_robot_finished():
    records = [episode(0, k, 10 * (k + 1), 0) for k in range(3)] + [episode(1, 0, 5, 5)]
    np.testing.assert_array_equal(bytes_by_episode(records), [20])
    assert len(bytes_by_episode([])) == 0


def test_evaluation_bars_show_each_run_per_layout_and_none_where_missing(tmp_path):
    a = fake_run(tmp_path, "a", 100, layouts(train_4x4=(0.4, 9.0), eval_real_4x3=(0.45, 7.4)))
    b = fake_run(tmp_path, "b", 100, layouts(train_4x4=(0.25, 11.5)))
    c = fake_run(tmp_path, "c", 100)
    success, completion = evaluation_panels([a, b, c])
    assert list(success[2]) == ["train_4x4", "eval_real_4x3"]
    assert list(success[2]["train_4x4"].values[:2]) == [0.4, 0.25]
    assert math.isnan(success[2]["train_4x4"].values[2])
    eval_layout = completion[2]["eval_real_4x3"].values
    assert eval_layout[0] == 7.4 and math.isnan(eval_layout[1]) and math.isnan(eval_layout[2])
    assert evaluation_panels([c]) is None


def test_compare_writes_the_table_and_every_figure(tmp_path):
    a = fake_run(tmp_path, "a", 100, layouts(train_4x4=(0.4, 9.0)))
    b = fake_run(tmp_path, "b", 50)
    out = write_comparison([a, b], tmp_path / "cmp")
    for name in ("table.md", "table.csv", REWARD_CURVES_PNG, BYTES_PNG, EVALUATION_PNG):
        assert (out / name).stat().st_size > 0, name
    table = (out / "table.md").read_text()
    assert "success_train_4x4" in table and "| a |" in table and "| b |" in table
    # Without evaluated runs there is no evaluation figure, not even an earlier one.
    write_comparison([b], out)
    assert not (out / EVALUATION_PNG).exists()
    assert (out / BYTES_PNG).is_file()
