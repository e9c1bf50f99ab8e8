"""Issue 21's fourth item: the paper's ranking of its four strategies, revisited with the recipe
chosen by ``bench_robust.py`` once learning itself is reliable.

IDDPG (independent), SNDDPG (one shared network), SEDDPG (one shared replay) and FLDDPG (soft
federated averaging) with the current chosen recipe (``bench_robust.chosen_variant``)
at ``make_run`` scale (4 robots, 50 episodes ≤ 250 steps), each evaluated on the ``test``
episodes under the paper's 102 s, the limit issue 21's goal is stated at. FLDDPG's seeds are
those already reported in ``robust/test-make_run.json`` (the same command; flddpg is the
default strategy), so they are read from there and not trained again; the other three are
trained here (``fl-swarm train --in-process --strategy S``), ``--jobs`` at a time, one torch
thread each; a run whose evaluation exists is kept (the script resumes).

Why ``make_run`` scale and not the paper's 120 × 1024: with this recipe (a gradient step every
control step) a 120 × 1024 run would take about an hour with two side by side, twelve of them
six hours on this machine. Nothing here chose anything: these are test figures.

Writes ``benchmarks/results/robust/ranking-make_run.json`` (per run: strategy, seed, test
success / collision / timeout rates per layout, the training tail, bytes sent per robot, wall
time, the command) and ``ranking-make_run.png``.

    python benchmarks/bench_ranking.py [--seeds 3] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np
from bench_robust import (
    LAYOUTS,
    OUT,
    RECIPE_OF,
    ROOT,
    TEST_EVALUATIONS,
    TRAINING_FACTS,
    chosen_variant,
    commands,
    outcome_rates,
    run_queue,
    training_facts,
    variant_overrides,
)

SCALE = "make_run"
STRATEGIES = ("iddpg", "snddpg", "seddpg", "flddpg")
TRAINED_HERE = STRATEGIES[:-1]
EVALUATION = "test_102s"
"""The one evaluation: test episodes, 102 s."""
FLDDPG_SOURCE = OUT / f"test-{SCALE}.json"
RESULTS_FILE = OUT / f"ranking-{SCALE}.json"


def run_commands(fl: str, runs: Path, strategy: str, seed: int) -> tuple[list[str], ...]:
    """Train ``strategy`` with the chosen recipe, then evaluate it on test at 102 s."""
    train, *evaluations = commands(
        fl, runs, SCALE, chosen_variant(), seed, strategy=strategy, folder=f"{strategy}-s{seed}"
    )
    *_, test_102s = evaluations  # commands() ends with the test episodes at 102 s
    return train, test_102s


def trained_result(runs: Path, strategy: str, seed: int) -> dict[str, Any]:
    path = runs / f"{strategy}-s{seed}"
    relative = runs.relative_to(ROOT)
    return {
        "strategy": strategy,
        "seed": seed,
        "command": " && ".join(
            shlex.join(c) for c in run_commands("fl-swarm", relative, strategy, seed)
        ),
        EVALUATION: outcome_rates(path / TEST_EVALUATIONS[EVALUATION]),
        **training_facts(path),
    }


def flddpg_results(seeds: int) -> list[dict[str, Any]]:
    """FLDDPG's seeds as the chosen recipe's test file reports them."""
    if not FLDDPG_SOURCE.is_file():
        raise SystemExit(
            f"{FLDDPG_SOURCE.relative_to(ROOT)} is missing: run bench_robust.py --test first"
        )
    recorded = [
        r
        for r in json.loads(FLDDPG_SOURCE.read_text())["results"]
        if r["variant"] == chosen_variant() and r["seed"] < seeds and EVALUATION in r
    ]
    if len(recorded) < seeds:
        raise SystemExit(f"{FLDDPG_SOURCE.name} holds {len(recorded)} of FLDDPG's {seeds} seeds")
    return [
        {
            "strategy": "flddpg",
            "seed": r["seed"],
            "command": r["command"],
            "source": str(FLDDPG_SOURCE.relative_to(ROOT)),
            EVALUATION: r[EVALUATION],
            **{key: r[key] for key in TRAINING_FACTS},
        }
        for r in sorted(recorded, key=lambda r: r["seed"])
    ]


def plot(results: list[dict[str, Any]], out: Path) -> None:
    """Test success per strategy and layout: each seed a dot, the mean a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.6))
    x = np.arange(len(STRATEGIES))
    names = ("rooms (training)", "unseen arena, solo", "unseen arena, swarm")
    for offset, layout, name in zip((-0.27, 0.0, 0.27), LAYOUTS, names, strict=True):
        per = [
            [100 * r[EVALUATION][layout]["success_rate"] for r in results if r["strategy"] == s]
            for s in STRATEGIES
        ]
        ax.bar(x + offset, [np.mean(v) if v else 0 for v in per], 0.27, label=name)
        for i, values in enumerate(per):
            ax.scatter([x[i] + offset] * len(values), values, s=12, color="black", zorder=3)
    ax.set_xticks(x, [s.upper() for s in STRATEGIES])
    ax.set_ylim(0, 100)
    ax.set_ylabel("test success at 102 s [%] (dots: seeds)")
    ax.axhline(90, color="grey", linestyle=":", label="issue 21's goal, rooms (90 %)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=4)
    ax.set_title(f"The paper's four strategies with the chosen recipe ({SCALE} scale, test)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def print_table(results: list[dict[str, Any]]) -> None:
    print(f"\n{'strategy':<8} {'seeds':>5} " + " ".join(f"{layout:>22}" for layout in LAYOUTS))
    for strategy in STRATEGIES:
        mine = [r for r in results if r["strategy"] == strategy]
        if not mine:
            continue
        cells = []
        for layout in LAYOUTS:
            values = [100 * r[EVALUATION][layout]["success_rate"] for r in mine]
            cells.append(f"{statistics.mean(values):5.0f}% (worst {min(values):3.0f}%)")
        print(f"{strategy:<8} {len(mine):>5} " + " ".join(f"{c:>22}" for c in cells))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    flddpg = flddpg_results(args.seeds)  # before hours of training: is the yardstick there?
    runs = ROOT / "runs" / f"ranking-{SCALE}"
    fl = str(ROOT / "install" / "fl_swarm_bringup" / "lib" / "fl_swarm_bringup" / "fl-swarm")
    files = {EVALUATION: TEST_EVALUATIONS[EVALUATION]}
    queue = [
        (runs / f"{strategy}-s{seed}", run_commands(fl, runs, strategy, seed), files)
        for seed in range(args.seeds)  # seeds outermost: a cut-short run leaves even seeds
        for strategy in TRAINED_HERE
        if not (runs / f"{strategy}-s{seed}" / files[EVALUATION]).is_file()
    ]
    failed = run_queue(queue, args.jobs)
    results = [
        trained_result(runs, strategy, seed)
        for strategy in TRAINED_HERE
        for seed in range(args.seeds)
        if (runs / f"{strategy}-s{seed}" / files[EVALUATION]).is_file()
    ] + flddpg
    print_table(results)
    previous = json.loads(RESULTS_FILE.read_text()) if RESULTS_FILE.is_file() else {}
    invocations = set(previous.get("invocations", []))
    if queue:  # an invocation that trained nothing made none of these results
        invocations.add(shlex.join(["python", "benchmarks/bench_ranking.py", *sys.argv[1:]]))
    RESULTS_FILE.write_text(
        json.dumps(
            {
                "invocations": sorted(invocations),
                "scale": SCALE,
                "variant": chosen_variant(),
                "recipe": RECIPE_OF[chosen_variant()],
                "overrides": list(variant_overrides(chosen_variant())),
                "episode_set": "test",
                "time_limit_steps": 1024,
                "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                "results": results,
            },
            indent=1,
        )
    )
    plot(results, RESULTS_FILE.with_suffix(".png"))
    print(f"results: {RESULTS_FILE}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
