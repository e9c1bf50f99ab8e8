"""Several runs side by side: one table (markdown and CSV), overlaid reward curves and bytes,
and, when runs were evaluated, their success rates and completion times as bars."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # the backend is chosen above, before pyplot loads
import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from fl_swarm_agent.run_log import EpisodeRecord, TransferRecord
from fl_swarm_bringup.plots import (
    BarSeries,
    average_over_agents,
    plot_bar_panels,
    rewards_by_robot,
    rolling_mean,
)
from fl_swarm_bringup.reports import EVALUATION_JSON, SUMMARY_JSON, load_episodes, load_transfers

REWARD_CURVES_PNG = "reward_curves.png"
BYTES_PNG = "bytes.png"
EVALUATION_PNG = "evaluation.png"

COLUMNS = (
    "run",
    "strategy",
    "seed",
    "episodes",
    "final_average_reward",
    "catastrophic_interference",
    "failed_agents",
    "training_success_rate_last",
    "bytes_total",
    "wall_time_s",
)


def _read_json(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.is_file() else {}


def comparison_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    rows = []
    for run_dir in run_dirs:
        summary = _read_json(run_dir / SUMMARY_JSON)
        if not summary:
            raise FileNotFoundError(f"{run_dir} has no {SUMMARY_JSON}: is it a finished run?")
        row: dict[str, Any] = {"run": run_dir.name, **{k: summary.get(k) for k in COLUMNS[1:]}}
        row["failed_agents"] = len(summary.get("failed_agents") or [])
        evaluation = _read_json(run_dir / EVALUATION_JSON)
        for layout, result in evaluation.get("layouts", {}).items():
            row[f"success_{layout}"] = result["success_rate"]
            row[f"completion_s_{layout}"] = result["completion_time_s"]
        rows.append(row)
    return rows


def _format(value: Any) -> str:
    if isinstance(value, float):
        return (
            "nan" if math.isnan(value) else f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
        )
    return str(value)


def cumulative_bytes(
    transfers: Sequence[TransferRecord],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """All robots' federated bytes summed over wall time: (times [s], cumulative bytes)."""
    ordered = sorted(transfers, key=lambda t: t.wall_time_s)
    times = np.array([t.wall_time_s for t in ordered], dtype=np.float64)
    return times, np.cumsum(np.array([t.bytes for t in ordered], dtype=np.float64))


def bytes_by_episode(episodes: Sequence[EpisodeRecord]) -> npt.NDArray[np.float64]:
    """Bytes sent and received by the whole swarm up to the end of each episode index, over
    the episodes every robot finished (each record carries its robot's cumulative bytes)."""
    by_robot: dict[int, list[tuple[int, int]]] = {}
    for record in episodes:
        total = record.bytes_sent + record.bytes_received
        by_robot.setdefault(record.robot_id, []).append((record.episode, total))
    if not by_robot:
        return np.zeros(0)
    curves = [[total for _, total in sorted(rows)] for rows in by_robot.values()]
    common = min(len(curve) for curve in curves)
    stacked = np.array([curve[:common] for curve in curves], dtype=np.float64)
    return np.asarray(stacked.sum(axis=0), dtype=np.float64)


def evaluation_panels(
    run_dirs: Sequence[Path],
) -> list[tuple[str, str, dict[str, BarSeries]]] | None:
    """Success rate and completion time per run (one bar series per evaluation layout; NaN
    where a run was not evaluated in it), or None when no run has an ``evaluation.json``."""
    results = [_read_json(run_dir / EVALUATION_JSON).get("layouts", {}) for run_dir in run_dirs]
    layouts = list(dict.fromkeys(layout for result in results for layout in result))
    if not layouts:
        return None

    def series(key: str) -> dict[str, BarSeries]:
        return {
            layout: BarSeries(
                [float(result[layout][key]) if layout in result else math.nan for result in results]
            )
            for layout in layouts
        }

    return [
        ("Evaluation success rate", "success rate", series("success_rate")),
        ("Completion time of successful episodes", "seconds", series("completion_time_s")),
    ]


def write_comparison(run_dirs: Sequence[Path], out: Path) -> Path:
    """Write ``table.md``, ``table.csv``, ``reward_curves.png``, ``bytes.png`` and, when a
    run was evaluated, ``evaluation.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / EVALUATION_PNG).unlink(missing_ok=True)  # not an earlier comparison's
    rows = comparison_rows(run_dirs)
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with open(out / "table.csv", "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_format(row.get(c, "")) for c in columns) + " |" for row in rows]
    (out / "table.md").write_text("\n".join(lines) + "\n")

    figure, axes = plt.subplots(figsize=(8, 4.5))
    for run_dir in run_dirs:
        average = average_over_agents(rewards_by_robot(load_episodes(run_dir)))
        if len(average):
            window = max(3, len(average) // 10)
            axes.plot(rolling_mean(average, window), label=run_dir.name)
    axes.set(xlabel="episode", ylabel="average reward (rolling)", title="Runs compared")
    axes.grid(alpha=0.3)
    axes.legend(fontsize="small")
    _save(figure, out / REWARD_CURVES_PNG)

    figure, (by_time, by_episode) = plt.subplots(1, 2, figsize=(11, 4.2))
    for run_dir in run_dirs:
        times, total = cumulative_bytes(load_transfers(run_dir))
        if len(times):
            by_time.step(times, total / 1e6, where="post", label=run_dir.name)
        per_episode = bytes_by_episode(load_episodes(run_dir))
        if len(per_episode):
            by_episode.plot(
                np.arange(1, len(per_episode) + 1), per_episode / 1e6, label=run_dir.name
            )
    by_time.set(
        xlabel="wall time [s]", ylabel="cumulative MB (all robots)", title="Bytes over time"
    )
    by_episode.set(xlabel="episode", ylabel="cumulative MB (all robots)", title="Bytes per episode")
    for axes in (by_time, by_episode):
        axes.grid(alpha=0.3)
        if axes.get_legend_handles_labels()[1]:
            axes.legend(fontsize="small")
    _save(figure, out / BYTES_PNG)

    panels = evaluation_panels(run_dirs)
    if panels is not None:
        plot_bar_panels([run_dir.name for run_dir in run_dirs], panels, out / EVALUATION_PNG)
    print((out / "table.md").read_text())
    return out


def _save(figure: Figure, path: Path) -> None:
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
