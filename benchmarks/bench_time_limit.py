"""Evaluation success under the paper's time limit (1024 steps, 102 s) of runs trained on shorter
episodes: how many of their evaluation timeouts were robots on their way, and how many stuck.

``make_run``-scale runs train on episodes of at most 250 steps (25 s) and ``--evaluate`` them with
that limit. The paper's episodes, training and evaluation, last up to 1024 steps. For every
finished run (an ``evaluation.json``) under ``--runs`` this runs
``fl-swarm evaluate RUN --steps 1024`` (same policies, same starts and goals, only the limit
differs) unless its ``evaluation-steps1024.json`` exists, ``--jobs`` at a time, and writes
``benchmarks/results/time_limit.json`` and ``time_limit.png`` (success at both limits per run).

    python benchmarks/bench_time_limit.py [--jobs 2] [--steps 1024] [--runs DIR ...] [--report-only]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_bringup.evaluation import evaluation_entry
from fl_swarm_bringup.reports import EVALUATION_JSON, time_limit_evaluation_json

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
DEFAULT_RUNS = (
    ROOT / "runs" / "ablation",
    ROOT / "runs" / "experiment-paper-make_run" / "runs",
    ROOT / "runs" / "experiment-improved-make_run" / "runs",
)
LAYOUTS = ("train_4x4", "eval_real_4x3")


def finished_runs(folders: list[Path]) -> list[Path]:
    """Every run directory with an evaluation, in the folders given (or the folders themselves)."""
    runs: list[Path] = []
    for folder in folders:
        if (folder / EVALUATION_JSON).is_file():
            runs.append(folder)
        elif folder.is_dir():
            runs += sorted(p for p in folder.iterdir() if (p / EVALUATION_JSON).is_file())
        else:
            raise SystemExit(f"bench_time_limit: {folder} is not a directory")
    return runs


def outcome_rates(evaluation: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The rates of the training rooms and of the unseen arena one robot at a time (as the
    old-protocol files had them), by layout."""
    keys = ("success_rate", "collision_rate", "timeout_rate", "stalled_rate", "completion_time_s")
    rates = {}
    for layout, mode in zip(LAYOUTS, ("rooms", "solo"), strict=True):
        found = evaluation_entry(evaluation, mode)
        if found is not None:
            rates[layout] = {k: found[1].get(k) for k in keys}
    return rates


def label(run: Path) -> str:
    group = run.parent.parent.name if run.parent.name == "runs" else run.parent.name
    return f"{group}/{run.name}"


def plot(rows: list[dict[str, Any]], steps: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(16, 0.32 * len(rows) + 2.5), sharey=True)
    y = np.arange(len(rows))
    for axis, layout, title in zip(axes, LAYOUTS, ("training arenas", "unseen arena"), strict=True):
        own = [100 * r["own_limit"].get(layout, {}).get("success_rate", np.nan) for r in rows]
        long = [100 * r["long_limit"].get(layout, {}).get("success_rate", np.nan) for r in rows]
        axis.barh(y + 0.2, own, height=0.4, label="the run's own limit (make_run: 250 steps, 25 s)")
        axis.barh(y - 0.2, long, height=0.4, label=f"paper's limit ({steps} steps)")
        axis.axvline(26, color="grey", linestyle=":", label="paper's FLDDPG (26 %)")
        axis.axvline(80 if layout == "train_4x4" else 60, color="red", linestyle="--", label="goal")
        axis.set_title(title)
        axis.set_xlabel("evaluation success [%]")
        axis.set_xlim(0, 100)
    axes[0].set_yticks(y, [r["run"] for r in rows], fontsize=8)
    axes[0].invert_yaxis()
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=9)
    fig.suptitle("The same policies, starts and goals, evaluated with two time limits")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", type=Path, default=list(DEFAULT_RUNS))
    parser.add_argument("--steps", type=int, default=1024, help="the longer time limit")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--report-only", action="store_true", help="evaluate nothing; tabulate what was evaluated"
    )
    args = parser.parse_args()
    fl = ROOT / "install" / "fl_swarm_bringup" / "lib" / "fl_swarm_bringup" / "fl-swarm"
    runs = finished_runs([p for p in args.runs if p.exists()])
    result_name = time_limit_evaluation_json(args.steps)
    todo = [run for run in runs if not (run / result_name).is_file() and not args.report_only]
    print(f"{len(runs)} evaluated runs, {len(todo)} to evaluate at {args.steps} steps", flush=True)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    started = time.monotonic()
    running: dict[Path, subprocess.Popen[bytes]] = {}
    failed: list[Path] = []
    while todo or running:
        while todo and len(running) < args.jobs:
            run = todo.pop(0)
            log = open(run / f"evaluation-steps{args.steps}.log", "wb")  # noqa: SIM115
            argv = [str(fl), "evaluate", str(run), "--steps", str(args.steps)]
            running[run] = subprocess.Popen(argv, stdout=log, stderr=log, env=env)
        time.sleep(2)
        for run, process in list(running.items()):
            if process.poll() is not None:
                del running[run]
                if process.returncode != 0:
                    failed.append(run)
                verdict = "done" if process.returncode == 0 else f"FAILED ({process.returncode})"
                print(f"[{time.monotonic() - started:6.0f} s] {verdict} {label(run)}", flush=True)
    rows = []
    for run in runs:
        if not (run / result_name).is_file():
            continue
        own = json.loads((run / EVALUATION_JSON).read_text())
        long = json.loads((run / result_name).read_text())
        rows.append(
            {
                "run": label(run),
                "own_limit_steps": own.get("max_steps"),
                "own_limit": outcome_rates(own),
                "long_limit": outcome_rates(long),
            }
        )
    print(f"\n{'run':<72} {'train':>13} {'unseen':>13}   (own limit → {args.steps} steps)")
    for r in rows:
        cells = [
            f"{100 * r['own_limit'][lay]['success_rate']:4.0f}→"
            f"{100 * r['long_limit'][lay]['success_rate']:3.0f} %"
            for lay in LAYOUTS
        ]
        print(f"{r['run']:<72} {cells[0]:>13} {cells[1]:>13}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "time_limit.json").write_text(
        json.dumps(
            {
                "command": "python benchmarks/bench_time_limit.py " + " ".join(sys.argv[1:]),
                "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                "long_limit_steps": args.steps,
                "runs": rows,
            },
            indent=1,
        )
    )
    plot(rows, args.steps, RESULTS / "time_limit.png")
    print(f"results: {RESULTS / 'time_limit.json'}, {RESULTS / 'time_limit.png'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
