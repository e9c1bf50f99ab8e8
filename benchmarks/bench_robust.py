"""Issue 21's search for a recipe that learns on every seed: one change at a time on top of the
best recipe so far, chosen on ``validation`` episodes.

Every variant is ``fl-swarm train --in-process`` with the base (``--scale``: ``make_run``, the
packaged ``make_run.yaml`` at 50 × 250 with its fitted exploration, or ``120x250``, the paper's
defaults at 120 × 250 with the random-action decay fitted to that length), the ``improved``
recipe (``experiment/recipes.yaml``) and the variant's overrides, then ``fl-swarm evaluate RUN
--set validation`` (50 episodes per robot in the training rooms and the unseen arena, solo and
swarm) under the training episodes' 25 s limit and under the paper's 102 s (``--steps 1024``,
the limit issue 21's goal is stated at). Nothing here is a reported result: the chosen recipe is
reported once, on ``test``.

A variant may combine others with ``+`` (``curriculum+step_cost_0.02``: both changes). Runs go
``--jobs`` at a time with one torch thread each; a run whose evaluation files exist is kept (the
script resumes). Writes ``benchmarks/results/robust/ablation-<scale>.json`` (per run: overrides,
validation success / collision / timeout rates, the last 10 training episodes, training wall
time, the command) and ``ablation-<scale>.png``.

``--test`` is for the variant chosen on those files, once: it also evaluates its runs on the
``test`` episodes under both limits and writes them apart, to ``test-<scale>.json``, the only
file here that reports a result. A later choice (``RECIPE_OF``) joins the earlier ones there;
the file's ``chosen`` lists them in turn, the last one current.

    python benchmarks/bench_robust.py [--scale make_run] [--seeds 1] [--only NAME ...] [--jobs 2]
    python benchmarks/bench_robust.py --only CHOSEN --seeds 5 --test
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_ablation import training_tail

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_bringup.experiment import RECIPES
from fl_swarm_bringup.experiment.plan import fitted_random_action_decay
from fl_swarm_bringup.run_lock import run_holder
from fl_swarm_sim.layouts import load_layout

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "robust"
VALIDATION_JSON = "evaluation-validation.json"
PAPER_LIMIT_STEPS = 1024
VALIDATION_102S_JSON = f"evaluation-validation-steps{PAPER_LIMIT_STEPS}.json"
EVALUATIONS = {"validation": VALIDATION_JSON, "validation_102s": VALIDATION_102S_JSON}
"""Result key → the run's evaluation file (both on validation episodes)."""
TEST_EVALUATIONS = {
    "test": "evaluation.json",
    "test_102s": f"evaluation-steps{PAPER_LIMIT_STEPS}.json",
}
"""The same on the test episodes (``--test``)."""
ROOMS = "train_4x4"
LAYOUTS = (ROOMS, "eval_real_4x3-solo", "eval_real_4x3-swarm")


def scale_base(scale: str) -> tuple[list[str], list[str]]:
    """(``fl-swarm train`` arguments, overrides) of a scale's base run with the improved recipe."""
    improved = list(RECIPES["improved"].overrides)
    if scale == "make_run":
        config = ROOT / "fl_swarm_bringup" / "config" / "make_run.yaml"
        return ["--config", str(config)], improved
    length = ["training.episodes=120", "training.steps_per_episode=250"]
    decay = fitted_random_action_decay(apply_overrides(AgentConfig(), length))
    return [], [*length, *improved, f"exploration.random_action_decay={decay:.6f}"]


RECIPE_OF = {"step_cost_0.02": "improved_step_cost", "fl4sr_code_reward": "improved_fl4sr_reward"}
"""The variants this search chose, in turn, and the recipes they became."""


def chosen_variant() -> str:
    """The variant chosen last: its recipe is the current one."""
    return list(RECIPE_OF)[-1]


def recipe_change(recipe: str) -> tuple[str, ...]:
    """A chosen recipe's overrides beyond the improved recipe's: its variant's (one place)."""
    return tuple(o for o in RECIPES[recipe].overrides if o not in RECIPES["improved"].overrides)


VARIANTS: dict[str, tuple[str, ...]] = {
    "improved": (),
    "td3": ("ddpg.algorithm=td3",),
    "previous_action": ("observation.previous_action=true", "network.obs_dim=28"),
    "history_3": ("observation.history=3", "network.obs_dim=74"),
    "curriculum": ("training.curriculum=true",),
    "fl4sr_code_reward": recipe_change(RECIPE_OF["fl4sr_code_reward"]),
    "step_cost_0.02": recipe_change(RECIPE_OF["step_cost_0.02"]),
    "robots_8": ("training.num_robots=8",),
    # A detour round a wall gives up progress for ~10 s before it pays: at γ = 0.99 (a horizon
    # of ~10 s) the goal behind the wall is worth little more than standing still.
    "gamma_0.995": ("ddpg.gamma=0.995",),
    # The same steps in half as many episodes: 50 s to finish a detour in training, not 25 s.
    "episodes_500": ("training.episodes=60", "training.steps_per_episode=500"),
}
"""Variant name → overrides on top of the scale's base and the improved recipe."""


def variant_overrides(name: str) -> tuple[str, ...]:
    """A variant's overrides; ``a+b`` is both variants' changes."""
    return tuple(o for part in name.split("+") for o in VARIANTS[part])


def variant_name(text: str) -> str:
    unknown = [part for part in text.split("+") if part not in VARIANTS]
    if unknown:
        known = ", ".join(VARIANTS)
        raise argparse.ArgumentTypeError(f"unknown variant {', '.join(unknown)} (known: {known})")
    return text


def run_dir(runs: Path, name: str, seed: int) -> Path:
    return runs / f"{name}-s{seed}"


def commands(
    fl: str,
    runs: Path,
    scale: str,
    name: str,
    seed: int,
    *,
    strategy: str = "flddpg",
    folder: str | None = None,
) -> tuple[list[str], ...]:
    """Train the variant, then evaluate it on the validation (and test) episodes under 25 s and
    102 s: the training command, then one evaluation command per key of ``EVALUATIONS`` and
    ``TEST_EVALUATIONS``. ``strategy``: another of the paper's four (the ranking,
    ``bench_ranking.py``), in ``runs / folder``."""
    arguments, overrides = scale_base(scale)
    path = runs / folder if folder else run_dir(runs, name, seed)
    train = [fl, "train", "--in-process", *arguments]
    train += ["--strategy", strategy] if strategy != "flddpg" else []
    train += ["--seed", str(seed)]
    train += ["--runs-dir", str(runs), "--name", path.name]
    for override in (*overrides, *variant_overrides(name)):
        train += ["--set", override]
    limit = ["--steps", str(PAPER_LIMIT_STEPS)]
    validate = [fl, "evaluate", str(path), "--set", "validation"]
    test = [fl, "evaluate", str(path), "--set", "test"]
    return train, validate, [*validate, *limit], test, [*test, *limit]


def outcome_rates(path: Path) -> dict[str, dict[str, float]]:
    """Success / collision / timeout rate per layout and mode of an evaluation file."""
    layouts = json.loads(path.read_text())["layouts"]
    keys = ("success_rate", "collision_rate", "timeout_rate")
    rates: dict[str, dict[str, Any]] = {
        layout: {k: layouts[layout][k] for k in keys} for layout in LAYOUTS
    }
    # Robot i trains in room i % 4: its robots' success there is the room's (sparse, ...), each
    # robot on as many episodes.
    rooms = load_layout(ROOMS)
    by_room: dict[str, list[float]] = {}
    for robot, success in layouts[ROOMS]["per_robot_success"].items():
        by_room.setdefault(str(rooms.arena_of_robot(int(robot))), []).append(success)
    rates[ROOMS]["per_room_success"] = {
        room: float(np.mean(values)) for room, values in sorted(by_room.items())
    }
    paths = path.parent / f"eval_{ROOMS}{path.stem.removeprefix('evaluation')}_paths.csv"
    if paths.is_file():
        rates[ROOMS]["per_route_success"] = route_success(paths)
    return rates


def route_success(paths: Path) -> dict[str, dict[str, list[int]]]:
    """Per room with a wall inside: [goals, episodes] of the episodes whose straight line from
    start to goal crosses the wall (``across_wall``: a detour) and of the others (``clear``);
    ``failed_behind_wall``: [ended with the wall still between robot and goal, failed] of the
    detours that failed."""
    layout = load_layout(ROOMS)
    counts: dict[str, dict[str, list[int]]] = {}
    with paths.open() as f:
        for episode in csv.DictReader(f):
            room = layout.arena_of_robot(int(episode["robot_id"]))
            arena = layout.arenas[room]
            if not arena.inner_walls:
                continue
            start = (float(episode["start_x"]), float(episode["start_y"]))
            goal = (float(episode["goal_x"]), float(episode["goal_y"]))
            route = "across_wall" if arena.wall_between(start, goal) else "clear"
            empty = {"across_wall": [0, 0], "clear": [0, 0], "failed_behind_wall": [0, 0]}
            room_counts = counts.setdefault(str(room), empty)
            reached = episode["outcome"] == "goal"
            room_counts[route][0] += reached
            room_counts[route][1] += 1
            if route == "across_wall" and not reached:
                end = (float(episode["end_x"]), float(episode["end_y"]))
                room_counts["failed_behind_wall"][0] += arena.wall_between(end, goal)
                room_counts["failed_behind_wall"][1] += 1
    return counts


def result_of(
    runs: Path, scale: str, name: str, seed: int, *, test: bool = False
) -> dict[str, Any]:
    path = run_dir(runs, name, seed)
    train, *evaluations = commands("fl-swarm", runs.relative_to(ROOT), scale, name, seed)
    files = EVALUATIONS | TEST_EVALUATIONS if test else EVALUATIONS
    done = [
        (key, command)
        for (key, file), command in zip(files.items(), evaluations, strict=False)
        if (path / file).is_file()
    ]
    return {
        "variant": name,
        "seed": seed,
        "overrides": list(variant_overrides(name)),
        "command": " && ".join(shlex.join(c) for c in (train, *(c for _, c in done))),
        **{key: outcome_rates(path / files[key]) for key, _ in done},
        "protocol": json.loads((path / VALIDATION_JSON).read_text())["protocol"],
        **training_facts(path),
    }


TRAINING_FACTS = ("training", "training_wall_time_s", "steps_per_robot", "bytes_per_robot_max")
"""The keys :func:`training_facts` gives each result."""


def training_facts(path: Path) -> dict[str, Any]:
    """What a run's training was (``TRAINING_FACTS``): its last episodes, wall time, steps and
    bytes per robot."""
    summary = json.loads((path / "summary.json").read_text())
    return {
        "training": training_tail(path),
        "training_wall_time_s": summary.get("wall_time_s"),
        "steps_per_robot": steps_per_robot(path),
        "bytes_per_robot_max": max(summary.get("bytes_per_robot", {}).values(), default=0),
    }


def steps_per_robot(path: Path) -> float:
    """A run's environment steps per robot (its episode log): the step budget a yardstick gets."""
    with (path / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    return sum(int(row["steps"]) for row in rows) / len({row["robot_id"] for row in rows})


def evaluated(path: Path, files: dict[str, str]) -> bool:
    return all((path / file).is_file() for file in files.values())


def merged_results(out: Path, runs: Path, scale: str) -> list[dict[str, Any]]:
    """Every run's result: from its run folder when it is here, else as the results file already
    holds it (runs/ is scratch and may be gone; the file is the record)."""
    recorded = json.loads(out.read_text())["results"] if out.is_file() else []
    by_key = {(r["variant"], r["seed"]): r for r in recorded}  # with any notes added by hand
    for path in sorted(runs.glob(f"*-s*/{VALIDATION_JSON}")):
        name, _, seed = path.parent.name.rpartition("-s")
        if all(part in VARIANTS for part in name.split("+")) and seed.isdigit():
            by_key[(name, int(seed))] = result_of(runs, scale, name, int(seed))
    return sorted(by_key.values(), key=lambda r: (variant_order(r["variant"]), r["seed"]))


def variant_order(name: str) -> tuple[int, ...]:
    """Single changes in ``VARIANTS`` order, then combinations by their parts."""
    parts = name.split("+")
    return (len(parts), *(list(VARIANTS).index(part) for part in parts))


LIMITS = {"validation": "25 s (training's limit)", "validation_102s": "102 s (the goal's limit)"}


def plot(results: list[dict[str, Any]], out: Path, scale: str) -> None:
    """Validation success per run, layout and mode: one panel per time limit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(LIMITS), figsize=(13, 0.45 * len(results) + 1.8), sharey=True, squeeze=False
    )
    y = np.arange(len(results))
    for ax, (key, limit) in zip(axes[0], LIMITS.items(), strict=True):
        for offset, layout in zip((-0.27, 0.0, 0.27), LAYOUTS, strict=True):
            values = [100 * r[key][layout]["success_rate"] if key in r else 0 for r in results]
            ax.barh(y + offset, values, height=0.27, label=layout)
        for row, r in enumerate(results):
            if key not in r:
                ax.text(2, row, "not evaluated", va="center", fontsize=8, color="grey")
        ax.set_yticks(y, [f"{r['variant']} s{r['seed']}" for r in results])
        ax.set_xlim(0, 100)
        ax.axvline(90, color="grey", linestyle=":", label="issue 21's goal (90 %)")
        ax.set_xlabel(f"validation success [%], {limit}")
    axes[0][0].invert_yaxis()
    axes[0][-1].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"FLDDPG, improved recipe at {scale} scale: one change at a time (validation)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def print_table(results: list[dict[str, Any]]) -> None:
    print(
        f"\n{'variant':<24} {'limit':>6} {'rooms':>6} {'solo':>6} {'swarm':>6} {'coll.':>6}"
        f" {'timeout':>8}"
    )
    for r in results:
        for key, limit in (("validation", "25 s"), ("validation_102s", "102 s")):
            if key not in r:
                continue
            v, rooms = r[key], r[key]["train_4x4"]
            print(
                f"{r['variant'] + ' s' + str(r['seed']):<24} {limit:>6} "
                + " ".join(f"{100 * v[layout]['success_rate']:5.0f}%" for layout in LAYOUTS)
                + f" {100 * rooms['collision_rate']:5.0f}% {100 * rooms['timeout_rate']:7.0f}%"
            )


def run_queue(
    queue: list[tuple[Path, tuple[list[str], ...], dict[str, str]]], jobs: int
) -> list[str]:
    """Run each (run folder, its commands from :func:`commands`, the evaluation files they make)
    ``jobs`` at a time, one torch thread each, logging to ``<folder>.log`` beside it: training
    (resumed from its snapshot if one was started) unless it finished, then the evaluations whose
    files are missing. The folders that failed."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    running: dict[Path, subprocess.Popen[bytes]] = {}
    started, failed, queue = time.monotonic(), [], list(queue)
    while queue or running:
        while queue and len(running) < jobs:
            path, (train, *evaluations), files = queue.pop(0)
            steps = [
                evaluate
                for evaluate, file in zip(evaluations, files.values(), strict=False)
                if not (path / file).is_file()
            ]
            if not (path / "summary.json").is_file():  # else trained already: only evaluate
                steps.insert(
                    0, [*train, *(["--resume"] if (path / "config.yaml").is_file() else [])]
                )
            path.parent.mkdir(parents=True, exist_ok=True)
            log = open(path.parent / f"{path.name}.log", "ab")  # noqa: SIM115
            script = " && ".join(shlex.join(step) for step in steps)
            running[path] = subprocess.Popen(["sh", "-c", script], stdout=log, stderr=log, env=env)
            print(f"[{time.monotonic() - started:6.0f} s] started {path.name}", flush=True)
        time.sleep(5)
        for path, process in list(running.items()):
            if process.poll() is not None:
                del running[path]
                if process.returncode != 0:
                    failed.append(path.name)
                verdict = "done" if process.returncode == 0 else f"FAILED ({process.returncode})"
                print(f"[{time.monotonic() - started:6.0f} s] {verdict} {path.name}", flush=True)
    return failed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scale", choices=("make_run", "120x250"), default="make_run")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--only", nargs="+", type=variant_name, metavar="VARIANT[+VARIANT]")
    parser.add_argument("--test", action="store_true", help="also the test episodes (once)")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    if args.test and (not args.only or len(args.only) != 1):
        parser.error("--test reports the one chosen variant: name it with --only")
    runs = ROOT / "runs" / f"robust-{args.scale}"
    fl = str(ROOT / "install" / "fl_swarm_bringup" / "lib" / "fl_swarm_bringup" / "fl-swarm")
    names = args.only or list(VARIANTS)
    files = EVALUATIONS | TEST_EVALUATIONS if args.test else EVALUATIONS
    todo = [
        (name, seed)
        for seed in range(args.seeds)
        for name in names
        if not args.report_only and not evaluated(run_dir(runs, name, seed), files)
    ]
    for name, seed in list(todo):  # another invocation's run: training it twice would wreck it
        if (holder := run_holder(run_dir(runs, name, seed))) is not None:
            todo.remove((name, seed))
            print(f"left alone: {name}-s{seed}, being written by process {holder}", flush=True)
    failed = run_queue(
        [
            (run_dir(runs, name, seed), commands(fl, runs, args.scale, name, seed), files)
            for name, seed in todo
        ],
        args.jobs,
    )
    OUT.mkdir(parents=True, exist_ok=True)
    out = OUT / f"ablation-{args.scale}.json"
    results = merged_results(out, runs, args.scale)
    print_table(results)
    # A report made no run: its command is not one that made these results.
    invocation = (
        ""
        if args.report_only
        else shlex.join(["python", "benchmarks/bench_robust.py", *sys.argv[1:]])
    )
    write_results(out, args.scale, "validation", results, invocation)
    plot(results, OUT / f"ablation-{args.scale}.png", args.scale)
    print(f"results: {out}")
    if args.test:
        tested = [
            result_of(runs, args.scale, name, seed, test=True)
            for name in names
            for seed in range(args.seeds)
            if evaluated(run_dir(runs, name, seed), files)
        ]
        test_out = OUT / f"test-{args.scale}.json"
        recorded = json.loads(test_out.read_text()) if test_out.is_file() else {}
        by_key = {(r["variant"], r["seed"]): r for r in recorded.get("results", [])}
        by_key.update({(r["variant"], r["seed"]): r for r in tested})  # earlier choices kept
        chosen = [c for c in recorded.get("chosen", []) if c["variant"] != names[0]]
        chosen.append({"variant": names[0], "recipe": RECIPE_OF.get(names[0])})
        results = sorted(by_key.values(), key=lambda r: (variant_order(r["variant"]), r["seed"]))
        write_results(
            test_out, args.scale, "validation and test", results, invocation, chosen=chosen
        )
        print(f"test results: {test_out}")
    return 1 if failed else 0


def write_results(
    out: Path,
    scale: str,
    episode_sets: str,
    results: list[dict[str, Any]],
    invocation: str,
    **extra: Any,
) -> None:
    """The results file, with every invocation that made its runs (each run's own command is
    beside its result) and ``extra`` (the test file's ``chosen``: the variants chosen in turn,
    the last one current)."""
    previous = json.loads(out.read_text()).get("invocations", []) if out.is_file() else []
    out.write_text(
        json.dumps(
            {
                **extra,
                "invocations": [*previous, *([invocation] if invocation not in previous else [])]
                if invocation
                else previous,
                "base": dict(zip(("arguments", "overrides"), scale_base(scale), strict=True)),
                "episode_sets": episode_sets,
                "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                "results": results,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    raise SystemExit(main())
