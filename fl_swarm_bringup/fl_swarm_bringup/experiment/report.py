"""The experiment's report: each finished run's numbers, their mean ± std over seeds beside the
paper's (:mod:`fl_swarm_bringup.experiment.paper`), as ``results.md``, ``results.json`` and the
figures (:mod:`fl_swarm_bringup.experiment.figures`)."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.noise import exploration_after
from fl_swarm_bringup.compare import comparison_rows
from fl_swarm_bringup.evaluation import PROTOCOL, evaluation_entry
from fl_swarm_bringup.experiment.data import ExperimentError
from fl_swarm_bringup.experiment.figures import FIGURES, write_figures
from fl_swarm_bringup.experiment.paper import PAPER_RESULTS, PAPER_SEEDS, paper_value
from fl_swarm_bringup.experiment.plan import (
    CONFIGURATIONS,
    DONE,
    RECIPES,
    RUN_TIMING_JSON,
    ExperimentPlan,
    exploration_note,
    load_learning,
    run_state,
    runs_dir,
)
from fl_swarm_bringup.progress import clock
from fl_swarm_bringup.reports import (
    EVALUATION_JSON,
    SUMMARY_JSON,
    load_episodes,
    robot_dirs,
    time_limit_evaluation_json,
)
from fl_swarm_bringup.run_config import CONFIG_YAML
from fl_swarm_sim.layouts import UNSEEN_LAYOUT

PAPER_LIMIT_STEPS = AgentConfig().training.steps_per_episode
PAPER_LIMIT_JSON = time_limit_evaluation_json(PAPER_LIMIT_STEPS)
"""A shorter-episode run evaluated with the paper's time limit (``fl-swarm evaluate --steps``,
``benchmarks/bench_time_limit.py``); the report adds its success rates when it exists."""
RESULTS_MD = "results.md"
RESULTS_JSON = "results.json"

METRICS: tuple[tuple[str, str], ...] = (
    ("final_average_reward", "final average reward"),
    ("catastrophic_interference", "N_ci (catastrophic interference)"),
    ("failed_agents", "N_fa (failed agents)"),
    ("success_train", "success rate, training arenas"),
    ("success_unseen", f"success rate, unseen arena ({UNSEEN_LAYOUT}), one robot at a time"),
    ("success_unseen_swarm", f"success rate, unseen arena ({UNSEEN_LAYOUT}), all robots at once"),
    ("completion_train_s", "completion time, training arenas [s]"),
    ("completion_unseen_s", "completion time, unseen arena [s]"),
    (
        "success_train_paper_limit",
        f"success rate, training arenas, paper's {PAPER_LIMIT_STEPS} steps",
    ),
    (
        "success_unseen_paper_limit",
        f"success rate, unseen arena, paper's {PAPER_LIMIT_STEPS} steps",
    ),
    ("collision_train", "collisions, training arenas"),
    ("collision_unseen_swarm", "collisions, unseen arena, all robots at once"),
    ("stalled_train", "stalls (timeouts < 0.1 m from the start), training arenas"),
    ("training_goal_last", "training: goals in the last 10 % of episodes"),
    ("training_collision_last", "training: collisions in the last 10 % of episodes"),
    (
        "exploration_end",
        "training: exploration left at the end (random-action probability ε, or σ)",
    ),
    (
        "gradient_steps_per_network",
        "gradient steps per trained network (its transitions ÷ t_train)",
    ),
    ("megabytes_per_robot", "MB sent + received per robot"),
    ("training_wall_time_s", "training wall time [s]"),
    ("run_wall_time_s", "run wall time, training + evaluation [s]"),
)
PERCENT = {
    "success_train",
    "success_unseen",
    "success_unseen_swarm",
    "collision_train",
    "collision_unseen_swarm",
    "stalled_train",
    "training_goal_last",
    "training_collision_last",
    "exploration_end",
    "success_train_paper_limit",
    "success_unseen_paper_limit",
}

LOWER_IS_WORSE = {
    "success_train",
    "success_unseen",
    "success_unseen_swarm",
    "success_train_paper_limit",
    "success_unseen_paper_limit",
    "training_goal_last",
}
HIGHER_IS_WORSE = {"collision_train", "collision_unseen_swarm", "stalled_train"}


def run_metrics(run_dir: Path, robots: int) -> dict[str, Any]:
    """The report's numbers of one finished run (from summary.json and evaluation.json)."""
    (row,) = comparison_rows([run_dir])
    evaluation = json.loads((run_dir / EVALUATION_JSON).read_text())
    summary = json.loads((run_dir / SUMMARY_JSON).read_text())
    entries = {mode: evaluation_entry(evaluation, mode) for mode in ("rooms", "solo", "swarm")}
    rooms = entries["rooms"]
    if rooms is None:
        raise ExperimentError(f"{run_dir / EVALUATION_JSON} has no evaluation in the rooms")
    train, train_entry = rooms
    timing_path = run_dir / RUN_TIMING_JSON
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    paper_limit = paper_limit_evaluation(run_dir, evaluation)

    def of(mode: str, key: str) -> float:
        found = entries[mode]
        value = found[1].get(key) if found is not None else None
        return math.nan if value is None else float(value)

    return {
        "run": row["run"],
        "seed": row["seed"],
        "protocol": evaluation.get("protocol", 1),
        "episode_set": evaluation.get("episode_set", "seed + 10000"),
        "evaluation_episodes": {
            mode: found[1]["episodes"] for mode, found in entries.items() if found is not None
        },
        "final_average_reward": row["final_average_reward"],
        "catastrophic_interference": row["catastrophic_interference"],
        "failed_agents": row["failed_agents"],
        "success_train": of("rooms", "success_rate"),
        "success_unseen": of("solo", "success_rate"),
        "success_unseen_swarm": of("swarm", "success_rate"),
        "success_intervals": {
            metric: found[1]["success_interval_95"]
            for metric, found in (
                ("success_train", entries["rooms"]),
                ("success_unseen", entries["solo"]),
                ("success_unseen_swarm", entries["swarm"]),
            )
            if found is not None and "success_interval_95" in found[1]
        },
        "completion_train_s": of("rooms", "completion_time_s"),
        "completion_unseen_s": of("solo", "completion_time_s"),
        "collision_train": of("rooms", "collision_rate"),
        "collision_unseen_swarm": of("swarm", "collision_rate"),
        # Evaluations written before stalls were counted lack the rate.
        "stalled_train": of("rooms", "stalled_rate"),
        "training_goal_last": summary.get("training_success_rate_last", math.nan),
        "training_collision_last": summary.get("training_collision_rate_last", math.nan),
        "success_train_paper_limit": paper_limit.get("rooms", math.nan),
        "success_unseen_paper_limit": paper_limit.get("solo", math.nan),
        "exploration_end": exploration_end(run_dir),
        "gradient_steps_per_network": gradient_steps_per_network(run_dir, summary["strategy"]),
        "megabytes_per_robot": row["bytes_total"] / robots / 1e6,
        "training_wall_time_s": row["wall_time_s"],
        "run_wall_time_s": timing.get("wall_time_s", math.nan),
        "training_layout": train_entry.get("layout", train),
    }


def gradient_steps_per_network(run_dir: Path, strategy: str) -> float:
    """How many gradient steps each trained network took, from the run's transitions and its
    t_train: SNDDPG's one server network learns from every robot's transitions, every other
    strategy's network from its own robot's (the warm-up before ``learning_starts`` is ignored).
    An SNDDPG robot whose budget runs out trains its own copy from then on; those steps are not
    counted, so the figure holds for SNDDPG runs that stayed within their budget."""
    ddpg = load_learning(run_dir / CONFIG_YAML).ddpg
    transitions = sum(record.steps for record in load_episodes(run_dir))
    networks = 1 if strategy == "snddpg" else len(robot_dirs(run_dir))
    return transitions / max(networks, 1) / ddpg.train_every * ddpg.gradient_steps


def exploration_end(run_dir: Path) -> float:
    """Mean over robots of the exploration each robot was left with after its last episode
    (every strategy explores per robot, over that robot's own transitions)."""
    exploration = load_learning(run_dir / CONFIG_YAML).exploration
    steps: dict[int, int] = {}
    for record in load_episodes(run_dir):
        steps[record.robot_id] = steps.get(record.robot_id, 0) + record.steps
    if not steps:
        return math.nan
    return float(np.mean([exploration_after(exploration, n) for n in steps.values()]))


def paper_limit_evaluation(run_dir: Path, evaluation: Mapping[str, Any]) -> dict[str, float]:
    """Success rate per mode (``rooms``, ``solo``, ``swarm``) under the paper's time limit: the
    run's own evaluation if it had that limit, else its ``evaluation-steps1024.json``, else
    nothing."""
    if evaluation.get("max_steps") == PAPER_LIMIT_STEPS:
        source: Mapping[str, Any] = evaluation
    elif (run_dir / PAPER_LIMIT_JSON).is_file():
        source = json.loads((run_dir / PAPER_LIMIT_JSON).read_text())
    else:
        return {}
    rates = {}
    for mode in ("rooms", "solo", "swarm"):
        found = evaluation_entry(source, mode)  # type: ignore[arg-type]
        if found is not None:
            rates[mode] = float(found[1]["success_rate"])
    return rates


def mean_std(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean and sample standard deviation over the finite values (NaN std for one value)."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not finite:
        return math.nan, math.nan, 0
    std = float(np.std(finite, ddof=1)) if len(finite) > 1 else math.nan
    return float(np.mean(finite)), std, len(finite)


def seed_stats(key: str, values: Sequence[float]) -> dict[str, float]:
    """Across seeds: mean, sample std, n, median and the worst seed's value (the lowest success,
    the highest collision or stall rate; NaN where worse has no direction)."""
    mean, std, n = mean_std(values)
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    median = float(np.median(finite)) if finite else math.nan
    worst = math.nan
    if finite and key in LOWER_IS_WORSE:
        worst = min(finite)
    elif finite and key in HIGHER_IS_WORSE:
        worst = max(finite)
    return {"mean": mean, "std": std, "n": n, "median": median, "worst": worst}


def collect_results(plan: ExperimentPlan, out: Path) -> dict[str, Any]:
    """Per configuration: every finished run's metrics and their mean ± std over seeds."""
    results: dict[str, Any] = {"plan": plan.to_dict(), "configurations": {}, "missing": []}
    for configuration in CONFIGURATIONS:
        mine = [r for r in plan.runs if r.configuration == configuration.key]
        if not mine:
            continue
        finished = []
        for run in mine:
            run_dir = runs_dir(out) / run.name
            if run_state(run_dir) == DONE:
                finished.append(run_metrics(run_dir, plan.robots))
            else:
                results["missing"].append(run.name)
        stats = {key: seed_stats(key, [r[key] for r in finished]) for key, _ in METRICS}
        paper = PAPER_RESULTS.get(configuration.key)
        results["configurations"][configuration.key] = {
            "label": configuration.label,
            "strategy": configuration.strategy,
            "tau": configuration.tau,
            "runs": finished,
            "stats": stats,
            "paper": dataclasses.asdict(paper) if paper else None,
        }
    return results


def _number(key: str, value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    if key in PERCENT:
        return f"{100 * value:.0f} %"
    if key.endswith("wall_time_s"):
        return f"{value:.1f} s" if value < 60 else clock(value)
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def _mean_std_text(key: str, stat: Mapping[str, Any]) -> str:
    if not stat["n"]:
        return "–"
    text = _number(key, stat["mean"])
    if stat["n"] > 1:
        std = stat["std"]
        text += f" ± {_number(key, std) if key not in PERCENT else f'{100 * std:.0f}'}"
    return text


def _seed_cell(key: str, run: Mapping[str, Any]) -> str:
    """One seed's value; a success rate with its 95 % Wilson interval."""
    text = _number(key, run[key])
    interval = run.get("success_intervals", {}).get(key)
    if interval and all(v is not None for v in interval):
        text += f" ({100 * interval[0]:.0f}–{100 * interval[1]:.0f})"
    return text


def evaluation_text(results: Mapping[str, Any]) -> str:
    """What the runs were evaluated on, from their evaluations (old-protocol runs say so)."""
    runs = [run for c in results["configurations"].values() for run in c["runs"]]
    old = sorted(r["run"] for r in runs if r.get("protocol", 1) < PROTOCOL)
    episodes = results["plan"]["evaluation_episodes"]
    text = (
        f"{episodes} held-out `test` episodes per robot (protocol {PROTOCOL}, "
        "fl_swarm_bringup.evaluation): in the training rooms, and in the unseen "
        f"`{UNSEEN_LAYOUT}` arena one robot at a time (`solo`, each robot its own episodes) and "
        "all robots at once (`swarm`, robot–robot contacts are collisions)."
    )
    if old:
        text += (
            f" **Old protocol** (episodes at the training seed + 10 000, the unseen arena only "
            f"one robot at a time, the same episodes for every robot): {', '.join(old)}."
        )
    return text


def compute_total_text(results: Mapping[str, Any]) -> str:
    """The compute the finished runs took, summed over runs (runs in parallel overlap, so this
    is core-time, not the wall time the folder took to fill)."""
    runs = [run for c in results["configurations"].values() for run in c["runs"]]
    training = math.fsum(r["training_wall_time_s"] for r in runs)
    timed = [r["run_wall_time_s"] for r in runs if math.isfinite(r["run_wall_time_s"])]
    with_evaluation = f"{clock(math.fsum(timed))} with evaluation"
    if len(timed) < len(runs):  # runs from before run timing was kept
        with_evaluation += f" over the {len(timed)} run{'s' * (len(timed) != 1)} that timed it"
    return (
        f"Time summed over the {len(runs)} finished runs: {clock(training)} of training, "
        f"{with_evaluation} (runs in parallel overlap in wall time)."
    )


def results_markdown(results: Mapping[str, Any], *, commands: Sequence[str] = ()) -> str:
    """``results.md``: the scale (prominently when it is not the paper's), an overview table,
    a table per configuration with its seeds beside the paper's numbers, and the figures."""
    plan = results["plan"]
    is_paper = ExperimentPlan(**{**plan, "runs": ()}).is_paper_scale
    scale_text = ExperimentPlan(**{**plan, "runs": ()}).describe()
    lines = ["# The paper's experiment: IDDPG, SNDDPG, SEDDPG, FLDDPG (soft and hard)", ""]
    if is_paper:
        lines += [f"Scale: **the paper's** — {scale_text}.", ""]
    else:
        default = AgentConfig().training
        lines += [
            f"> **Not the paper's scale.** This run: {scale_text}. The paper: "
            f"{default.num_robots} robots × {default.episodes} episodes ≤ "
            f"{default.steps_per_episode} steps, {PAPER_SEEDS} seeds. Compare trends, not "
            "numbers.",
            "",
        ]
    done = sum(len(c["runs"]) for c in results["configurations"].values())
    lines.append(f"Runs finished: {done} of {done + len(results['missing'])}.")
    if done:
        lines.append(compute_total_text(results))
    if results["missing"]:
        lines.append(f"Not finished (not in any number below): {', '.join(results['missing'])}.")
    recipe = plan.get("recipe", "paper")
    if recipe != "paper":
        lines += [
            "",
            f"Recipe: **{recipe}** — the paper's method with "
            + ", ".join(f"`{o}`" for o in (RECIPES[recipe].overrides if recipe in RECIPES else ()))
            + ' (why, with ablations: docs/experiments.md, "Beyond the paper").',
        ]
    note = exploration_note(ExperimentPlan(**{**plan, "runs": ()}))
    if note:
        lines += ["", f"> **Warning:** {note}"]
    if len(commands) == 1:
        lines += ["", f"Command: `{commands[0]}`"]
    elif commands:
        lines += ["", "Commands, in the order they ran:", ""]
        lines += [f"- `{command}`" for command in commands]
    lines += [
        "",
        f"Evaluation: {evaluation_text(results)} "
        "Mean ± sample std over seeds, the median and the worst seed; each seed's success "
        "with its 95 % Wilson interval; "
        "completion time over the seeds with at least one success. Paper: its text's numbers "
        "(success in the simulated training arenas; completion time only where the text gives "
        "it; FLDDPG's ≈ 60 % of SEDDPG's 30.53 s); – where it gives none.",
        "",
        "## Overview",
        "",
    ]
    overview: tuple[tuple[str, str], ...] = (
        ("final_average_reward", "final avg reward"),
        ("catastrophic_interference", "N_ci"),
        ("failed_agents", "N_fa"),
        ("success_train", "success (train)"),
        ("success_unseen", "success (unseen, solo)"),
        ("success_unseen_swarm", "success (unseen, swarm)"),
        ("completion_train_s", "t_comp train [s]"),
        ("completion_unseen_s", "t_comp unseen [s]"),
        ("success_train_paper_limit", f"success (train, {PAPER_LIMIT_STEPS} steps)"),
        ("success_unseen_paper_limit", f"success (unseen, {PAPER_LIMIT_STEPS} steps)"),
        ("megabytes_per_robot", "MB / robot"),
        ("training_wall_time_s", "training time"),
    )
    overview = tuple(  # the paper-limit columns only for shorter episodes, evaluated so
        (key, header)
        for key, header in overview
        if not key.endswith("_paper_limit")
        or (
            plan["steps"] < PAPER_LIMIT_STEPS
            and any(c["stats"][key]["n"] for c in results["configurations"].values())
        )
    )
    lines.append("| configuration | seeds | " + " | ".join(h for _, h in overview) + " |")
    lines.append("|---|---|" + "---|" * len(overview))
    for configuration in results["configurations"].values():
        cells = []
        for key, _ in overview:
            cell = _mean_std_text(key, configuration["stats"][key])
            paper = paper_value(key, configuration)
            if paper is not None:
                cell += f" (paper {_number(key, paper)})"
            cells.append(cell)
        lines.append(
            f"| {configuration['label']} | {len(configuration['runs'])} | "
            + " | ".join(cells)
            + " |"
        )
    for configuration in results["configurations"].values():
        runs = configuration["runs"]
        lines += ["", f"## {configuration['label']}", ""]
        if not runs:
            lines.append("No finished run.")
            continue
        seeds = [f"seed {r['seed']}" for r in runs]
        lines.append(
            "| metric | ours (mean ± std) | median | worst seed | "
            + " | ".join(seeds)
            + " | paper |"
        )
        lines.append("|---|---|---|---|" + "---|" * len(seeds) + "---|")
        for key, label in METRICS:
            if key.endswith("_paper_limit") and plan["steps"] >= PAPER_LIMIT_STEPS:
                continue  # the evaluation above already had the paper's limit
            stat = configuration["stats"][key]
            lines.append(
                f"| {label} | {_mean_std_text(key, stat)} | {_number(key, stat.get('median'))} | "
                f"{_number(key, stat.get('worst'))} | "
                + " | ".join(_seed_cell(key, r) for r in runs)
                + f" | {_number(key, paper_value(key, configuration))} |"
            )
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({path})" for name, path in FIGURES.items()]
    return "\n".join(lines) + "\n"


def write_results(
    plan: ExperimentPlan, out: Path, *, commands: Sequence[str] = ()
) -> dict[str, Any]:
    """Write ``results.md``, ``results.json`` and the figures from the finished runs."""
    results = collect_results(plan, out)
    if not any(c["runs"] for c in results["configurations"].values()):
        raise ExperimentError(f"no finished run in {runs_dir(out)} to report on")
    write_figures(plan, out, results)
    results["figures"] = dict(FIGURES)
    (out / RESULTS_JSON).write_text(
        json.dumps(_nan_to_null(results), indent=2, default=_plain, allow_nan=False)
    )
    (out / RESULTS_MD).write_text(results_markdown(results, commands=commands))
    return results


def _nan_to_null(value: Any) -> Any:
    """Strict JSON: a NaN (no success, one seed's std) becomes null."""
    if isinstance(value, dict):
        return {key: _nan_to_null(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_nan_to_null(item) for item in value]
    if isinstance(value, float | np.floating) and not math.isfinite(value):
        return None
    return value


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
