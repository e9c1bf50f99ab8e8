"""The experiment's plan: configurations, scales and recipes (``recipes.yaml``), the list of runs,
the exploration fitted to the runs' length, and a results folder's ``plan.json``.

:func:`plan_experiment` lays the paper's experiment out as a list of runs (five configurations ×
seeds) at a :data:`SCALES` preset, optionally shortened with ``episodes`` / ``steps`` and changed
by a :data:`RECIPES` recipe. :func:`check_plan` keeps one results folder at one scale, and
:func:`run_state` says from its files how far each run got.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml

from fl_swarm_agent.config import (
    AgentConfig,
    ConfigError,
    FederatedConfig,
    StrategyName,
    apply_overrides,
)
from fl_swarm_agent.config import from_dict as config_from_dict
from fl_swarm_agent.noise import decay_reaching, exploration_after
from fl_swarm_bringup.evaluation import DEFAULT_EPISODES
from fl_swarm_bringup.experiment.data import Entry, ExperimentError, load_data, mapping, sequence
from fl_swarm_bringup.experiment.paper import PAPER_SEEDS
from fl_swarm_bringup.reports import EVALUATION_JSON, SUMMARY_JSON

RECIPES_YAML = "recipes.yaml"

# ------------------------------------------------------------------------------ the results folder
PLAN_JSON = "plan.json"
RUN_TIMING_JSON = "experiment_run.json"
"""Per run: the command that finished it and its wall time, training and evaluation."""
COMMAND_TXT = "command.txt"
DEFAULT_OUT = Path("runs/experiment-paper")


def runs_dir(out: Path) -> Path:
    return out / "runs"


PENDING, UNFINISHED, TRAINED, DONE = "pending", "unfinished", "trained", "done"


def run_state(run_dir: Path) -> str:
    """done: summary.json and evaluation.json; trained: only the summary (evaluate again);
    unfinished: a directory without a summary (train again from scratch); pending: nothing."""
    if (run_dir / SUMMARY_JSON).is_file():
        return DONE if (run_dir / EVALUATION_JSON).is_file() else TRAINED
    return UNFINISHED if run_dir.exists() else PENDING


# ------------------------------------------------------------------------------ recipes.yaml
@dataclasses.dataclass(frozen=True)
class Configuration:
    """One line of the paper's comparison: a strategy, and τ for FLDDPG."""

    key: str
    label: str
    strategy: str
    tau: float | None = None


@dataclasses.dataclass(frozen=True)
class Scale:
    """How long each run is: a packaged config file (or the defaults) plus overrides."""

    name: str
    description: str
    config_file: str | None = None
    overrides: tuple[str, ...] = ()
    evaluation_episodes: int = DEFAULT_EPISODES
    """Test episodes per robot and evaluation: the protocol's (the paper ran 20)."""


@dataclasses.dataclass(frozen=True)
class Recipe:
    """Learning overrides on top of a scale, what they are and why they help (measured by
    ablation: docs/experiments.md, "Beyond the paper")."""

    name: str
    description: str
    overrides: tuple[str, ...]
    why: str = ""


@dataclasses.dataclass(frozen=True)
class PlanData:
    """What ``recipes.yaml`` holds."""

    configurations: tuple[Configuration, ...]
    main_comparison: tuple[str, ...]
    scales: dict[str, Scale]
    recipes: dict[str, Recipe]


def _checked_overrides(overrides: tuple[str, ...], where: str) -> tuple[str, ...]:
    """Refuse an override the learning tree does not know, when the data is read."""
    try:
        apply_overrides(AgentConfig(), overrides)
    except ConfigError as error:
        raise ExperimentError(f"{where}.overrides: {error}") from error
    return overrides


def _configuration(data: object, where: str) -> Configuration:
    entry = Entry(data, where, required=("key", "label", "strategy"), optional=("tau",))
    strategy = entry.text("strategy")
    strategies = typing.get_args(StrategyName)
    if strategy not in strategies:
        raise ExperimentError(
            f"{where}.strategy: unknown strategy {strategy!r}; choose from {list(strategies)}"
        )
    raw_tau = entry.raw("tau")
    if raw_tau == "default":
        tau: float | None = FederatedConfig().soft_update_tau
    elif raw_tau is None or (isinstance(raw_tau, int | float) and not isinstance(raw_tau, bool)):
        tau = entry.optional_number("tau")
    else:
        raise ExperimentError(f"{where}.tau: expected a number or 'default', got {raw_tau!r}")
    label = entry.text("label")
    try:
        label = label.format(tau=tau)
    except (KeyError, IndexError, ValueError, TypeError) as error:
        raise ExperimentError(
            f"{where}.label: {label!r} has a placeholder other than {{tau}} for its τ "
            f"({tau}): {error}"
        ) from error
    return Configuration(entry.text("key"), label, strategy, tau)


def _scale(name: str, data: object, where: str) -> Scale:
    entry = Entry(
        data,
        where,
        required=("description",),
        optional=("config_file", "overrides", "evaluation_episodes"),
    )
    scale = Scale(
        name,
        entry.text("description"),
        config_file=entry.optional_text("config_file"),
        overrides=_checked_overrides(entry.texts("overrides"), where),
        evaluation_episodes=entry.integer("evaluation_episodes", DEFAULT_EPISODES),
    )
    if scale.evaluation_episodes < 1:
        raise ExperimentError(f"{where}.evaluation_episodes: must be >= 1")
    return scale


def _recipe(name: str, data: object, where: str, earlier: dict[str, Recipe]) -> Recipe:
    entry = Entry(data, where, required=("description", "overrides"), optional=("why", "extends"))
    base: tuple[str, ...] = ()
    if entry.has("extends"):
        extends = entry.text("extends")
        if extends not in earlier:
            raise ExperimentError(
                f"{where}.extends: {extends!r} is not a recipe above it; choose from "
                f"{list(earlier)}"
            )
        base = earlier[extends].overrides
    return Recipe(
        name,
        entry.text("description"),
        _checked_overrides((*base, *entry.texts("overrides")), where),
        why=entry.text("why"),
    )


def read_plan_data(data: object, source: str) -> PlanData:
    """``recipes.yaml``'s contents (``data``, parsed YAML) checked and typed; ``source`` names
    the file in errors."""
    top = Entry(data, source, required=("configurations", "main_comparison", "scales", "recipes"))
    where = f"{source}: configurations"
    configurations = tuple(
        _configuration(item, f"{where}[{index}]")
        for index, item in enumerate(sequence(top.raw("configurations"), where))
    )
    keys = [c.key for c in configurations]
    if len(set(keys)) != len(keys):
        raise ExperimentError(f"{where}: a key is given twice in {keys}")
    main_comparison = top.texts("main_comparison")
    unknown = sorted(set(main_comparison) - set(keys))
    if unknown:
        raise ExperimentError(f"{source}: main_comparison: unknown configuration(s) {unknown}")
    scales = {
        name: _scale(name, item, f"{source}: scales.{name}")
        for name, item in mapping(top.raw("scales"), f"{source}: scales").items()
    }
    recipes: dict[str, Recipe] = {}
    for name, item in mapping(top.raw("recipes"), f"{source}: recipes").items():
        recipes[name] = _recipe(name, item, f"{source}: recipes.{name}", recipes)
    for table, names in (("scales", scales), ("recipes", recipes)):
        if "paper" not in names:
            raise ExperimentError(f"{source}: {table}: missing 'paper' (the default)")
    return PlanData(configurations, main_comparison, scales, recipes)


_DATA = read_plan_data(load_data(RECIPES_YAML), RECIPES_YAML)
CONFIGURATIONS: tuple[Configuration, ...] = _DATA.configurations
STRATEGY_KEYS: tuple[str, ...] = _DATA.main_comparison
"""The four strategies of the main comparison (the hard update is the design experiment)."""
SCALES: dict[str, Scale] = _DATA.scales
RECIPES: dict[str, Recipe] = _DATA.recipes
"""Learning recipes on top of a scale: ``paper`` is the paper's method as it stands; the others
are overrides whose effect is measured by ablation (docs/experiments.md, "Beyond the paper")."""


# ------------------------------------------------------------------------------ the plan
@dataclasses.dataclass(frozen=True)
class PlannedRun:
    """One training run of the experiment and its evaluation."""

    name: str
    configuration: str
    strategy: str
    seed: int
    tau: float | None


_LENGTH_KEYS = ("training.episodes=", "training.steps_per_episode=")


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
        recipe = RECIPES[self.recipe].overrides if self.recipe in RECIPES else ()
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
    overrides = [*preset.overrides, *RECIPES[recipe].overrides, *extra_overrides]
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
    learning = AgentConfig() if config_file is None else load_learning(Path(config_file))
    try:
        return apply_overrides(learning, overrides)
    except ConfigError as error:
        raise ExperimentError(str(error)) from error


def load_learning(path: Path) -> AgentConfig:
    """The learning configuration of a config file (a run's ``config.yaml`` or a scale's
    profile), without its ``sim`` section."""
    data = yaml.safe_load(path.read_text()) or {}
    data.pop("sim", None)
    try:
        return config_from_dict(data)
    except ConfigError as error:
        raise ExperimentError(f"{path}: {error}") from error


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


# ------------------------------------------------------------------------------ exploration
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


# ------------------------------------------------------------------------------ plan.json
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


def planned_from_folder(out: Path) -> ExperimentPlan:
    """The plan stored in ``out/plan.json`` (for ``--report-only``)."""
    path = out / PLAN_JSON
    if not path.is_file():
        raise ExperimentError(f"{out} has no {PLAN_JSON}: run the experiment first")
    data = json.loads(path.read_text())
    data["overrides"] = tuple(data["overrides"])
    data["runs"] = tuple(PlannedRun(**r) for r in data["runs"])
    return ExperimentPlan(**data)
