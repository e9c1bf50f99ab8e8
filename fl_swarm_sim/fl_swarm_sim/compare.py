"""Several runs side by side: one table (markdown and CSV) and overlaid reward curves."""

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

from fl_swarm_sim.plots import average_over_agents, rewards_by_robot, rolling_mean
from fl_swarm_sim.reports import SUMMARY_JSON, load_episodes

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
        evaluation = _read_json(run_dir / "evaluation.json")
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


def write_comparison(run_dirs: Sequence[Path], out: Path) -> Path:
    """Write ``table.md``, ``table.csv`` and ``reward_curves.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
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
    figure.tight_layout()
    figure.savefig(out / "reward_curves.png", dpi=110)
    plt.close(figure)
    print((out / "table.md").read_text())
    return out
