"""Evaluation of a trained run: every robot's final policy, no exploration, no learning.

**The protocol** (one definition, used by ``fl-swarm evaluate``, ``--evaluate``, the experiment
and the benchmarks):

- Episodes come from a held-out episode set (:mod:`fl_swarm_sim.episode_sets`): ``test`` by
  default, the one results are reported on; ``validation`` for anything that chooses (recipes,
  checkpoints, hyper-parameters), whose files carry ``-validation`` so the two never mix. Neither
  depends on the run's seed: every run is measured on the same episodes, none of them trained on.
- A layout with several arenas (the training rooms) is run in mode ``rooms``: each robot in its
  own room with its own episodes, the robots together. With more robots than rooms (8 robots
  trained two to a room) they run in worlds of one robot per room, robots 0-3 then 4-7, each
  robot with the room and the episodes it has in the whole swarm's world: robots 0-3 meet
  exactly the episodes a 4-robot run's do.
- A layout they would have to share (the unseen 4 × 3 m arena) is run in two modes:
  ``solo``, one robot at a time (the paper's real-robot test), each robot with its own distinct
  episodes; and ``swarm``, every robot in the arena at once, each with its own goal, where a
  robot–robot contact ends the mover's episode as a collision. In ``swarm`` a robot that has run
  all its episodes stands where it stopped, an obstacle to the others, and a start is drawn clear
  of the robots there, so its episodes depend on where the others are: reproducible for a run,
  not identical between policies (``rooms`` and ``solo`` episodes are).
- Per evaluation: the paper's success rate ρ_s (goal reached without collision within the time
  limit) with its 95 % Wilson interval, completion time t_comp (mean time of the successes),
  collisions, timeouts and stalls. Across seeds the experiment's report gives mean ± std, median
  and the worst seed.

On request (``--animate``) each evaluation's first episode is drawn as a GIF: every robot's first
episode when they run together, robot 0's when alone. ``--steps N`` evaluates with a time limit
other than the training episodes' (e.g. the paper's 1024 steps for a run trained on shorter
episodes); its files carry a ``-steps<N>`` suffix so the run's own ``evaluation.json`` is never
replaced.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.metrics import (
    EvaluationEpisode,
    completion_time,
    success_rate,
    wilson_interval,
)
from fl_swarm_agent.robot import Actor
from fl_swarm_agent.run_artifacts import RobotRunFiles
from fl_swarm_agent.run_log import CsvLog, EpisodeRecord
from fl_swarm_bringup.in_process import InProcessSwarm
from fl_swarm_bringup.plots import plot_trajectories
from fl_swarm_bringup.recording import EvaluationRecorder, first_frame, read_recording
from fl_swarm_bringup.render import EpisodeRecorder
from fl_swarm_bringup.reports import time_limit_suffix
from fl_swarm_bringup.run_config import CONFIG_YAML, LaunchError, load_run_config
from fl_swarm_sim.arena import Arena, Observation
from fl_swarm_sim.episode_sets import HELD_OUT_SETS, EpisodeSet, held_out_seed
from fl_swarm_sim.layouts import UNSEEN_LAYOUT, Layout, load_layout
from fl_swarm_sim.node_config import SimNodeConfig

PROTOCOL = 2
"""The evaluation protocol of this module (1: episodes at the training seed + 10 000, the unseen
arena only one robot at a time; results of it are marked "old protocol")."""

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


Mode = Literal["rooms", "solo", "swarm"]
UNSEEN_MODES: tuple[Mode, ...] = ("solo", "swarm")
"""How a layout the robots would share is evaluated (both by default)."""
DEFAULT_EPISODE_SET: EpisodeSet = "test"
DEFAULT_EPISODES = 50
"""Per robot and evaluation: enough distinct episodes for a ±14 pp Wilson interval at worst."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One evaluation of a run: a layout in a mode, its robots' worlds and their seeds."""

    layout: str
    mode: Mode
    groups: tuple[tuple[int, ...], ...]
    """The robots of each world, run one world after the other."""
    seeds: tuple[tuple[int, ...], ...]
    """Each world's arena seed (:func:`~fl_swarm_sim.episode_sets.held_out_seed`)."""

    @property
    def key(self) -> str:
        """Its name in ``evaluation.json`` and in its files: the layout, plus the mode where the
        layout is shared (``eval_real_4x3-solo``)."""
        return self.layout if self.mode == "rooms" else f"{self.layout}-{self.mode}"

    @property
    def together(self) -> bool:
        return self.mode != "solo"

    def first_robot_id(self, group: tuple[int, ...]) -> int:
        """The swarm id of a world's robot 0: in ``rooms`` it decides the robots' rooms and
        episodes (the whole swarm's world's); a solo world is its robot's own (id 0, its seed)."""
        return group[0] if self.mode == "rooms" else 0


def evaluation_entry(results: Mapping[str, Any], mode: Mode) -> tuple[str, dict[str, Any]] | None:
    """The (key, entry) of ``results`` (an ``evaluation.json``) evaluated in ``mode``; None if it
    has none. Evaluations of the old protocol (no ``mode``) had ``rooms`` and ``solo`` only."""
    for key, entry in results.get("layouts", {}).items():
        old_mode = "solo" if key == UNSEEN_LAYOUT else "rooms"
        if entry.get("mode", old_mode) == mode:
            return key, entry
    return None


def room_per_robot(layout: Layout, num_robots: int) -> bool:
    """Each of ``num_robots`` robots is evaluated in a room of its own (mode ``rooms``): the
    layout has an arena per robot, or several arenas, given out one robot per room in each
    world; else the robots would share its arena (``solo`` and ``swarm``)."""
    return len(layout.arenas) > 1 or num_robots <= 1


def plan_evaluations(
    layout_names: Sequence[str],
    num_robots: int,
    episode_set: EpisodeSet,
    modes: Sequence[Mode] = UNSEEN_MODES,
) -> list[Evaluation]:
    """The evaluations of ``num_robots`` robots in each layout: ``rooms`` where it has an arena
    per robot, else each of ``modes``."""
    if not modes or not set(modes) <= set(UNSEEN_MODES):
        raise LaunchError(f"modes must be some of {UNSEEN_MODES}, got {list(modes)}")
    everyone = tuple(range(num_robots))
    plans: list[Evaluation] = []
    for name in layout_names:
        layout = load_layout(name)
        if room_per_robot(layout, num_robots):
            rooms = len(layout.arenas)
            worlds = tuple(everyone[first : first + rooms] for first in range(0, num_robots, rooms))
            seed = held_out_seed(episode_set, name)  # the whole swarm's world: one seed
            plans.append(Evaluation(layout.name, "rooms", worlds, (seed,) * len(worlds)))
            continue
        for mode in modes:
            groups: tuple[tuple[int, ...], ...]
            if mode == "solo":
                groups = tuple((robot,) for robot in everyone)
                seeds = tuple(held_out_seed(episode_set, name, robot) for robot in everyone)
            else:
                groups, seeds = (everyone,), (held_out_seed(episode_set, name),)
            plans.append(Evaluation(layout.name, mode, groups, seeds))
    return plans


def evaluation_suffix(
    learning: AgentConfig, max_steps: int | None, episode_set: EpisodeSet = DEFAULT_EPISODE_SET
) -> str:
    """File-name suffix of an evaluation on ``validation`` episodes (``-validation``) and/or with
    another time limit than training's (``-steps<N>``); '' for the reported evaluation."""
    suffix = "" if episode_set == DEFAULT_EPISODE_SET else f"-{episode_set}"
    if max_steps is not None and max_steps != learning.training.steps_per_episode:
        suffix += time_limit_suffix(max_steps)
    return suffix


def evaluation_json(
    learning: AgentConfig, max_steps: int | None, episode_set: EpisodeSet = DEFAULT_EPISODE_SET
) -> str:
    """Where an evaluation's results go: ``evaluation.json`` for ``test`` episodes under the
    training episodes' limit, else e.g. ``evaluation-validation.json`` or
    ``evaluation-steps1024.json``."""
    return f"evaluation{evaluation_suffix(learning, max_steps, episode_set)}.json"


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


def distinct_episodes(paths: Sequence[EvaluationPath]) -> int:
    """How many of the episodes differ in start or goal (to the millimetre)."""
    return len(
        {
            (p.robot_id, *(round(v, 3) for v in (p.start_x, p.start_y, p.goal_x, p.goal_y)))
            for p in paths
        }
    )


def evaluation_results(
    records: list[EpisodeRecord],
    trajectories: dict[int, list[list[tuple[float, float]]]],
    paths: Sequence[EvaluationPath],
    num_robots: int,
) -> dict[str, Any]:
    """The numbers of one evaluation: rates, the Wilson interval of the success rate, per robot."""
    evaluation = evaluation_episodes(records)
    successes = sum(e.success for e in evaluation)
    low, high = wilson_interval(successes, len(evaluation))
    return {
        "episodes": len(evaluation),
        "distinct_episodes": distinct_episodes(paths),
        "successes": successes,
        "success_rate": success_rate(evaluation),
        "success_interval_95": [low, high],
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
    }


def _each(callbacks: Sequence[Callable[[Observation], None]]) -> Callable[[Observation], None]:
    def call(obs: Observation) -> None:
        for callback in callbacks:
            callback(obs)

    return call


def _finish_recording(recorder: EvaluationRecorder, picture: Path) -> dict[str, Any]:
    """Close a recording, read it back whole and draw its first instant from the file."""
    path = recorder.close()
    recording = read_recording(path)
    first_frame(path).save_png(picture)
    size = path.stat().st_size
    print(
        f"fl-swarm: recorded {path} ({sum(recording.counts.values()):,} messages, "
        f"{size / 1e6:.1f} MB); its first instant drawn from the file: {picture.name}",
        file=sys.stderr,
        flush=True,
    )
    return {"recording": path.name, "recording_bytes": size, "recording_picture": picture.name}


def evaluate_policies(
    run_dir: Path,
    learning: AgentConfig,
    sim_values: dict[str, Any],
    *,
    layouts: list[str],
    episodes: int,
    episode_set: EpisodeSet = DEFAULT_EPISODE_SET,
    modes: Sequence[Mode] = UNSEEN_MODES,
    animate: bool = False,
    max_steps: int | None = None,
    actors: Sequence[Actor] | None = None,
    record: bool = False,
    record_episodes: int | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of ``episode_set`` per robot and evaluation (see
    :func:`plan_evaluations`); write each one's trajectory picture and episodes
    (``eval_<key>.png`` / ``.csv`` / ``_paths.csv``) and, with ``animate``, a GIF of its first
    episode (``eval_<key>.gif``). Episodes end after ``max_steps`` control steps (default: the
    run's training episode length). ``actors``: one outside policy per robot (another
    library's agent) instead of the run's checkpoints; ``run_dir`` then only receives files.
    ``record``: also an MCAP recording of each (``eval_<key>.mcap``, the first
    ``record_episodes`` episodes of every robot, default all; see :mod:`.recording`) and a
    picture of its first instant drawn from the file read back (``eval_<key>_mcap.png``)."""
    if episode_set not in HELD_OUT_SETS:
        raise LaunchError(
            f"evaluation uses a held-out episode set {HELD_OUT_SETS}, not {episode_set!r}"
        )
    if episodes < 1:
        raise LaunchError(f"episodes must be >= 1, got {episodes}")
    num_robots = learning.training.num_robots
    if actors is not None and len(actors) != num_robots:
        raise ValueError(f"{len(actors)} actors for {num_robots} robots")
    policies = final_policies(run_dir, num_robots) if actors is None else None
    run_dir.mkdir(parents=True, exist_ok=True)  # an outside agent's evaluation may start one
    steps = learning.training.steps_per_episode if max_steps is None else max_steps
    if steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {steps}")
    suffix = evaluation_suffix(learning, max_steps, episode_set)
    started = time.monotonic()
    out: dict[str, Any] = {
        "protocol": PROTOCOL,
        "episode_set": episode_set,
        "chooses": episode_set == "validation",
        "episodes_per_robot": episodes,
        "max_steps": steps,
        "time_limit_s": steps * learning.training.control_period,
        "layouts": {},
    }
    for plan in plan_evaluations(layouts, num_robots, episode_set, modes):
        records: list[EpisodeRecord] = []
        trajectories: dict[int, list[list[tuple[float, float]]]] = {}
        goals: dict[int, list[tuple[float, float]]] = {}
        animation: FirstEpisodeAnimation | None = None
        recorder = (
            EvaluationRecorder(
                run_dir / f"eval_{plan.key}{suffix}.mcap",
                load_layout(plan.layout),
                {
                    "run": run_dir.name,
                    "evaluation": plan.key,
                    "mode": plan.mode,
                    "episode_set": episode_set,
                    "episodes_per_robot": episodes,
                    "max_steps": steps,
                },
                max_episodes=record_episodes,
            )
            if record
            else None
        )
        for group, seed in zip(plan.groups, plan.seeds, strict=True):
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
                    "layout": plan.layout,
                    "max_episode_steps": 0,
                }
            )
            swarm = InProcessSwarm(
                config,
                dataclasses.replace(
                    sim.to_arena_config(), seed=seed, first_robot_id=plan.first_robot_id(group)
                ),
                mode="eval",
                policies=None if policies is None else [policies[robot] for robot in group],
                actors=None if actors is None else [actors[robot] for robot in group],
                record_trajectories=True,
            )
            watchers: list[Callable[[Observation], None]] = []
            if animate and animation is None:
                animation = FirstEpisodeAnimation(swarm.arena)
                watchers.append(animation)
            if recorder is not None:
                recorder.begin(swarm.arena, group)
                watchers.append(recorder.observation)
                swarm.on_commands = recorder.commands
                swarm.on_episode = recorder.episode
            if watchers:
                swarm.on_observation = _each(watchers)
            result = swarm.run()
            print(  # evaluation runs for minutes with long limits: say how far it is
                f"fl-swarm: evaluated {plan.key} ({episode_set} episodes), "
                f"robot{'s' * (len(group) > 1)} {' '.join(map(str, group))}: "
                f"{len(result.episodes)} episodes, {time.monotonic() - started:.0f} s",
                file=sys.stderr,
                flush=True,
            )
            for local, robot in enumerate(group):
                mine = [r for r in result.episodes if r.robot_id == local]
                records += [dataclasses.replace(r, robot_id=robot) for r in mine]
                assert swarm.trajectories is not None
                trajectories[robot] = [t for t in swarm.trajectories[local] if t]
                goals[robot] = swarm.episode_goals[local][: len(trajectories[robot])]
        records.sort(key=lambda r: (r.robot_id, r.episode))
        episodes_csv = run_dir / f"eval_{plan.key}{suffix}.csv"
        episodes_csv.unlink(missing_ok=True)  # a re-evaluation replaces it; CsvLog appends
        with CsvLog(episodes_csv, EpisodeRecord) as log:  # every episode, for later analysis
            for finished in records:
                log.write(finished)
        paths = evaluation_paths(records, trajectories, goals)
        paths_csv = run_dir / f"eval_{plan.key}{suffix}_paths.csv"
        paths_csv.unlink(missing_ok=True)
        with CsvLog(paths_csv, EvaluationPath) as path_log:
            for path in paths:
                path_log.write(path)
        outcomes = {
            robot: [r.outcome for r in records if r.robot_id == robot] for robot in trajectories
        }
        picture = plot_trajectories(
            load_layout(plan.layout),
            trajectories,
            run_dir / f"eval_{plan.key}{suffix}.png",
            title=f"{run_dir.name}: {plan.key}, {episode_set} episodes"
            + (f", {steps} steps" if max_steps is not None else ""),
            together=plan.together,
            outcomes=outcomes,
            goals=goals,
        )
        entry = out["layouts"][plan.key] = {
            "layout": plan.layout,
            "mode": plan.mode,
            "episode_set": episode_set,
            **evaluation_results(records, trajectories, paths, num_robots),
            "robots_together": plan.together,
            "picture": picture.name,
            "episodes_csv": episodes_csv.name,
            "paths_csv": paths_csv.name,
        }
        if animation is not None:
            entry["animation"] = animation.save(run_dir / f"eval_{plan.key}{suffix}.gif").name
        if recorder is not None:
            entry.update(_finish_recording(recorder, run_dir / f"eval_{plan.key}{suffix}_mcap.png"))
        if math.isnan(entry["success_rate"]):
            raise RuntimeError(f"no evaluation episode finished in {plan.key}")
    return out


def evaluate_run(
    run_dir: Path,
    *,
    episodes: int = DEFAULT_EPISODES,
    layouts: Sequence[str] | None = None,
    episode_set: EpisodeSet = DEFAULT_EPISODE_SET,
    modes: Sequence[Mode] = UNSEEN_MODES,
    animate: bool = False,
    max_steps: int | None = None,
    record: bool = False,
    record_episodes: int | None = None,
) -> dict[str, Any]:
    """Evaluation episodes of every robot's final policy (see the module's protocol). Written to
    ``evaluation.json`` (``test`` episodes, the training time limit), or with the suffix of
    :func:`evaluation_suffix`."""
    if max_steps is not None and max_steps < 1:
        raise LaunchError(f"--steps must be >= 1, got {max_steps}")
    if record_episodes is not None and (not record or record_episodes < 1):
        raise LaunchError(f"--record-episodes takes N >= 1 with --record, got {record_episodes}")
    learning, sim_values = load_run_config(run_dir / CONFIG_YAML)
    train_layout = sim_values.get("layout", SimNodeConfig().layout)
    layouts = list(layouts or [train_layout, UNSEEN_LAYOUT])
    results = evaluate_policies(
        run_dir,
        learning,
        sim_values,
        layouts=layouts,
        episodes=episodes,
        episode_set=episode_set,
        modes=modes,
        animate=animate,
        max_steps=max_steps,
        record=record,
        record_episodes=record_episodes,
    )
    name = evaluation_json(learning, max_steps, episode_set)
    results["file"] = name
    (run_dir / name).write_text(json.dumps(results, indent=2))
    return results
