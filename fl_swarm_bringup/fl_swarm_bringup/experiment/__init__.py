"""``fl-swarm experiment paper``: the paper's experiment as a plan, a resumable runner, a report.

The paper (Section IV) trains IDDPG, SNDDPG, SEDDPG and FLDDPG, each with three random seeds,
4 robots × 120 episodes ≤ 1024 steps under the 132 MB communication budget, then evaluates every
robot's final policy 20 times; a design experiment compares FLDDPG's hard (τ = 0) and soft
(τ = 0.5) weight update.

=================  ==============================================================================
``plan``           configurations, scales and recipes (``recipes.yaml``), :func:`plan_experiment`,
                   the exploration fitted to short runs, a results folder's ``plan.json``
``runner``         :func:`run_experiment`: ``fl-swarm train ... --evaluate N`` subprocesses,
                   ``jobs`` at a time; skips, evaluates, resumes or sets aside what it finds
``report``         each run's numbers, mean ± std over seeds, ``results.md`` / ``results.json``
``figures``        the report's PNG figures
``paper``          the paper's reference numbers (``paper.yaml``)
``data``           reading and checking the YAML data files; :class:`ExperimentError`
``main``           :func:`experiment_main`, the CLI's glue
=================  ==============================================================================

Layout of the results folder (``--out``)::

    plan.json                 the scale and the runs (a rerun must plan the same scale)
    command.txt               every command that ran runs, one per line, oldest first
    runs/<name>/              one ordinary run directory per run (summary.json, evaluation.json)
    logs/<name>.log           the run's fl-swarm output
    results.md, results.json  the report
    *.png                     reward curves, N_ci / N_fa, success rate and completion time
"""

from fl_swarm_bringup.experiment.data import ExperimentError
from fl_swarm_bringup.experiment.figures import FIGURES, write_figures
from fl_swarm_bringup.experiment.main import experiment_main
from fl_swarm_bringup.experiment.paper import (
    EVALUATION_EPISODES,
    PAPER_RESULTS,
    PAPER_SEEDS,
    PaperNumbers,
)
from fl_swarm_bringup.experiment.plan import (
    CONFIGURATIONS,
    RECIPES,
    RUN_TIMING_JSON,
    SCALES,
    STRATEGY_KEYS,
    Configuration,
    ExperimentPlan,
    PlannedRun,
    Recipe,
    Scale,
    check_plan,
    exploration_note,
    load_learning,
    plan_experiment,
    planned_from_folder,
    run_state,
    runs_dir,
)
from fl_swarm_bringup.experiment.report import (
    PAPER_LIMIT_JSON,
    PAPER_LIMIT_STEPS,
    collect_results,
    compute_total_text,
    exploration_end,
    gradient_steps_per_network,
    results_markdown,
    write_results,
)
from fl_swarm_bringup.experiment.runner import fl_swarm_executable, run_experiment, train_argv

__all__ = [
    "CONFIGURATIONS",
    "EVALUATION_EPISODES",
    "FIGURES",
    "PAPER_LIMIT_JSON",
    "PAPER_LIMIT_STEPS",
    "PAPER_RESULTS",
    "PAPER_SEEDS",
    "RECIPES",
    "RUN_TIMING_JSON",
    "SCALES",
    "STRATEGY_KEYS",
    "Configuration",
    "ExperimentError",
    "ExperimentPlan",
    "PaperNumbers",
    "PlannedRun",
    "Recipe",
    "Scale",
    "check_plan",
    "collect_results",
    "compute_total_text",
    "experiment_main",
    "exploration_end",
    "exploration_note",
    "fl_swarm_executable",
    "gradient_steps_per_network",
    "load_learning",
    "plan_experiment",
    "planned_from_folder",
    "results_markdown",
    "run_experiment",
    "run_state",
    "runs_dir",
    "train_argv",
    "write_figures",
    "write_results",
]
