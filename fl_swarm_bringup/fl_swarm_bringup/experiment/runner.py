"""Runs a plan: ``fl-swarm train ... --evaluate N`` subprocesses, ``jobs`` at a time, one torch
thread each, skipping what a previous invocation finished.

A run with ``summary.json`` and ``evaluation.json`` is done and skipped, one with only the summary
is evaluated again, a half-finished run goes on with ``fl-swarm train --resume`` (in-process:
from its latest snapshot, :mod:`fl_swarm_bringup.snapshot`; graph: from its nodes'
checkpoints), one with nothing to resume from is set aside under ``interrupted/`` and trained
again, and one another live process trains is left alone.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TextIO

from fl_swarm_bringup.experiment.data import ExperimentError
from fl_swarm_bringup.experiment.plan import (
    DONE,
    RUN_TIMING_JSON,
    TRAINED,
    UNFINISHED,
    ExperimentPlan,
    PlannedRun,
    check_plan,
    run_state,
    runs_dir,
)
from fl_swarm_bringup.progress import ExperimentProgress, RunStatus
from fl_swarm_bringup.reports import SUMMARY_JSON, episodes_done
from fl_swarm_bringup.run_config import CONFIG_YAML
from fl_swarm_bringup.run_lock import run_holder

RUN_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
"""What every run's process adds to its environment: one BLAS thread, output as it comes."""


def write_run_timing(run_dir: Path, argv: list[str], elapsed_s: float) -> None:
    """The finished run's command and wall time (this process's plus what it resumed from)."""
    timing = {"argv": argv, "wall_time_s": elapsed_s + resumed_from_s(run_dir)}
    (run_dir / RUN_TIMING_JSON).write_text(json.dumps(timing, indent=2))


def fl_swarm_executable() -> Path:
    """The installed ``fl-swarm`` (what the README's ``$FL`` is), through the ament index."""
    from fl_swarm_msgs_py.executables import ExecutableNotFoundError, find_node_executable

    try:
        return find_node_executable("fl_swarm_bringup", "fl-swarm")
    except ExecutableNotFoundError as error:
        raise ExperimentError(str(error)) from error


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
    total = plan.robots * plan.episodes
    statuses = {r.name: RunStatus(r.name, "pending", 0, total) for r in plan.runs}
    display = ExperimentProgress(stream)
    running: dict[str, tuple[subprocess.Popen[bytes], TextIO, list[str]]] = {}
    try:
        queue = _commands(plan, out, statuses, display, graph, snapshot_every_s)
        env = {**os.environ, **RUN_ENVIRONMENT}
        (out / "logs").mkdir(parents=True, exist_ok=True)
        started = shown = time.monotonic()
        last_states: list[str] = []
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
                status.episodes_done = episodes_so_far(run_dir, plan.episodes)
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
                    write_run_timing(run_dir, argv, elapsed)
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
        display.close()
    return list(statuses.values())


def _commands(
    plan: ExperimentPlan,
    out: Path,
    statuses: Mapping[str, RunStatus],
    display: ExperimentProgress,
    graph: bool,
    snapshot_every_s: float | None,
) -> list[tuple[PlannedRun, list[str]]]:
    """The ``fl-swarm`` command each run still needs (see :func:`run_command`)."""
    queue = []
    for run in plan.runs:
        argv = run_command(plan, run, out, statuses, display, graph, snapshot_every_s)
        if argv is not None:
            queue.append((run, argv))
    return queue


def run_command(
    plan: ExperimentPlan,
    run: PlannedRun,
    out: Path,
    statuses: Mapping[str, RunStatus],
    display: ExperimentProgress,
    graph: bool,
    snapshot_every_s: float | None,
    argv_runs_dir: Path | None = None,
) -> list[str] | None:
    """The ``fl-swarm`` command ``run`` still needs, decided from its files under ``out``:
    none (finished, or another live process trains it), an evaluation, a resumed training or a
    fresh one (an unfinished run that cannot resume is set aside first). ``argv_runs_dir``: where
    the command finds the runs (default: ``out``'s; a Ray worker has its own copy)."""
    run_dir = runs_dir(out) / run.name
    argv_runs = argv_runs_dir if argv_runs_dir is not None else runs_dir(out)
    holder = run_holder(run_dir)
    if holder is not None:
        # Resuming it would cut its logs back to its snapshot under the live process.
        statuses[run.name].state = "busy"
        statuses[run.name].episodes_done = episodes_so_far(run_dir, plan.episodes)
        display.note(f"{run.name}: process {holder} is training it; left alone")
        return None
    state = run_state(run_dir)
    if state == DONE:
        statuses[run.name].state = "skipped"
        statuses[run.name].episodes_done = statuses[run.name].episodes_total
        display.note(f"skipping {run.name}: finished (summary.json and evaluation.json)")
        return None
    if state == TRAINED:
        display.note(f"{run.name}: trained but not evaluated; evaluating it")
        return evaluate_argv(plan, argv_runs / run.name)
    resume_from = None
    if state == UNFINISHED:
        resume_from = _resume_point(run_dir, plan.robots, graph=graph)
    if resume_from is not None:
        statuses[run.name].episodes_done = episodes_so_far(run_dir, plan.episodes)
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
    return train_argv(
        plan,
        run,
        argv_runs,
        graph=graph,
        resume=resume_from is not None,
        snapshot_every_s=snapshot_every_s,
    )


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


def resumed_from_s(run_dir: Path) -> float:
    """Training time [s] a resumed run had done before the process that finished it."""
    summary = json.loads((run_dir / SUMMARY_JSON).read_text())
    return float(summary.get("resumed_from_elapsed_s", 0.0))


def episodes_so_far(run_dir: Path, episodes: int) -> int:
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
