"""Trained policies people can run: export one robot's actor from a run as a policy package
(:mod:`fl_swarm_agent.policy_package`) with a model card, and the demo of the shipped one.

``fl-swarm export RUN --robot K|best --out DIR`` writes the package, then evaluates *the exported
actor* — every robot driving with it — on the ``test`` episodes of the protocol in force
(:mod:`.evaluation`: the training rooms, and the unseen arena ``solo`` and ``swarm``) and writes
``evaluation.json`` and ``MODEL_CARD.md`` beside it: recipe, seed, test success per layout and
mode, bytes the run spent per robot, and the commands that made it. ``--robot best`` chooses the
robot on ``validation`` (the run's ``evaluation-validation.json``), never on the episodes the card
reports.

``fl-swarm demo`` runs the shipped policy (``policies/`` in this package, or ``--policy DIR``) in
the unseen arena with every robot at once (``swarm``), writes a GIF and the trajectory picture,
and prints the success rate.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from fl_swarm_agent.config import apply_overrides
from fl_swarm_agent.ddpg import DDPGAgent, load_module_arrays
from fl_swarm_agent.networks import Actor
from fl_swarm_agent.policy_package import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    PolicyPackage,
    load_policy,
    save_policy,
)
from fl_swarm_bringup.evaluation import (
    DEFAULT_EPISODE_SET,
    DEFAULT_EPISODES,
    Mode,
    evaluate_policies,
    evaluation_json,
    final_policies,
)
from fl_swarm_bringup.run_config import CONFIG_YAML, LaunchError, load_run_config
from fl_swarm_sim.episode_sets import EpisodeSet
from fl_swarm_sim.layouts import UNSEEN_LAYOUT

MODEL_CARD = "MODEL_CARD.md"
CARD_JSON = "card.json"
SHIPPED_POLICY = "shipped"
"""``policies/<this>/`` in the package: what ``fl-swarm demo`` runs by default."""
MAX_PACKAGE_BYTES = 5_000_000
DEMO_EPISODES = 3
EVALUATION_MODES: tuple[Mode, ...] = ("solo", "swarm")
PolicyFunction = Callable[[NDArray[np.float32]], NDArray[np.float64]]


def shipped_policy_dir() -> Path:
    """Where the shipped policy lies (in the installed package, or the source tree)."""
    return Path(str(resources.files("fl_swarm_bringup") / "policies" / SHIPPED_POLICY))


def policy_function(package: PolicyPackage) -> PolicyFunction:
    """π(s) of the package's actor, exactly as :meth:`DDPGAgent.policy` computes it."""
    actor = Actor.from_config(package.learning.network)
    load_module_arrays("actor", actor, package.weights)
    actor.requires_grad_(False)

    def act(observation: NDArray[np.float32]) -> NDArray[np.float64]:
        with torch.no_grad():
            obs = torch.as_tensor(np.asarray(observation, dtype=np.float32)).unsqueeze(0)
            return np.asarray(actor(obs).squeeze(0).numpy(), dtype=np.float64)

    return act


def best_robot_on_validation(run_dir: Path) -> int:
    """The robot whose own policy succeeded most on the run's validation episodes."""
    learning, _ = load_run_config(run_dir / CONFIG_YAML)
    path = run_dir / evaluation_json(learning, None, "validation")
    if not path.is_file():
        raise LaunchError(
            f"--robot best chooses on validation episodes: run `fl-swarm evaluate {run_dir} "
            f"--set validation` first (no {path.name})"
        )
    layouts = json.loads(path.read_text())["layouts"]
    robots = range(learning.training.num_robots)
    score = {
        robot: float(np.mean([e["per_robot_success"][str(robot)] for e in layouts.values()]))
        for robot in robots
    }
    return max(robots, key=lambda robot: (score[robot], -robot))


def package_actor(run_dir: Path, robot: int | None, out: Path) -> tuple[int, int]:
    """Write the policy package ``out`` of ``robot``'s final actor (None: the best on
    validation); (the robot, the package's bytes)."""
    learning, sim_values = load_run_config(run_dir / CONFIG_YAML)
    robots = learning.training.num_robots
    chosen = best_robot_on_validation(run_dir) if robot is None else robot
    if not 0 <= chosen < robots:
        raise LaunchError(f"--robot must be in [0, {robots}), got {chosen}")
    agent = DDPGAgent(learning, robot_id=chosen)
    agent.load(str(final_policies(run_dir, robots)[chosen]), restore_global_rng=False)
    save_policy(out, learning, agent.get_actor_weights(), sim_values)
    size = sum(p.stat().st_size for p in (out / WEIGHTS_FILE, out / CONFIG_FILE))
    if size > MAX_PACKAGE_BYTES:
        raise LaunchError(f"the package is {size:,} B, more than {MAX_PACKAGE_BYTES:,} B")
    return chosen, size


def evaluate_package(
    package_dir: Path,
    out: Path,
    *,
    episodes: int,
    episode_set: EpisodeSet = DEFAULT_EPISODE_SET,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """The package's actor driven by every robot, in its training layout and the unseen arena
    (solo and swarm): :func:`evaluate_policies`' results, its files written into ``out``."""
    package = load_policy(package_dir)
    learning = package.learning
    return evaluate_policies(
        out,
        learning,
        package.sim,
        layouts=[package.sim.get("layout", "train_4x4"), UNSEEN_LAYOUT],
        episodes=episodes,
        episode_set=episode_set,
        modes=EVALUATION_MODES,
        max_steps=max_steps,
        actors=[policy_function(package)] * learning.training.num_robots,
    )


def export_policy(
    run_dir: Path,
    robot: int | None,
    out: Path,
    *,
    episodes: int = DEFAULT_EPISODES,
    max_steps: int | None = None,
    command: str = "",
    training_command: str | None = None,
) -> dict[str, Any]:
    """Write ``out`` (package, evaluation, model card) from ``robot``'s final actor (None: the
    best on validation); returns the card's facts. ``training_command``: what trained the run
    (None: :func:`_training_command` finds it)."""
    chosen, size = package_actor(run_dir, robot, out)
    learning, _ = load_run_config(run_dir / CONFIG_YAML)
    robots = learning.training.num_robots
    results = evaluate_package(out, out, episodes=episodes, max_steps=max_steps)
    (out / "evaluation.json").write_text(json.dumps(results, indent=2))
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    card = {
        "run": run_dir.name,
        "robot": chosen,
        "chosen_on": "validation" if robot is None else "given",
        "selection_command": (
            f"fl-swarm evaluate {run_dir} --set validation" if robot is None else None
        ),
        "seed": learning.seed,
        "strategy": learning.federated.strategy,
        "algorithm": learning.ddpg.algorithm,
        "robots": robots,
        "episodes": learning.training.episodes,
        "steps_per_episode": learning.training.steps_per_episode,
        "observation": {
            "history": learning.observation.history,
            "previous_action": learning.observation.previous_action,
            "inputs": learning.network.obs_dim,
        },
        "package_bytes": size,
        "budget_bytes_per_robot": learning.federated.budget_bytes,
        "bytes_per_robot": _bytes_per_robot(summary),
        "training_wall_time_s": summary.get("wall_time_s"),
        "test": {
            key: {k: entry[k] for k in ("success_rate", "collision_rate", "timeout_rate")}
            for key, entry in results["layouts"].items()
        },
        "episodes_per_robot": episodes,
        "time_limit_s": results["time_limit_s"],
        "training_command": training_command or _training_command(run_dir),
        "export_command": command,
    }
    (out / CARD_JSON).write_text(json.dumps(card, indent=2))
    (out / MODEL_CARD).write_text(model_card(card))
    return card


def _bytes_per_robot(summary: dict[str, Any]) -> float | None:
    """The most any robot sent and received in training (what the per-robot budget bounds)."""
    per_robot = summary.get("bytes_per_robot")  # {robot id: bytes}, as summary.json writes it
    return float(max(per_robot.values())) if isinstance(per_robot, dict) and per_robot else None


def _training_command(run_dir: Path) -> str:
    """The command that trained the run: the experiment's (its ``command.txt``, two levels up)
    and the run's own line of it, as ``fl-swarm experiment`` recorded them."""
    path = run_dir / "experiment_run.json"
    if path.is_file():
        argv = json.loads(path.read_text()).get("argv")
        if isinstance(argv, list):
            own = "fl-swarm " + shlex.join(str(a) for a in argv)
            experiment = run_dir.parent.parent / "command.txt"
            if experiment.is_file():
                first = experiment.read_text().splitlines()[0].split("#")[0].strip()
                return f"{first} (this run: {own})"
            return own
    # A run's resolved configuration (seed included) trains the same run again.
    return f"fl-swarm train --in-process --config {run_dir / CONFIG_YAML} --name {run_dir.name}"


def _percent(value: float) -> str:
    return "-" if value is None or math.isnan(value) else f"{100 * value:.0f} %"


def model_card(card: dict[str, Any]) -> str:
    """The model card's Markdown, from :func:`export_policy`'s facts only."""
    rows = "\n".join(
        f"| {key} | {_percent(v['success_rate'])} | {_percent(v['collision_rate'])} | "
        f"{_percent(v['timeout_rate'])} |"
        for key, v in card["test"].items()
    )
    spent = card["bytes_per_robot"]
    budget = card["budget_bytes_per_robot"]
    obs = card["observation"]
    chosen = (
        f"\n- **Robot chosen by**: `{card['selection_command']}` (the best robot's mean success "
        "over the run's validation evaluations)"
        if card.get("selection_command")
        else ""
    )
    return f"""# Policy card: {card["run"]}, robot {card["robot"]}

GENERATED by `fl-swarm export` from the files beside it (`card.json`, `evaluation.json`).

- **What**: the actor of robot {card["robot"]} (chosen: {card["chosen_on"]}) of a
  {card["strategy"].upper()} run with {card["algorithm"].upper()} learners, {card["robots"]}
  robots × {card["episodes"]} episodes ≤ {card["steps_per_episode"]} steps, seed {card["seed"]}.
- **Inputs**: {obs["inputs"]} (scan history {obs["history"]}, previous command
  {"yes" if obs["previous_action"] else "no"}); outputs [v m/s, ω rad/s].
- **Package**: {card["package_bytes"]:,} bytes (`actor.safetensors`, `policy.yaml`).
- **Communication**: {"-" if spent is None else f"{spent / 1e6:.1f} MB"} per robot spent in
  training, budget {"unlimited" if not budget else f"{budget / 1e6:.0f} MB"} per robot.
- **Trained by**: `{card["training_command"]}`{chosen}
- **Exported by**: `{card["export_command"]}`

## Test episodes (every robot driving this actor)

{card["episodes_per_robot"]} `test` episodes per robot and evaluation, {card["time_limit_s"]:g} s
limit; `solo` is one robot at a time in the unseen arena, `swarm` all of them at once.

| evaluation | success | collisions | timeouts |
|---|---|---|---|
{rows}
"""


def run_demo(
    policy_dir: Path,
    out: Path,
    *,
    episodes: int = DEMO_EPISODES,
    robots: int | None = None,
    record: bool = False,
) -> dict[str, Any]:
    """The package's actor on every robot at once in the unseen arena (``swarm``), ``test``
    episodes; writes the GIF and the trajectory picture into ``out`` and, with ``record``, the
    MCAP recording (``eval_eval_real_4x3-swarm.mcap``) and its first frame drawn from it."""
    package = load_policy(policy_dir)
    learning = package.learning
    if robots is not None:
        if robots < 1:
            raise LaunchError(f"--robots must be >= 1, got {robots}")
        learning = apply_overrides(learning, [f"training.num_robots={robots}"])
    count = learning.training.num_robots
    act = policy_function(package)
    results = evaluate_policies(
        out,
        learning,
        package.sim,
        layouts=[UNSEEN_LAYOUT],
        episodes=episodes,
        modes=("swarm",),
        animate=True,
        actors=[act] * count,
        record=record,
    )
    (out / "demo.json").write_text(json.dumps(results, indent=2))
    return results


def print_demo(results: dict[str, Any], out: Path, stream: Any = None) -> None:
    stream = stream or sys.stdout
    (entry,) = results["layouts"].values()
    print(
        f"fl-swarm demo: {entry['successes']} of {entry['episodes']} episodes reached the goal "
        f"({_percent(entry['success_rate'])}; collisions {_percent(entry['collision_rate'])}, "
        f"timeouts {_percent(entry['timeout_rate'])}) in the unseen arena, "
        f"{len(entry['per_robot_success'])} robots at once",
        file=stream,
    )
    print(f"fl-swarm demo: animation {out / entry['animation']}", file=stream)
    print(f"fl-swarm demo: trajectories {out / entry['picture']}", file=stream)
    if "recording" in entry:
        print(
            f"fl-swarm demo: recording {out / entry['recording']} (Foxglove, ros2 bag play)",
            file=stream,
        )


def export_command(argv: Sequence[str]) -> str:
    return "fl-swarm " + shlex.join(argv)
