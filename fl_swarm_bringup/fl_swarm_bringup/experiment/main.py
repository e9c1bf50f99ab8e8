"""``fl-swarm experiment paper``: plan, run what is not done, report (the CLI's glue; the
argument parser is :func:`fl_swarm_bringup.cli.build_parser`)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fl_swarm_bringup.experiment.data import ExperimentError
from fl_swarm_bringup.experiment.plan import (
    COMMAND_TXT,
    DEFAULT_OUT,
    exploration_note,
    plan_experiment,
    planned_from_folder,
)
from fl_swarm_bringup.experiment.report import RESULTS_MD, write_results
from fl_swarm_bringup.experiment.runner import run_experiment
from fl_swarm_bringup.progress import RunStatus


def experiment_main(args: Any, argv: Sequence[str]) -> int:
    """``fl-swarm experiment paper``: plan, run what is not done, report; 1 if a run failed."""
    out = Path(args.out) if args.out else DEFAULT_OUT
    statuses: list[RunStatus] = []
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
        if args.backend == "ray":
            from fl_swarm_bringup.experiment.ray_backend import run_experiment_ray

            statuses = run_experiment_ray(
                plan,
                out,
                address=args.address,
                graph=args.graph,
                snapshot_every_s=args.snapshot_every,
            )
        else:
            if args.address is not None:
                raise ExperimentError("--address is the Ray cluster's: give --backend ray too")
            statuses = run_experiment(
                plan, out, jobs=args.jobs, graph=args.graph, snapshot_every_s=args.snapshot_every
            )
        if any(s.state in ("done", "failed") for s in statuses):
            # Appended: a folder is often filled by several commands (--only, more --seeds).
            with open(out / COMMAND_TXT, "a") as history:
                history.write("fl-swarm " + " ".join(argv[1:]) + "\n")
    command_path = out / COMMAND_TXT
    commands = command_path.read_text().splitlines() if command_path.is_file() else []
    results = write_results(
        planned_from_folder(out), out, commands=[c for c in commands if c.strip()]
    )
    print(f"experiment: report {out / RESULTS_MD}", file=sys.stderr)
    if results["missing"]:
        print(f"experiment: not finished: {', '.join(results['missing'])}", file=sys.stderr)
    return 1 if any(s.state == "failed" for s in statuses) else 0
