"""A run's configuration: the learning tree, the simulator's parameters and the run directory.

Read from a YAML file (the learning tree at the top, an optional ``sim:`` section), the
command line's shortcuts and ``--set`` overrides; written to ``<run>/config.yaml``.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

from fl_swarm_agent.config import AgentConfig, ConfigError, apply_overrides, from_dict, to_dict
from fl_swarm_bringup.run_lock import LOCK_FILE
from fl_swarm_sim.node_config import ConfigError as SimConfigError
from fl_swarm_sim.node_config import SimNodeConfig

DEFAULT_RUNS_DIR = Path("runs")
CONFIG_YAML = "config.yaml"


class LaunchError(RuntimeError):
    """The run cannot start or did not finish; the message says why and where to look."""


# ------------------------------------------------------------------------------ configuration
@dataclasses.dataclass
class RunConfig:
    """Everything a run needs: the learning tree, the simulator's parameters, the run's name."""

    learning: AgentConfig
    sim: SimNodeConfig
    run_dir: Path

    def to_yaml(self) -> str:
        data = to_dict(self.learning)
        data["sim"] = dataclasses.asdict(self.sim)
        return str(yaml.safe_dump(data, sort_keys=False))


def load_run_config(path: Path | None) -> tuple[AgentConfig, dict[str, Any]]:
    """A YAML file with the learning tree at the top and an optional ``sim:`` section."""
    if path is None:
        return AgentConfig(), {}
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise LaunchError(f"{path}: expected a mapping at the top level")
    sim = data.pop("sim", {}) or {}
    try:
        return from_dict(data), dict(sim)
    except ConfigError as error:
        raise LaunchError(f"{path}: {error}") from error


def resolve_config(
    args: argparse.Namespace, base: tuple[AgentConfig, dict[str, Any]] | None = None
) -> RunConfig:
    """Config file (or ``base``: a learning tree and sim values), then the command-line
    shortcuts, then ``--set`` overrides, validated."""
    learning, sim_values = base if base is not None else load_run_config(args.config)
    shortcuts = {
        "federated.strategy": args.strategy,
        "training.num_robots": args.robots,
        "training.episodes": args.episodes,
        "training.steps_per_episode": args.steps,
        "seed": args.seed,
        "federated.soft_update_tau": args.tau,
        "federated.sync_period": args.sync_period,
        "federated.encoding": args.encoding,
        "federated.budget_bytes": None if args.budget_mb is None else int(args.budget_mb * 1e6),
    }
    overrides = [f"{key}={value}" for key, value in shortcuts.items() if value is not None]
    overrides += args.set or []
    learning, sim = configure(learning, sim_values, overrides, layout=args.layout)
    name = args.name or (
        f"{datetime.now():%Y%m%d-%H%M%S}-{learning.federated.strategy}-s{learning.seed}"
    )
    return RunConfig(learning=learning, sim=sim, run_dir=Path(args.runs_dir) / name)


def configure(
    learning: AgentConfig,
    sim_values: Mapping[str, Any],
    overrides: Sequence[str] = (),
    *,
    layout: str | None = None,
) -> tuple[AgentConfig, SimNodeConfig]:
    """A learning tree and sim values with ``key=value`` overrides (``sim.<name>=…`` for the
    simulator) applied, validated, and the facts both sides share made one: the learning
    tree's robots, seed and control rate, episodes left to the agents. What every run, the
    gymnasium and PettingZoo environments included, is configured by."""
    sim_values = dict(sim_values)
    learning_overrides = []
    for item in overrides:
        key, _, value = item.partition("=")
        if key.startswith("sim."):
            sim_values[key.removeprefix("sim.")] = yaml.safe_load(value)
        else:
            learning_overrides.append(item)
    try:
        learning = apply_overrides(learning, learning_overrides)
    except ConfigError as error:
        raise LaunchError(str(error)) from error
    if learning.federated.min_participants > learning.training.num_robots:
        learning = apply_overrides(
            learning, [f"federated.min_participants={learning.training.num_robots}"]
        )
    if layout:
        sim_values["layout"] = layout
    sim_values.update(
        num_robots=learning.training.num_robots,
        seed=learning.seed,
        control_rate_hz=1.0 / learning.training.control_period,
        max_episode_steps=0,  # episodes are the agents' business
        mode="lockstep",
    )
    try:
        sim = SimNodeConfig.from_values(sim_values)
    except (SimConfigError, TypeError) as error:
        raise LaunchError(f"sim: {error}") from error
    return learning, sim


def config_differences(saved: RunConfig, new: RunConfig) -> list[str]:
    """``key: saved -> new`` for every learning or sim setting in which ``new`` differs."""
    before, after = _flat(yaml.safe_load(saved.to_yaml())), _flat(yaml.safe_load(new.to_yaml()))
    return [
        f"{key}: {before.get(key, '(unset)')!r} -> {after.get(key, '(unset)')!r}"
        for key in sorted(before.keys() | after.keys())
        if before.get(key) != after.get(key)
    ]


def _flat(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def resolve_resumed_config(args: argparse.Namespace) -> RunConfig:
    """The configuration of ``--resume --name NAME``: the run's saved ``config.yaml``.

    Options given with ``--resume`` apply on top of it (or ``--config`` replaces it) but must
    not change anything: the checkpoints were learnt with the saved settings, and resuming them
    under others would mix two experiments in one run directory. A LaunchError names every
    setting that differs.
    """
    if not args.name:
        raise LaunchError("--resume continues the run named by --name; give its --name")
    run_dir = Path(args.runs_dir) / args.name
    saved_path = run_dir / CONFIG_YAML
    if not saved_path.is_file():
        raise LaunchError(f"--resume: {saved_path} not found; is {run_dir} a run directory?")
    learning, sim_values = load_run_config(saved_path)
    try:
        saved_sim = SimNodeConfig.from_values(sim_values)
    except (SimConfigError, TypeError) as error:
        raise LaunchError(f"{saved_path}: sim: {error}") from error
    saved = RunConfig(learning=learning, sim=saved_sim, run_dir=run_dir)
    run = resolve_config(args, base=None if args.config else (learning, sim_values))
    differences = config_differences(saved, run)
    if differences:
        raise LaunchError(
            f"--resume: the options differ from the run's saved {saved_path}:\n  "
            + "\n  ".join(differences)
            + "\na resumed run keeps the configuration it was trained with; drop these options "
            "or start a new run (another --name)"
        )
    return run


def prepare_run_dir(run: RunConfig, *, resume: bool) -> None:
    """Create the run directory and write its ``config.yaml``; a resumed run keeps its own
    (:func:`resolve_resumed_config` made sure ``run`` equals it)."""
    if (
        run.run_dir.exists()
        and not resume
        and any(path.name != LOCK_FILE for path in run.run_dir.iterdir())
    ):
        raise LaunchError(f"{run.run_dir} exists and is not empty: pick --name or use --resume")
    run.run_dir.mkdir(parents=True, exist_ok=True)
    if not (resume and (run.run_dir / CONFIG_YAML).is_file()):
        (run.run_dir / CONFIG_YAML).write_text(run.to_yaml())
