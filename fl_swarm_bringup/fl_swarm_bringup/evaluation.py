"""Evaluation of a trained run: every robot's final policy, no exploration, no learning.

In a layout with an arena per robot (the training layout) the robots run together, each in its
own arena. In a layout they would have to share (the unseen 4 × 3 m evaluation arena, like the
paper's real-robot test with one robot) each robot's policy runs alone, so one robot's mistakes
do not count against another. The paper's metrics: success rate ρ_s (goal reached without
collision within the time limit) and completion time t_comp (mean time of the successes).
On request (``fl-swarm evaluate RUN --animate``) each layout's first evaluation episode is also
drawn as a GIF: every robot's first episode when they run together, robot 0's when alone.
``--steps N`` evaluates with a time limit other than the training episodes' (e.g. the paper's
1024 steps for a run trained on shorter episodes); its files carry a ``-steps<N>`` suffix so the
run's own ``evaluation.json`` is never replaced.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.metrics import EvaluationEpisode, completion_time, success_rate
from fl_swarm_agent.run_artifacts import RobotRunFiles
from fl_swarm_agent.run_log import CsvLog, EpisodeRecord
from fl_swarm_bringup.in_process import InProcessSwarm
from fl_swarm_bringup.plots import plot_trajectories
from fl_swarm_bringup.render import EpisodeRecorder
from fl_swarm_bringup.reports import EVALUATION_JSON, time_limit_evaluation_json, time_limit_suffix
from fl_swarm_bringup.run_config import CONFIG_YAML, LaunchError, load_run_config
from fl_swarm_sim.arena import Arena, Observation
from fl_swarm_sim.layouts import UNSEEN_LAYOUT, load_layout
from fl_swarm_sim.node_config import SimNodeConfig

STALL_RADIUS_M = 0.1
"""A timed-out episode that ended within this distance of its start is a stall: the robot stood
(or turned on the spot) the whole time limit rather than wandering."""

MAX_ANIMATION_FRAMES = 100
"""An animation shows every k-th step so that it has at most this many frames (~5 s of drawing
and ~1-2 MB per 100 frames)."""


@dataclasses.dataclass(frozen=True)
class EvaluationPath:
    """Where one evaluation episode started, was going and ended (the robot's arena frame), so
    failures can be told apart by place without running the evaluation again."""

    robot_id: int
    episode: int
    outcome: str
    start_x: float
    start_y: float
    goal_x: float
    goal_y: float
    end_x: float
    end_y: float
    path_m: float
    """Length of the driven path [m]."""


def evaluation_paths(
    records: list[EpisodeRecord],
    trajectories: dict[int, list[list[tuple[float, float]]]],
    goals: dict[int, list[tuple[float, float]]],
) -> list[EvaluationPath]:
    """One :class:`EvaluationPath` per episode that has a trajectory and a goal (a robot's
    k-th trajectory and goal are its k-th episode's)."""
    paths: list[EvaluationPath] = []
    for robot, robot_paths in sorted(trajectories.items()):
        mine = sorted((r for r in records if r.robot_id == robot), key=lambda r: r.episode)
        for record, path, goal in zip(mine, robot_paths, goals.get(robot, []), strict=False):
            length = sum(math.dist(a, b) for a, b in itertools.pairwise(path))
            paths.append(
                EvaluationPath(
                    robot, record.episode, record.outcome, *path[0], *goal, *path[-1], length
                )
            )
    return paths


class FirstEpisodeAnimation:
    """Records every robot's first episode; a robot whose first episode is over stands where it
    ended until the others' are over too."""

    def __init__(self, arena: Arena) -> None:
        self.recorder = EpisodeRecorder.for_arena(arena)
        self.finished = False

    def __call__(self, obs: Observation) -> None:
        if self.finished:
            return
        later = obs.episode_ids > 0
        self.finished = bool(later.all())
        if not self.finished:
            self.recorder.record(obs, hold=later)

    def save(self, path: Path) -> Path:
        every = math.ceil(len(self.recorder.poses) / MAX_ANIMATION_FRAMES)
        return self.recorder.save_gif(path, every=every)


def final_policies(run_dir: Path, num_robots: int) -> list[Path]:
    policies = []
    for robot in range(num_robots):
        files = RobotRunFiles(run_dir, robot, tensorboard=False)
        latest = files.latest_checkpoint()
        files.close()
        if latest is None:
            raise FileNotFoundError(f"robot {robot} of {run_dir} has no checkpoint to evaluate")
        policies.append(latest)
    return policies


def evaluation_suffix(learning: AgentConfig, max_steps: int | None) -> str:
    """File-name suffix of an evaluation with another time limit than training's ('' if none)."""
    if max_steps is None or max_steps == learning.training.steps_per_episode:
        return ""
    return time_limit_suffix(max_steps)


def evaluation_json(learning: AgentConfig, max_steps: int | None) -> str:
    """Where an evaluation's results go: ``evaluation.json`` under the training episodes' limit,
    else ``evaluation-steps<N>.json``."""
    if evaluation_suffix(learning, max_steps) and max_steps is not None:
        return time_limit_evaluation_json(max_steps)
    return EVALUATION_JSON


def stalled_share(
    records: list[EpisodeRecord], trajectories: dict[int, list[list[tuple[float, float]]]]
) -> float:
    """Share of episodes that timed out within :data:`STALL_RADIUS_M` of their start (a robot's
    k-th trajectory is its k-th episode)."""
    stalled = 0
    for robot, paths in trajectories.items():
        mine = sorted((r for r in records if r.robot_id == robot), key=lambda r: r.episode)
        for record, path in zip(mine, paths, strict=False):
            start, end = path[0], path[-1]
            if record.outcome == "timeout" and math.dist(start, end) < STALL_RADIUS_M:
                stalled += 1
    return stalled / max(1, len(records))


def evaluation_episodes(records: list[EpisodeRecord]) -> list[EvaluationEpisode]:
    return [
        EvaluationEpisode(
            reached_goal=r.outcome == "goal",
            collided=r.outcome == "collision",
            time_s=r.sim_time_s,
            timed_out=r.outcome == "timeout",
        )
        for r in records
    ]


def evaluate_policies(
    run_dir: Path,
    learning: AgentConfig,
    sim_values: dict[str, Any],
    *,
    layouts: list[str],
    episodes: int,
    animate: bool = False,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes per robot and layout; write each layout's trajectory
    picture and episodes (``eval_<layout>.png`` / ``.csv``) and, with ``animate``, a GIF of its
    first episode (``eval_<layout>.gif``). Episodes end after ``max_steps`` control steps
    (default: the run's training episode length)."""
    num_robots = learning.training.num_robots
    policies = final_policies(run_dir, num_robots)
    steps = learning.training.steps_per_episode if max_steps is None else max_steps
    if steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {steps}")
    suffix = evaluation_suffix(learning, max_steps)
    started = time.monotonic()
    out: dict[str, Any] = {
        "episodes_per_robot": episodes,
        "max_steps": steps,
        "time_limit_s": steps * learning.training.control_period,
        "layouts": {},
    }
    for layout_name in layouts:
        layout = load_layout(layout_name)
        together = len(layout.arenas) >= num_robots
        groups = [list(range(num_robots))] if together else [[robot] for robot in range(num_robots)]
        records: list[EpisodeRecord] = []
        trajectories: dict[int, list[list[tuple[float, float]]]] = {}
        goals: dict[int, list[tuple[float, float]]] = {}
        animation: FirstEpisodeAnimation | None = None
        for group in groups:
            config = apply_overrides(
                learning,
                [
                    f"training.num_robots={len(group)}",
                    f"training.episodes={episodes}",
                    f"training.steps_per_episode={steps}",
                ],
            )
            sim = SimNodeConfig.from_values(
                {
                    **sim_values,
                    "num_robots": len(group),
                    "layout": layout_name,
                    "seed": learning.seed + 10_000,  # starts and goals no robot trained on
                    "max_episode_steps": 0,
                }
            )
            swarm = InProcessSwarm(
                config,
                sim.to_arena_config(),
                mode="eval",
                policies=[policies[robot] for robot in group],
                record_trajectories=True,
            )
            if animate and animation is None:
                animation = swarm.on_observation = FirstEpisodeAnimation(swarm.arena)
            result = swarm.run()
            print(  # evaluation runs for minutes with long limits: say how far it is
                f"fl-swarm: evaluated {layout_name}, robot{'s' * (len(group) > 1)} "
                f"{' '.join(map(str, group))}: {len(result.episodes)} episodes, "
                f"{time.monotonic() - started:.0f} s",
                file=sys.stderr,
                flush=True,
            )
            for local, robot in enumerate(group):
                mine = [r for r in result.episodes if r.robot_id == local]
                records += [dataclasses.replace(r, robot_id=robot) for r in mine]
                assert swarm.trajectories is not None
                trajectories[robot] = [t for t in swarm.trajectories[local] if t]
                goals[robot] = swarm.episode_goals[local][: len(trajectories[robot])]
        episodes_csv = run_dir / f"eval_{layout.name}{suffix}.csv"
        episodes_csv.unlink(missing_ok=True)  # a re-evaluation replaces it; CsvLog appends
        with CsvLog(episodes_csv, EpisodeRecord) as log:  # every episode, for later analysis
            for record in sorted(records, key=lambda r: (r.robot_id, r.episode)):
                log.write(record)
        paths_csv = run_dir / f"eval_{layout.name}{suffix}_paths.csv"
        paths_csv.unlink(missing_ok=True)
        with CsvLog(paths_csv, EvaluationPath) as path_log:
            for path in evaluation_paths(records, trajectories, goals):
                path_log.write(path)
        evaluation = evaluation_episodes(records)
        outcomes = {
            robot: [
                r.outcome for r in sorted(records, key=lambda r: r.episode) if r.robot_id == robot
            ]
            for robot in trajectories
        }
        picture = plot_trajectories(
            layout,
            trajectories,
            run_dir / f"eval_{layout.name}{suffix}.png",
            title=f"{run_dir.name}: {layout.name}" + (f", {steps} steps" if suffix else ""),
            together=together,
            outcomes=outcomes,
            goals=goals,
        )
        rate = success_rate(evaluation)
        out["layouts"][layout.name] = {
            "episodes": len(evaluation),
            "success_rate": rate,
            "completion_time_s": completion_time(evaluation),
            "collision_rate": sum(e.collided for e in evaluation) / max(1, len(evaluation)),
            "timeout_rate": sum(e.timed_out for e in evaluation) / max(1, len(evaluation)),
            "stalled_rate": stalled_share(records, trajectories),
            "per_robot_success": {
                str(robot): success_rate(
                    evaluation_episodes([r for r in records if r.robot_id == robot])
                )
                for robot in range(num_robots)
            },
            "robots_together": together,
            "picture": picture.name,
            "episodes_csv": episodes_csv.name,
            "paths_csv": paths_csv.name,
        }
        if animation is not None:
            gif = animation.save(run_dir / f"eval_{layout.name}{suffix}.gif")
            out["layouts"][layout.name]["animation"] = gif.name
        if math.isnan(rate):
            raise RuntimeError(f"no evaluation episode finished in {layout.name}")
    return out


def evaluate_run(
    run_dir: Path,
    *,
    episodes: int = 20,
    layouts: Sequence[str] | None = None,
    animate: bool = False,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Evaluation episodes of every robot's final policy; success rate and completion time.
    Written to ``evaluation.json``, or ``evaluation-steps<N>.json`` with another time limit."""
    if max_steps is not None and max_steps < 1:
        raise LaunchError(f"--steps must be >= 1, got {max_steps}")
    learning, sim_values = load_run_config(run_dir / CONFIG_YAML)
    train_layout = sim_values.get("layout", SimNodeConfig().layout)
    layouts = list(layouts or [train_layout, UNSEEN_LAYOUT])
    results = evaluate_policies(
        run_dir,
        learning,
        sim_values,
        layouts=layouts,
        episodes=episodes,
        animate=animate,
        max_steps=max_steps,
    )
    name = evaluation_json(learning, max_steps)
    results["file"] = name
    (run_dir / name).write_text(json.dumps(results, indent=2))
    return results
