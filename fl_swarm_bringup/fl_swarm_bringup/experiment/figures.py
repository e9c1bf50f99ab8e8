"""The experiment's figures: reward curves (all strategies; FLDDPG soft vs hard), how training
episodes ended, N_ci / N_fa and success rate / completion time beside the paper's numbers."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_bringup.experiment.paper import paper_value
from fl_swarm_bringup.experiment.plan import (
    CONFIGURATIONS,
    DONE,
    STRATEGY_KEYS,
    ExperimentPlan,
    run_state,
    runs_dir,
)
from fl_swarm_bringup.plots import (
    BarSeries,
    average_over_agents,
    outcome_shares,
    plot_bar_panels,
    plot_outcome_panels,
    plot_reward_bands,
    rewards_by_robot,
)
from fl_swarm_bringup.reports import load_episodes

FIGURES = {
    "reward_curves": "reward_curves.png",
    "hard_vs_soft": "hard_vs_soft.png",
    "interference_failed": "interference_failed.png",
    "success_completion": "success_completion.png",
    "training_outcomes": "training_outcomes.png",
}
"""Figure name → its file in the results folder."""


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
    """Draw :data:`FIGURES` into ``out`` from the finished runs and ``results`` (the report's
    numbers per configuration, :func:`fl_swarm_bringup.experiment.report.collect_results`)."""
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
        values = [paper_value(key, configs[k]) for k in present]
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
