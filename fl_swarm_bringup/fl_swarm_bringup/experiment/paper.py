"""The paper's reference numbers (``paper.yaml``) and which of our metrics each is compared with.

``paper.yaml`` is read once, here, into :data:`PAPER_RESULTS` (one :class:`PaperNumbers` per
strategy), :data:`PAPER_SEEDS` and :data:`EVALUATION_EPISODES`.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any

from fl_swarm_agent.config import StrategyName
from fl_swarm_bringup.experiment.data import Entry, ExperimentError, load_data, mapping

PAPER_YAML = "paper.yaml"


@dataclasses.dataclass(frozen=True)
class PaperNumbers:
    """What the paper's text reports for one strategy (None: only in a figure, or not at all)."""

    success_rate: float | None
    catastrophic_interference: float | None
    failed_agents: float | None
    completion_time_s: float | None


@dataclasses.dataclass(frozen=True)
class PaperReference:
    """The paper's experiment as ``paper.yaml`` states it."""

    seeds: int
    evaluation_episodes: int
    results: dict[str, PaperNumbers]


def read_paper(data: object, source: str) -> PaperReference:
    """``paper.yaml``'s contents (``data``, parsed YAML) checked and typed; ``source`` names the
    file in errors."""
    top = Entry(data, source, required=("seeds", "evaluation_episodes", "results"))
    strategies = typing.get_args(StrategyName)
    fields = [field.name for field in dataclasses.fields(PaperNumbers)]
    results = {}
    for strategy, numbers in mapping(top.raw("results"), f"{source}: results").items():
        where = f"{source}: results.{strategy}"
        if strategy not in strategies:
            raise ExperimentError(f"{where}: not a strategy; choose from {list(strategies)}")
        entry = Entry(numbers, where, required=fields)
        results[strategy] = PaperNumbers(**{name: entry.optional_number(name) for name in fields})
    reference = PaperReference(
        seeds=top.integer("seeds"),
        evaluation_episodes=top.integer("evaluation_episodes"),
        results=results,
    )
    if reference.seeds < 1 or reference.evaluation_episodes < 1:
        raise ExperimentError(f"{source}: seeds and evaluation_episodes must be >= 1")
    return reference


_PAPER = read_paper(load_data(PAPER_YAML), PAPER_YAML)
PAPER_RESULTS: dict[str, PaperNumbers] = _PAPER.results
"""The paper's numbers per strategy."""
PAPER_SEEDS = _PAPER.seeds
EVALUATION_EPISODES = _PAPER.evaluation_episodes
"""Evaluation episodes per robot and layout (the paper: 20 runs of each of the four models)."""

PAPER_METRIC = {
    "catastrophic_interference": "catastrophic_interference",
    "failed_agents": "failed_agents",
    "success_train": "success_rate",
    "completion_train_s": "completion_time_s",
}
"""Our metric (a key of the report's metrics) → the :class:`PaperNumbers` field it is compared
with."""


def paper_value(key: str, configuration: Mapping[str, Any]) -> float | None:
    """The paper's number for our metric ``key`` of one configuration of the results (whose
    ``paper`` holds its :class:`PaperNumbers` as a dict, or None), or None where it gives none."""
    paper = configuration["paper"]
    field = PAPER_METRIC.get(key)
    return None if paper is None or field is None else paper[field]
