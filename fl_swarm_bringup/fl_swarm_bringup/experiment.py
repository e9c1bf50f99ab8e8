"""``fl-swarm experiment paper``: the paper's experiment as a plan, a resumable runner, a report.

The paper (Section IV) trains IDDPG, SNDDPG, SEDDPG and FLDDPG, each with three random seeds,
4 robots × 120 episodes ≤ 1024 steps under the 132 MB communication budget, then evaluates every
robot's final policy 20 times; a design experiment compares FLDDPG's hard (τ = 0) and soft
(τ = 0.5) weight update. :func:`plan_experiment` lays that out as a list of runs (five
configurations × seeds) at a :data:`SCALES` preset, optionally shortened with ``episodes`` /
``steps``. :func:`run_experiment` runs them as ``fl-swarm train ... --evaluate 20`` subprocesses,
``jobs`` at a time, one torch thread each, and skips the runs already finished, so a stopped
experiment continues where it was: a run with ``summary.json`` and ``evaluation.json`` is done,
one with only the summary is evaluated again, a half-finished run goes on with ``fl-swarm train
--resume`` (in-process: from its latest snapshot, :mod:`fl_swarm_bringup.snapshot`; graph: from its
nodes' checkpoints), and one with nothing to resume from is set aside and trained again.
:func:`write_results` turns the finished runs into ``results.md``, ``results.json`` and
figures, beside :data:`PAPER_RESULTS`.

Layout of the results folder (``--out``)::

    plan.json                 the scale and the runs (a rerun must plan the same scale)
    command.txt               every command that ran runs, one per line, oldest first
    runs/<name>/              one ordinary run directory per run (summary.json, evaluation.json)
    logs/<name>.log           the run's fl-swarm output
    results.md, results.json  the report
    *.png                     reward curves, N_ci / N_fa, success rate and completion time
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import yaml

from fl_swarm_agent.config import AgentConfig, ConfigError, FederatedConfig, apply_overrides
from fl_swarm_agent.config import from_dict as config_from_dict
from fl_swarm_agent.noise import decay_reaching, exploration_after
from fl_swarm_bringup.compare import comparison_rows
from fl_swarm_bringup.plots import (
    BarSeries,
    average_over_agents,
    outcome_shares,
    plot_bar_panels,
    plot_outcome_panels,
    plot_reward_bands,
    rewards_by_robot,
)
from fl_swarm_bringup.reports import (
    EVALUATION_JSON,
    SUMMARY_JSON,
    episodes_done,
    load_episodes,
    robot_dirs,
    time_limit_evaluation_json,
)
from fl_swarm_bringup.run_config import CONFIG_YAML
from fl_swarm_bringup.run_lock import run_holder
from fl_swarm_sim.layouts import UNSEEN_LAYOUT

PAPER_LIMIT_STEPS = AgentConfig().training.steps_per_episode
PAPER_LIMIT_JSON = time_limit_evaluation_json(PAPER_LIMIT_STEPS)
"""A shorter-episode run evaluated with the paper's time limit (``fl-swarm evaluate --steps``,
``benchmarks/bench_time_limit.py``); the report adds its success rates when it exists."""
PLAN_JSON = "plan.json"
RESULTS_MD = "results.md"
RESULTS_JSON = "results.json"
RUN_TIMING_JSON = "experiment_run.json"
COMMAND_TXT = "command.txt"
DEFAULT_OUT = Path("runs/experiment-paper")
FIGURES = {
    "reward_curves": "reward_curves.png",
    "hard_vs_soft": "hard_vs_soft.png",
    "interference_failed": "interference_failed.png",
    "success_completion": "success_completion.png",
    "training_outcomes": "training_outcomes.png",
}


class ExperimentError(RuntimeError):
    """The experiment cannot be planned, run or reported; the message says why."""


# ------------------------------------------------------------------------------ the paper
@dataclasses.dataclass(frozen=True)
class PaperNumbers:
    """What the paper's text reports for one strategy (None: only in a figure, or not at all)."""

    success_rate: float | None
    catastrophic_interference: float | None
    failed_agents: float | None
    completion_time_s: float | None


PAPER_RESULTS: dict[str, PaperNumbers] = {
    # Section V-B (N_ci, N_fa over three seeds) and V-C (success rate in the simulated training
    # arenas, 20 runs × 4 agents). Completion time: the text gives SEDDPG's 30.53 s (second
    # shortest) and FLDDPG's as "approximately 60 %" of it; the others are only in a figure.
    "iddpg": PaperNumbers(0.11, 0.33, 1.2, None),
    "seddpg": PaperNumbers(0.05, 2.0, 2.0, 30.53),
    "snddpg": PaperNumbers(0.10, 5.33, 0.0, None),
    "flddpg": PaperNumbers(0.26, 0.33, 0.0, 0.6 * 30.53),
}
"""The paper's numbers, the one place they are written down."""

PAPER_SEEDS = 3
EVALUATION_EPISODES = 20
"""Evaluation episodes per robot and layout (the paper: 20 runs of each of the four models)."""


# ------------------------------------------------------------------------------ the plan
@dataclasses.dataclass(frozen=True)
class Configuration:
    """One line of the paper's comparison: a strategy, and τ for FLDDPG."""

    key: str
    label: str
    strategy: str
    tau: float | None = None


_SOFT_TAU = FederatedConfig().soft_update_tau
CONFIGURATIONS: tuple[Configuration, ...] = (
    Configuration("iddpg", "IDDPG", "iddpg"),
    Configuration("snddpg", "SNDDPG", "snddpg"),
    Configuration("seddpg", "SEDDPG", "seddpg"),
    Configuration("flddpg", f"FLDDPG (soft, τ = {_SOFT_TAU:g})", "flddpg", _SOFT_TAU),
    Configuration("flddpg_hard", "FLDDPG (hard, τ = 0)", "flddpg", 0.0),
)
STRATEGY_KEYS = ("iddpg", "snddpg", "seddpg", "flddpg")
"""The four strategies of the main comparison (the hard update is the design experiment)."""


@dataclasses.dataclass(frozen=True)
class Scale:
    """How long each run is: a packaged config file (or the defaults) plus overrides."""

    name: str
    description: str
    config_file: str | None = None
    overrides: tuple[str, ...] = ()
    evaluation_episodes: int = EVALUATION_EPISODES


SMOKE_OVERRIDES = (
    "training.num_robots=2",
    "training.episodes=2",
    "training.steps_per_episode=20",
    "network.hidden_sizes=[32,32]",
    "ddpg.batch_size=16",
    "ddpg.learning_starts=16",
    "federated.sync_period=1",
)
SCALES: dict[str, Scale] = {
    "paper": Scale("paper", "the paper's: the learning tree's defaults"),
    "make_run": Scale(
        "make_run", "`make run`'s 15-minute profile (make_run.yaml)", config_file="make_run.yaml"
    ),
    "smoke": Scale(
        "smoke",
        "a seconds-long check: tiny networks",
        overrides=SMOKE_OVERRIDES,
        evaluation_episodes=1,
    ),
}


_IMPROVED = ("reward.approach_scale=0.1", "ddpg.train_every=1", "ddpg.batch_size=64")
RECIPES: dict[str, tuple[str, ...]] = {
    "paper": (),
    # r_a x 0.1: with γ = 0.99 the paper's r_a (-1..-2 per step near anything) makes living on
    # near an obstacle worth as little as a collision (-100); a gradient step every control step
    # on 64 samples (64 samples per step; the paper's 512 every 5 steps is 102) instead of one
    # every 5 steps: 5x the updates, the first thing 50 short episodes lack.
    "improved": _IMPROVED,
    # and v >= 0.05 m/s: with v free to reach 0, robots started near a wall learn to stand
    # there for the whole episode (measured as stalls); a robot that must creep turns away.
    # Not a cure: 1 of 3 seeds learned to creep at the floor instead (README, "Beyond the paper").
    "improved_v_floor": (*_IMPROVED, "network.action_low=[0.05,-1.5707963267948966]"),
}
"""Learning recipes on top of a scale: ``paper`` is the paper's method as it stands; the others
are overrides whose effect is measured by ablation (README, "Beyond the paper")."""


@dataclasses.dataclass(frozen=True)
class PlannedRun:
    """One training run of the experiment and its evaluation."""

    name: str
    configuration: str
    strategy: str
    seed: int
    tau: float | None


@dataclasses.dataclass(frozen=True)
class ExperimentPlan:
    """Every run of the experiment at one scale; ``robots``/``episodes``/``steps`` resolved."""

    scale: str
    config_file: str | None
    overrides: tuple[str, ...]
    robots: int
    episodes: int
    steps: int
    seeds: int
    evaluation_episodes: int
    runs: tuple[PlannedRun, ...]
    recipe: str = "paper"

    @property
    def is_paper_scale(self) -> bool:
        """The paper's run lengths and seeds (a recipe changes the method, not the scale)."""
        default = AgentConfig().training
        recipe = RECIPES.get(self.recipe, ())
        return (self.robots, self.episodes, self.steps, self.seeds) == (
            default.num_robots,
            default.episodes,
            default.steps_per_episode,
            PAPER_SEEDS,
        ) and all(o.startswith(_LENGTH_KEYS) or o in recipe for o in self.overrides)

    def describe(self) -> str:
        return (
            f"{self.robots} robots × {self.episodes} episodes ≤ {self.steps} steps, "
            f"{self.seeds} seed{'s' if self.seeds != 1 else ''} (the {self.scale} preset, "
            f"{self.recipe} recipe"
            + (f", overrides {', '.join(self.overrides)}" if self.overrides else "")
            + ")"
        )

    def scale_dict(self) -> dict[str, Any]:
        """What must match for finished runs to be reused: everything but the list of runs."""
        data = dataclasses.asdict(self)
        del data["runs"], data["seeds"]
        data["overrides"] = list(self.overrides)
        return data

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.scale_dict(),
            "seeds": self.seeds,
            "runs": [dataclasses.asdict(r) for r in self.runs],
        }


_LENGTH_KEYS = ("training.episodes=", "training.steps_per_episode=")


def run_name(configuration: Configuration, seed: int) -> str:
    return f"{configuration.key.replace('_', '-')}-s{seed}"


def plan_experiment(
    scale: str = "paper",
    *,
    seeds: int = PAPER_SEEDS,
    episodes: int | None = None,
    steps: int | None = None,
    only: Iterable[str] | None = None,
    config_dir: Path | None = None,
    recipe: str = "paper",
    extra_overrides: Sequence[str] = (),
    fit_exploration: bool = False,
) -> ExperimentPlan:
    """The paper's experiment at ``scale``: every configuration × ``seeds`` seeds.

    ``episodes`` / ``steps`` shorten (or lengthen) every run; ``only`` keeps the named
    configurations (keys of :data:`CONFIGURATIONS`). ``config_dir`` holds the scale's config
    file (default: the installed ``share/fl_swarm_bringup/config``). ``recipe`` (a key of
    :data:`RECIPES`) and then ``extra_overrides`` (``--set``) change every run's learning.
    ``fit_exploration`` then sets the random-action decay that ends at the paper's ε after
    ``episodes × steps`` steps (:func:`fitted_random_action_decay`).
    """
    if scale not in SCALES:
        raise ExperimentError(f"unknown scale {scale!r}; choose one of {sorted(SCALES)}")
    if recipe not in RECIPES:
        raise ExperimentError(f"unknown recipe {recipe!r}; choose one of {sorted(RECIPES)}")
    if seeds < 1:
        raise ExperimentError(f"--seeds must be >= 1, got {seeds}")
    preset = SCALES[scale]
    overrides = [*preset.overrides, *RECIPES[recipe], *extra_overrides]
    for key, value in (("training.episodes", episodes), ("training.steps_per_episode", steps)):
        if value is not None:
            if value < 1:
                raise ExperimentError(f"{key} must be >= 1, got {value}")
            overrides.append(f"{key}={value}")
    config_file = None
    if preset.config_file is not None:
        config_file = str((config_dir or packaged_config_dir()) / preset.config_file)
    learning = planned_learning(config_file, overrides)
    if fit_exploration:
        if learning.exploration.kind != "random_action":
            raise ExperimentError(
                "--fit-exploration fits the random-action schedule; these runs explore with "
                f"{learning.exploration.kind!r}"
            )
        decay = fitted_random_action_decay(learning)
        overrides.append(f"exploration.random_action_decay={decay:.6f}")
        learning = planned_learning(config_file, overrides)
    keys = list(only) if only else [c.key for c in CONFIGURATIONS]
    unknown = sorted(set(keys) - {c.key for c in CONFIGURATIONS})
    if unknown:
        raise ExperimentError(
            f"unknown configuration(s) {unknown}; choose from {[c.key for c in CONFIGURATIONS]}"
        )
    runs = tuple(
        PlannedRun(run_name(c, seed), c.key, c.strategy, seed, c.tau)
        for c in CONFIGURATIONS
        if c.key in keys
        for seed in range(seeds)
    )
    return ExperimentPlan(
        scale=scale,
        config_file=config_file,
        overrides=tuple(overrides),
        robots=learning.training.num_robots,
        episodes=learning.training.episodes,
        steps=learning.training.steps_per_episode,
        seeds=seeds,
        evaluation_episodes=preset.evaluation_episodes,
        runs=runs,
        recipe=recipe,
    )


def planned_learning(config_file: str | None, overrides: Sequence[str]) -> AgentConfig:
    """The learning configuration every run of a plan trains with."""
    learning = AgentConfig() if config_file is None else _load_learning(Path(config_file))
    try:
        return apply_overrides(learning, overrides)
    except ConfigError as error:
        raise ExperimentError(str(error)) from error


def _papers_exploration_end() -> tuple[float, int]:
    """ε at the end of the paper's runs and their length in steps (2 % after 122,880)."""
    paper = AgentConfig()
    steps = paper.training.episodes * paper.training.steps_per_episode
    return exploration_after(paper.exploration, steps), steps


def fitted_random_action_decay(learning: AgentConfig) -> float:
    """The random-action decay that takes ε from its start to the paper's end value in this
    configuration's longest run (every episode to its step limit)."""
    paper_end, _ = _papers_exploration_end()
    steps = learning.training.episodes * learning.training.steps_per_episode
    return decay_reaching(learning.exploration.random_action_start, paper_end, steps)


def exploration_note(plan: ExperimentPlan) -> str | None:
    """A warning when the runs are too short for their random-action schedule, else None.

    The paper's ε (0.9, × 0.99997 per step) is made for 120 × 1024 steps, where it ends at 2 %.
    ``--steps 250`` keeps the schedule, so every robot still acts at random ≥ 37 % of the time in
    its last episodes; the note says so and gives the decay that ends at the paper's level.
    """
    if plan.config_file is not None and not Path(plan.config_file).is_file():
        return None  # a report rendered away from the machine that ran it
    learning = planned_learning(plan.config_file, plan.overrides)
    if learning.exploration.kind != "random_action":
        return None
    paper_end, paper_steps = _papers_exploration_end()
    most_steps = plan.episodes * plan.steps
    least_end = exploration_after(learning.exploration, most_steps)
    if least_end <= 2 * paper_end:
        return None
    decay = fitted_random_action_decay(learning)
    return (
        f"runs this short explore to the end: after at most {plan.episodes} × {plan.steps} = "
        f"{most_steps:,} steps a robot still takes a random action {100 * least_end:.0f} % of "
        "the time or more "
        f"(random_action_decay {learning.exploration.random_action_decay}; the paper's schedule "
        f"ends at {100 * paper_end:.0f} % after {paper_steps:,} steps). "
        f"`--fit-exploration` (`--set exploration.random_action_decay={decay:.6f}`) ends "
        "at the paper's level."
    )


def packaged_config_dir() -> Path:
    """``share/fl_swarm_bringup/config`` of the installed package (where ``make_run.yaml`` lies)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory("fl_swarm_bringup")) / "config"
    except (PackageNotFoundError, OSError) as error:
        raise ExperimentError(
            "fl_swarm_bringup is not in the ament index: run `make build` and "
            "`source install/setup.bash`"
        ) from error


def _load_learning(path: Path) -> AgentConfig:
    data = yaml.safe_load(path.read_text()) or {}
    data.pop("sim", None)
    try:
        return config_from_dict(data)
    except ConfigError as error:
        raise ExperimentError(f"{path}: {error}") from error


def train_argv(
    plan: ExperimentPlan,
    run: PlannedRun,
    runs_dir: Path,
    *,
    graph: bool,
    resume: bool = False,
    snapshot_every_s: float | None = None,
) -> list[str]:
    """``fl-swarm`` arguments that train ``run`` into ``runs_dir/<name>`` and evaluate it;
    ``resume``: go on from where it stopped (``fl-swarm train --resume``)."""
    argv = ["train"]
    if plan.config_file is not None:
        argv += ["--config", plan.config_file]
    argv += ["--strategy", run.strategy, "--seed", str(run.seed)]
    argv += ["--robots", str(plan.robots), "--episodes", str(plan.episodes)]
    argv += ["--steps", str(plan.steps)]
    if run.tau is not None:
        argv += ["--tau", f"{run.tau:g}"]
    argv += [item for override in plan.overrides for item in ("--set", override)]
    argv += ["--runs-dir", str(runs_dir), "--name", run.name]
    argv += ["--evaluate", str(plan.evaluation_episodes)]
    if not graph:
        argv.append("--in-process")
        if snapshot_every_s is not None:
            argv += ["--snapshot-every", f"{snapshot_every_s:g}"]
    if resume:
        argv.append("--resume")
    return argv


def evaluate_argv(plan: ExperimentPlan, run_dir: Path) -> list[str]:
    return ["evaluate", str(run_dir), "--episodes", str(plan.evaluation_episodes)]


# ------------------------------------------------------------------------------ run states
PENDING, UNFINISHED, TRAINED, DONE = "pending", "unfinished", "trained", "done"


def run_state(run_dir: Path) -> str:
    """done: summary.json and evaluation.json; trained: only the summary (evaluate again);
    unfinished: a directory without a summary (train again from scratch); pending: nothing."""
    if (run_dir / SUMMARY_JSON).is_file():
        return DONE if (run_dir / EVALUATION_JSON).is_file() else TRAINED
    return UNFINISHED if run_dir.exists() else PENDING


def check_plan(out: Path, plan: ExperimentPlan) -> None:
    """Refuse to mix scales in one folder; write ``plan.json`` for a new one."""
    path = out / PLAN_JSON
    if path.is_file():
        existing = {"recipe": "paper", **json.loads(path.read_text())}  # before recipes: paper
        if {k: existing.get(k) for k in plan.scale_dict()} != plan.scale_dict():
            raise ExperimentError(
                f"{out} holds an experiment at another scale ({existing.get('scale')}, "
                f"{existing.get('episodes')} episodes ≤ {existing.get('steps')} steps, "
                f"{existing['recipe']} recipe, overrides {existing.get('overrides')}): "
                "pick another --out"
            )
        planned = {r["name"] for r in existing.get("runs", [])}
        if planned >= {r.name for r in plan.runs}:
            return
        plan = dataclasses.replace(
            plan,
            runs=tuple(
                sorted(
                    set(plan.runs) | {PlannedRun(**r) for r in existing["runs"]}, key=_plan_order
                )
            ),
            seeds=max(plan.seeds, int(existing.get("seeds", 0))),
        )
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(plan.to_dict(), indent=2))


def _plan_order(run: PlannedRun) -> tuple[int, int]:
    keys = [c.key for c in CONFIGURATIONS]
    return keys.index(run.configuration), run.seed


# ------------------------------------------------------------------------------ progress
@dataclasses.dataclass
class RunStatus:
    """What the progress display shows of one run."""

    name: str
    state: str
    episodes_done: int = 0
    episodes_total: int = 0
    started: float | None = None
    finished: float | None = None
    note: str = ""

    def elapsed(self, now: float) -> float | None:
        if self.started is None:
            return None
        return (self.finished if self.finished is not None else now) - self.started


def status_lines(statuses: Sequence[RunStatus], now: float, started: float) -> list[str]:
    """One header line and one line per run: state, episodes done/total, elapsed."""
    counts = {s: sum(r.state == s for r in statuses) for s in ("done", "running", "failed")}
    finished = counts["done"] + sum(r.state == "skipped" for r in statuses)
    header = (
        f"experiment: {finished}/{len(statuses)} done, {counts['running']} running, "
        f"{counts['failed']} failed, {_clock(now - started)} elapsed"
    )
    width = max((len(s.name) for s in statuses), default=4)
    lines = [header]
    for s in statuses:
        elapsed = s.elapsed(now)
        lines.append(
            f"  {s.name:<{width}}  {s.state:<10} {s.episodes_done:>5}/{s.episodes_total:<5} "
            f"episodes  {_clock(elapsed) if elapsed is not None else '--:--':>8}"
            + (f"  {s.note}" if s.note else "")
        )
    return lines


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:02d}:{secs:02d}"


class ProgressDisplay:
    """Redraws the status block in place on a terminal; otherwise prints it as plain lines
    whenever a run changes state, and every ``plain_interval_s``."""

    def __init__(self, stream: TextIO, *, plain_interval_s: float = 60.0) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.plain_interval_s = plain_interval_s
        self._drawn = 0
        self._last_states: list[str] = []
        self._last_plain = -math.inf

    def show(self, statuses: Sequence[RunStatus], now: float, started: float) -> None:
        lines = status_lines(statuses, now, started)
        states = [s.state for s in statuses]
        if self.tty:
            if self._drawn:
                self.stream.write(f"\x1b[{self._drawn}F")
            self.stream.write("".join(f"\x1b[K{line}\n" for line in lines))
            self._drawn = len(lines)
        elif states != self._last_states or now - self._last_plain >= self.plain_interval_s:
            self.stream.write("\n".join(lines) + "\n")
            self._last_plain = now
        self._last_states = states
        self.stream.flush()

    def note(self, text: str) -> None:
        self.stream.write(f"experiment: {text}\n")
        self.stream.flush()
        self._drawn = 0  # draw the block anew below the note


# ------------------------------------------------------------------------------ the runner
def fl_swarm_executable() -> Path:
    """The installed ``fl-swarm`` (what the README's ``$FL`` is), through the ament index."""
    from fl_swarm_msgs_py.executables import ExecutableNotFoundError, find_node_executable

    try:
        return find_node_executable("fl_swarm_bringup", "fl-swarm")
    except ExecutableNotFoundError as error:
        raise ExperimentError(str(error)) from error


def runs_dir(out: Path) -> Path:
    return out / "runs"


def set_aside_unfinished(out: Path, name: str) -> Path:
    """Move an unfinished run and its log to ``<out>/interrupted/<name>-<UTC time>/``, out of
    the report but not lost: its episodes and checkpoints show how far it got."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    kept = out / "interrupted" / f"{name}-{stamp}"
    kept.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(runs_dir(out) / name, kept)
    log = out / "logs" / f"{name}.log"
    if log.is_file():
        shutil.move(log, kept / "experiment.log")
    return kept


def run_experiment(
    plan: ExperimentPlan,
    out: Path,
    *,
    jobs: int = 2,
    graph: bool = False,
    executable: Path | None = None,
    stream: TextIO | None = None,
    refresh_s: float = 3.0,
    poll_s: float = 0.5,
    snapshot_every_s: float | None = None,
) -> list[RunStatus]:
    """Train and evaluate every planned run not yet done, ``jobs`` at a time; return the runs'
    final states ("done", "skipped", "failed", or "busy": another live process holds it)."""
    if jobs < 1:
        raise ExperimentError(f"--jobs must be >= 1, got {jobs}")
    stream = stream or sys.stderr
    check_plan(out, plan)
    command = [str(executable or fl_swarm_executable())]
    display = ProgressDisplay(stream)
    total = plan.robots * plan.episodes
    statuses = {r.name: RunStatus(r.name, "pending", 0, total) for r in plan.runs}
    queue: list[tuple[PlannedRun, list[str]]] = []
    for run in plan.runs:
        run_dir = runs_dir(out) / run.name
        holder = run_holder(run_dir)
        if holder is not None:
            # Resuming it would cut its logs back to its snapshot under the live process.
            statuses[run.name].state = "busy"
            statuses[run.name].episodes_done = _episodes_so_far(run_dir, plan.episodes)
            display.note(f"{run.name}: process {holder} is training it; left alone")
            continue
        state = run_state(run_dir)
        if state == DONE:
            statuses[run.name].state = "skipped"
            statuses[run.name].episodes_done = total
            display.note(f"skipping {run.name}: finished (summary.json and evaluation.json)")
            continue
        if state == TRAINED:
            display.note(f"{run.name}: trained but not evaluated; evaluating it")
            queue.append((run, evaluate_argv(plan, run_dir)))
            continue
        resume_from = None
        if state == UNFINISHED:
            resume_from = _resume_point(run_dir, plan.robots, graph=graph)
        if resume_from is not None:
            statuses[run.name].episodes_done = _episodes_so_far(run_dir, plan.episodes)
            display.note(f"{run.name}: unfinished; resuming it from {resume_from}")
        elif state == UNFINISHED:
            why = (
                "it stopped before every robot's first checkpoint"
                if graph
                else "it stopped before its first snapshot"
            )
            kept = set_aside_unfinished(out, run.name)
            display.note(
                f"{run.name}: unfinished run found; restarting it from scratch ({why}); the "
                f"unfinished one is in {kept}"
            )
        argv = train_argv(
            plan,
            run,
            runs_dir(out),
            graph=graph,
            resume=resume_from is not None,
            snapshot_every_s=snapshot_every_s,
        )
        queue.append((run, argv))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    (out / "logs").mkdir(parents=True, exist_ok=True)
    running: dict[str, tuple[subprocess.Popen[bytes], TextIO, list[str]]] = {}
    started = shown = time.monotonic()
    last_states: list[str] = []
    try:
        while queue or running:
            while queue and len(running) < jobs:
                run, argv = queue.pop(0)
                # A resumed run's log goes on after the interrupted process's output.
                log_path = out / "logs" / f"{run.name}.log"
                log: TextIO = (
                    open(log_path, "a") if "--resume" in argv else open(log_path, "w")  # noqa: SIM115
                )
                log.write("$ fl-swarm " + " ".join(argv) + "\n")
                log.flush()
                process = subprocess.Popen(
                    [*command, *argv], stdout=log, stderr=subprocess.STDOUT, env=env
                )
                running[run.name] = (process, log, argv)
                statuses[run.name].state, statuses[run.name].started = "running", time.monotonic()
            for name, (process, run_log, argv) in list(running.items()):
                status = statuses[name]
                run_dir = runs_dir(out) / name
                status.episodes_done = _episodes_so_far(run_dir, plan.episodes)
                code = process.poll()
                if code is None:
                    if (run_dir / SUMMARY_JSON).is_file():
                        status.note = "evaluating"
                    continue
                run_log.close()
                del running[name]
                status.finished, status.note = time.monotonic(), ""
                elapsed = status.finished - (status.started or status.finished)
                if code == 0 and run_state(run_dir) == DONE:
                    status.state = "done"
                    (run_dir / RUN_TIMING_JSON).write_text(
                        json.dumps(
                            {"argv": argv, "wall_time_s": elapsed + _resumed_from_s(run_dir)},
                            indent=2,
                        )
                    )
                else:
                    status.state = "failed"
                    status.note = f"exit {code}, see {out / 'logs' / (name + '.log')}"
            now = time.monotonic()
            if now - shown >= refresh_s or [st.state for st in statuses.values()] != last_states:
                display.show(list(statuses.values()), now, started)
                shown, last_states = now, [st.state for st in statuses.values()]
            if queue or running:
                time.sleep(poll_s)
    finally:
        _stop(running)
    return list(statuses.values())


def _resume_point(run_dir: Path, robots: int, *, graph: bool) -> str | None:
    """What an unfinished run can go on from, or None (it must start over): an in-process
    run's committed snapshot; a graph run's checkpoints, if every robot has one (the
    aggregator resumes from its own, or starts at round 1 if it closed none)."""
    # Imported here: these modules bring torch, which the experiment's runner never needs.
    from fl_swarm_agent.run_artifacts import latest_checkpoint
    from fl_swarm_bringup.snapshot import SnapshotError, latest_snapshot

    if not (run_dir / CONFIG_YAML).is_file():
        return None
    if graph:
        checkpoints = [latest_checkpoint(run_dir, robot) for robot in range(robots)]
        if any(checkpoint is None for checkpoint in checkpoints):
            return None
        return "its nodes' checkpoints (" + ", ".join(c.name for c in checkpoints if c) + ")"
    try:
        snapshot = latest_snapshot(run_dir)
    except SnapshotError:
        return None
    return None if snapshot is None else f"its snapshot {snapshot.name}"


def _resumed_from_s(run_dir: Path) -> float:
    """Training time [s] a resumed run had done before the process that finished it."""
    summary = json.loads((run_dir / SUMMARY_JSON).read_text())
    return float(summary.get("resumed_from_elapsed_s", 0.0))


def _episodes_so_far(run_dir: Path, episodes: int) -> int:
    if not run_dir.is_dir():
        return 0
    return sum(min(count, episodes) for count in episodes_done(run_dir).values())


def _stop(running: Mapping[str, tuple[subprocess.Popen[bytes], TextIO, list[str]]]) -> None:
    """Interrupt what still runs (fl-swarm stops its own children on SIGINT), then kill it."""
    for process, _, _ in running.values():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 30.0
    for process, log, _ in running.values():
        try:
            process.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.close()


# ------------------------------------------------------------------------------ the report
METRICS: tuple[tuple[str, str], ...] = (
    ("final_average_reward", "final average reward"),
    ("catastrophic_interference", "N_ci (catastrophic interference)"),
    ("failed_agents", "N_fa (failed agents)"),
    ("success_train", "success rate, training arenas"),
    ("success_unseen", f"success rate, unseen arena ({UNSEEN_LAYOUT})"),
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
PAPER_METRIC = {
    "catastrophic_interference": "catastrophic_interference",
    "failed_agents": "failed_agents",
    "success_train": "success_rate",
    "completion_train_s": "completion_time_s",
}
"""Our metric → the :class:`PaperNumbers` field it is compared with."""
PERCENT = {
    "success_train",
    "success_unseen",
    "collision_train",
    "stalled_train",
    "training_goal_last",
    "training_collision_last",
    "exploration_end",
    "success_train_paper_limit",
    "success_unseen_paper_limit",
}


def run_metrics(run_dir: Path, robots: int) -> dict[str, Any]:
    """The report's numbers of one finished run (from summary.json and evaluation.json)."""
    (row,) = comparison_rows([run_dir])
    evaluation = json.loads((run_dir / EVALUATION_JSON).read_text())
    summary = json.loads((run_dir / SUMMARY_JSON).read_text())
    layouts = list(evaluation["layouts"])
    train = next((name for name in layouts if name != UNSEEN_LAYOUT), layouts[0])
    timing_path = run_dir / RUN_TIMING_JSON
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    paper_limit = paper_limit_evaluation(run_dir, evaluation)
    return {
        "run": row["run"],
        "seed": row["seed"],
        "final_average_reward": row["final_average_reward"],
        "catastrophic_interference": row["catastrophic_interference"],
        "failed_agents": row["failed_agents"],
        "success_train": row[f"success_{train}"],
        "success_unseen": row.get(f"success_{UNSEEN_LAYOUT}", math.nan),
        "completion_train_s": row[f"completion_s_{train}"],
        "completion_unseen_s": row.get(f"completion_s_{UNSEEN_LAYOUT}", math.nan),
        "collision_train": evaluation["layouts"][train].get("collision_rate", math.nan),
        # Evaluations written before stalls were counted lack the rate.
        "stalled_train": evaluation["layouts"][train].get("stalled_rate", math.nan),
        "training_goal_last": summary.get("training_success_rate_last", math.nan),
        "training_collision_last": summary.get("training_collision_rate_last", math.nan),
        "success_train_paper_limit": paper_limit.get(train, math.nan),
        "success_unseen_paper_limit": paper_limit.get(UNSEEN_LAYOUT, math.nan),
        "exploration_end": exploration_end(run_dir),
        "gradient_steps_per_network": gradient_steps_per_network(run_dir, summary["strategy"]),
        "megabytes_per_robot": row["bytes_total"] / robots / 1e6,
        "training_wall_time_s": row["wall_time_s"],
        "run_wall_time_s": timing.get("wall_time_s", math.nan),
        "training_layout": train,
    }


def gradient_steps_per_network(run_dir: Path, strategy: str) -> float:
    """How many gradient steps each trained network took, from the run's transitions and its
    t_train: SNDDPG's one server network learns from every robot's transitions, every other
    strategy's network from its own robot's (the warm-up before ``learning_starts`` is ignored).
    An SNDDPG robot whose budget runs out trains its own copy from then on; those steps are not
    counted, so the figure holds for SNDDPG runs that stayed within their budget."""
    ddpg = _load_learning(run_dir / CONFIG_YAML).ddpg
    transitions = sum(record.steps for record in load_episodes(run_dir))
    networks = 1 if strategy == "snddpg" else len(robot_dirs(run_dir))
    return transitions / max(networks, 1) / ddpg.train_every * ddpg.gradient_steps


def exploration_end(run_dir: Path) -> float:
    """Mean over robots of the exploration each robot was left with after its last episode
    (every strategy explores per robot, over that robot's own transitions)."""
    exploration = _load_learning(run_dir / CONFIG_YAML).exploration
    steps: dict[int, int] = {}
    for record in load_episodes(run_dir):
        steps[record.robot_id] = steps.get(record.robot_id, 0) + record.steps
    if not steps:
        return math.nan
    return float(np.mean([exploration_after(exploration, n) for n in steps.values()]))


def paper_limit_evaluation(run_dir: Path, evaluation: Mapping[str, Any]) -> dict[str, float]:
    """Success rate per layout under the paper's time limit: the run's own evaluation if it had
    that limit, else its ``evaluation-steps1024.json``, else nothing."""
    if evaluation.get("max_steps") == PAPER_LIMIT_STEPS:
        source: Mapping[str, Any] = evaluation
    elif (run_dir / PAPER_LIMIT_JSON).is_file():
        source = json.loads((run_dir / PAPER_LIMIT_JSON).read_text())
    else:
        return {}
    return {name: float(layout["success_rate"]) for name, layout in source["layouts"].items()}


def mean_std(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean and sample standard deviation over the finite values (NaN std for one value)."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not finite:
        return math.nan, math.nan, 0
    std = float(np.std(finite, ddof=1)) if len(finite) > 1 else math.nan
    return float(np.mean(finite)), std, len(finite)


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
        stats = {
            key: dict(zip(("mean", "std", "n"), mean_std([r[key] for r in finished]), strict=True))
            for key, _ in METRICS
        }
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
        return f"{value:.1f} s" if value < 60 else _clock(value)
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def _mean_std_text(key: str, stat: Mapping[str, Any]) -> str:
    if not stat["n"]:
        return "–"
    text = _number(key, stat["mean"])
    if stat["n"] > 1:
        std = stat["std"]
        text += f" ± {_number(key, std) if key not in PERCENT else f'{100 * std:.0f}'}"
    return text


def _paper_value(key: str, configuration: Mapping[str, Any]) -> float | None:
    paper = configuration["paper"]
    field = PAPER_METRIC.get(key)
    return None if paper is None or field is None else paper[field]


def compute_total_text(results: Mapping[str, Any]) -> str:
    """The compute the finished runs took, summed over runs (runs in parallel overlap, so this
    is core-time, not the wall time the folder took to fill)."""
    runs = [run for c in results["configurations"].values() for run in c["runs"]]
    training = math.fsum(r["training_wall_time_s"] for r in runs)
    timed = [r["run_wall_time_s"] for r in runs if math.isfinite(r["run_wall_time_s"])]
    with_evaluation = f"{_clock(math.fsum(timed))} with evaluation"
    if len(timed) < len(runs):  # runs from before run timing was kept
        with_evaluation += f" over the {len(timed)} run{'s' * (len(timed) != 1)} that timed it"
    return (
        f"Time summed over the {len(runs)} finished runs: {_clock(training)} of training, "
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
            + ", ".join(f"`{o}`" for o in RECIPES.get(recipe, ()))
            + ' (why, with ablations: README, "Beyond the paper").',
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
        f"Evaluation: {plan['evaluation_episodes']} episodes per robot in the training arenas "
        f"and in the unseen `{UNSEEN_LAYOUT}` arena. Mean ± sample std over seeds; "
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
        ("success_unseen", "success (unseen)"),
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
            paper = _paper_value(key, configuration)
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
        lines.append("| metric | ours (mean ± std) | " + " | ".join(seeds) + " | paper |")
        lines.append("|---|---|" + "---|" * len(seeds) + "---|")
        for key, label in METRICS:
            if key.endswith("_paper_limit") and plan["steps"] >= PAPER_LIMIT_STEPS:
                continue  # the evaluation above already had the paper's limit
            lines.append(
                f"| {label} | {_mean_std_text(key, configuration['stats'][key])} | "
                + " | ".join(_number(key, r[key]) for r in runs)
                + f" | {_number(key, _paper_value(key, configuration))} |"
            )
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({path})" for name, path in FIGURES.items()]
    return "\n".join(lines) + "\n"


def reward_curves(plan: ExperimentPlan, out: Path, key: str) -> list[np.ndarray]:
    """The average-over-agents reward curve of every finished seed of one configuration."""
    curves = []
    for run in plan.runs:
        run_dir = runs_dir(out) / run.name
        if run.configuration == key and run_state(run_dir) == DONE:
            curves.append(average_over_agents(rewards_by_robot(load_episodes(run_dir))))
    return curves


def training_outcomes(plan: ExperimentPlan, out: Path, key: str) -> list[dict[str, np.ndarray]]:
    """How the training episodes of every finished seed of one configuration ended, over time."""
    window = max(3, plan.episodes // 10)
    return [
        outcome_shares(load_episodes(runs_dir(out) / run.name), window)
        for run in plan.runs
        if run.configuration == key and run_state(runs_dir(out) / run.name) == DONE
    ]


def write_figures(plan: ExperimentPlan, out: Path, results: Mapping[str, Any]) -> list[Path]:
    labels = {c.key: c.label for c in CONFIGURATIONS}
    configs = results["configurations"]
    present = [key for key in labels if key in configs]
    main = [key for key in STRATEGY_KEYS if key in configs]
    suffix = (
        ""
        if ExperimentPlan(**{**results["plan"], "runs": ()}).is_paper_scale
        else (
            f"\n{plan.scale} scale: {plan.episodes} episodes ≤ {plan.steps} steps, "
            f"{plan.seeds} seed{'s' * (plan.seeds > 1)} (not the paper's)"
        )
    )
    paths = [
        plot_reward_bands(
            {labels[k]: reward_curves(plan, out, k) for k in main},
            out / FIGURES["reward_curves"],
            title=f"Average reward over agents (mean, band: min–max over seeds){suffix}",
        ),
        plot_reward_bands(
            {
                labels[k]: reward_curves(plan, out, k)
                for k in ("flddpg", "flddpg_hard")
                if k in configs
            },
            out / FIGURES["hard_vs_soft"],
            title=f"FLDDPG: soft vs hard weight update{suffix}",
        ),
    ]

    paths.append(
        plot_outcome_panels(
            {labels[k]: training_outcomes(plan, out, k) for k in present},
            out / FIGURES["training_outcomes"],
            title=f"How training episodes ended{suffix}",
        )
    )

    def ours(key: str) -> BarSeries:
        stats = [configs[k]["stats"][key] for k in present]
        return BarSeries([s["mean"] for s in stats], [s["std"] for s in stats])

    def paper(key: str) -> BarSeries:
        values = [_paper_value(key, configs[k]) for k in present]
        return BarSeries([math.nan if v is None else v for v in values])

    groups = [labels[k] for k in present]
    paths.append(
        plot_bar_panels(
            groups,
            [
                (
                    "Catastrophic interference N_ci",
                    "events per run",
                    {
                        "ours": ours("catastrophic_interference"),
                        "paper": paper("catastrophic_interference"),
                    },
                ),
                (
                    "Failed agents N_fa",
                    "agents per run",
                    {"ours": ours("failed_agents"), "paper": paper("failed_agents")},
                ),
            ],
            out / FIGURES["interference_failed"],
            title=suffix.strip(),
        )
    )
    paths.append(
        plot_bar_panels(
            groups,
            [
                (
                    "Success rate",
                    "share of evaluation episodes",
                    {
                        "ours, training arenas": ours("success_train"),
                        "ours, unseen arena": ours("success_unseen"),
                        "paper (training arenas)": paper("success_train"),
                    },
                ),
                (
                    "Completion time",
                    "s",
                    {
                        "ours, training arenas": ours("completion_train_s"),
                        "ours, unseen arena": ours("completion_unseen_s"),
                        "paper (training arenas)": paper("completion_train_s"),
                    },
                ),
            ],
            out / FIGURES["success_completion"],
            title=suffix.strip(),
        )
    )
    return paths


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


def planned_from_folder(out: Path) -> ExperimentPlan:
    """The plan stored in ``out/plan.json`` (for ``--report-only``)."""
    path = out / PLAN_JSON
    if not path.is_file():
        raise ExperimentError(f"{out} has no {PLAN_JSON}: run the experiment first")
    data = json.loads(path.read_text())
    data["overrides"] = tuple(data["overrides"])
    data["runs"] = tuple(PlannedRun(**r) for r in data["runs"])
    return ExperimentPlan(**data)


def experiment_main(args: Any, argv: Sequence[str]) -> int:
    """``fl-swarm experiment paper``: plan, run what is not done, report; 1 if a run failed."""
    out = Path(args.out) if args.out else DEFAULT_OUT
    if not args.report_only:
        plan = plan_experiment(
            args.scale,
            seeds=args.seeds,
            episodes=args.episodes,
            steps=args.steps,
            only=args.only,
            recipe=args.recipe,
            extra_overrides=args.set or (),
            fit_exploration=args.fit_exploration,
        )
        print(f"experiment: {len(plan.runs)} runs, {plan.describe()} → {out}", file=sys.stderr)
        note = exploration_note(plan)
        if note:
            print(f"experiment: warning: {note}", file=sys.stderr)
        statuses = run_experiment(
            plan, out, jobs=args.jobs, graph=args.graph, snapshot_every_s=args.snapshot_every
        )
        if any(s.state in ("done", "failed") for s in statuses):
            # Appended: a folder is often filled by several commands (--only, more --seeds).
            with open(out / COMMAND_TXT, "a") as history:
                history.write("fl-swarm " + " ".join(argv[1:]) + "\n")
    else:
        statuses = []
    command_path = out / COMMAND_TXT
    commands = command_path.read_text().splitlines() if command_path.is_file() else []
    results = write_results(
        planned_from_folder(out), out, commands=[c for c in commands if c.strip()]
    )
    print(f"experiment: report {out / RESULTS_MD}", file=sys.stderr)
    if results["missing"]:
        print(f"experiment: not finished: {', '.join(results['missing'])}", file=sys.stderr)
    return 1 if any(s.state == "failed" for s in statuses) else 0
