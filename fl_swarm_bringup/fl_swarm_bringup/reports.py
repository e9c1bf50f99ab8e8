"""What a run directory says: merged logs, the paper's metrics, summary JSON and plots.

A run directory holds one folder per robot (``robot_<i>/``, see
:mod:`fl_swarm_agent.run_artifacts`), written by agent nodes or by the in-process runner alike.
:func:`write_report` merges them into ``episodes.csv`` and ``communication.csv`` at the top,
computes the metrics and writes ``summary.json`` and the PNG plots.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_agent.metrics import catastrophic_interference, failed_agents
from fl_swarm_agent.run_log import (
    COMMUNICATION_CSV,
    EPISODES_CSV,
    CsvLog,
    EpisodeRecord,
    TransferRecord,
    read_records,
)
from fl_swarm_bringup.plots import (
    average_over_agents,
    plot_bytes,
    plot_outcomes,
    plot_reward_curve,
    plot_robot_rewards,
    rewards_by_robot,
)

SUMMARY_JSON = "summary.json"
EVALUATION_JSON = "evaluation.json"
"""``fl-swarm evaluate``'s results under the training episodes' time limit."""


def time_limit_suffix(steps: int) -> str:
    """What the files of an evaluation under another time limit carry: ``-steps<N>``."""
    return f"-steps{steps}"


def time_limit_evaluation_json(steps: int) -> str:
    """``evaluate --steps N``'s results: ``evaluation-steps<N>.json``."""
    return f"evaluation{time_limit_suffix(steps)}.json"


PLOTS = {
    "reward_curve": "reward_curve.png",
    "robot_rewards": "robot_rewards.png",
    "bytes": "bytes.png",
    "outcomes": "outcomes.png",
}


def robot_dirs(run_dir: Path) -> list[Path]:
    return sorted(
        (p for p in run_dir.glob("robot_*") if p.is_dir()),
        key=lambda p: int(p.name.split("_")[1]),
    )


def load_episodes(run_dir: Path) -> list[EpisodeRecord]:
    """Every robot's episodes, ordered by (episode, robot)."""
    records = [
        record
        for directory in robot_dirs(run_dir)
        if (directory / EPISODES_CSV).is_file()
        for record in read_records(directory / EPISODES_CSV, EpisodeRecord)
    ]
    return sorted(records, key=lambda r: (r.episode, r.robot_id))


def load_transfers(run_dir: Path) -> list[TransferRecord]:
    records = [
        record
        for directory in robot_dirs(run_dir)
        if (directory / COMMUNICATION_CSV).is_file()
        for record in read_records(directory / COMMUNICATION_CSV, TransferRecord)
    ]
    return sorted(records, key=lambda r: (r.wall_time_s, r.robot_id))


def episodes_done(run_dir: Path) -> dict[int, int]:
    """Episodes finished per robot so far (cheap enough to poll for progress)."""
    counts: dict[int, int] = {}
    for directory in robot_dirs(run_dir):
        path = directory / EPISODES_CSV
        robot = int(directory.name.split("_")[1])
        counts[robot] = sum(1 for _ in read_records(path, EpisodeRecord)) if path.is_file() else 0
    return counts


def summarize(
    episodes: Sequence[EpisodeRecord],
    transfers: Sequence[TransferRecord],
    *,
    tail_fraction: float = 0.1,
) -> dict[str, Any]:
    """The paper's training metrics plus what a user checks first."""
    rewards = rewards_by_robot(episodes)
    average = average_over_agents(rewards)
    robots = sorted(rewards)
    summary: dict[str, Any] = {
        "robots": len(robots),
        "episodes_per_robot": {str(r): len(rewards[r]) for r in robots},
        "episodes": len(episodes),
    }
    if len(average):
        tail = max(1, math.ceil(tail_fraction * len(average)))
        common = len(average)
        matrix = np.stack([rewards[r][:common] for r in robots])
        last = [e for e in episodes if e.episode >= common - tail]
        summary.update(
            {
                "final_average_reward": float(average[-tail:].mean()),
                "best_average_reward": float(average.max()),
                "first_average_reward": float(average[:tail].mean()),
                "catastrophic_interference": catastrophic_interference(average),
                "failed_agents": failed_agents(matrix, k=max(1, min(10, common // 4 or 1))),
                "training_success_rate_last": sum(e.outcome == "goal" for e in last)
                / max(1, len(last)),
                "training_collision_rate_last": sum(e.outcome == "collision" for e in last)
                / max(1, len(last)),
                "tail_episodes": tail,
            }
        )
    up = sum(t.bytes for t in transfers if t.direction == "up")
    down = sum(t.bytes for t in transfers if t.direction == "down")
    summary.update(
        {
            "bytes_up": up,
            "bytes_down": down,
            "bytes_total": up + down,
            "bytes_per_robot": {
                str(r): sum(t.bytes for t in transfers if t.robot_id == r) for r in robots
            },
            "messages": len(transfers),
        }
    )
    return summary


def write_report(
    run_dir: Path, *, extra: dict[str, Any] | None = None, budget_bytes: int = 0
) -> dict[str, Any]:
    """Merge the robots' logs, write summary.json and the plots; returns the summary."""
    episodes = load_episodes(run_dir)
    transfers = load_transfers(run_dir)
    for name, record_type, records in (
        (EPISODES_CSV, EpisodeRecord, episodes),
        (COMMUNICATION_CSV, TransferRecord, transfers),
    ):
        merged = run_dir / name
        merged.unlink(missing_ok=True)
        with CsvLog(merged, record_type) as log:
            for record in records:
                log.write(record)
    summary = {**summarize(episodes, transfers), **(extra or {})}
    title = f"{extra.get('strategy', '')} — {run_dir.name}" if extra else run_dir.name
    plots = {
        "reward_curve": plot_reward_curve(episodes, run_dir / PLOTS["reward_curve"], title),
        "robot_rewards": plot_robot_rewards(episodes, run_dir / PLOTS["robot_rewards"]),
        "bytes": plot_bytes(transfers, run_dir / PLOTS["bytes"], budget_bytes),
        "outcomes": plot_outcomes(episodes, run_dir / PLOTS["outcomes"]),
    }
    summary["plots"] = {name: str(path.name) for name, path in plots.items()}
    (run_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2, default=_plain))
    return summary


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
