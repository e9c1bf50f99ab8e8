"""Snapshots of an in-process training run, so an interrupted run goes on exactly where it was.

An in-process run holds the whole swarm in one process: the arena, every robot's controller
(learner, replay, exploration noise, the episode in progress) and the server strategy. A
snapshot saves all of it at a world step, and :func:`load_snapshot` puts a freshly built swarm
of the same configuration back into that state, so the resumed run takes the same decisions as
one that was never stopped (a test compares both, weight for weight). Work done after the last
snapshot is lost and done again.

Snapshots are taken only while the server holds no uploads of an open round (between rounds:
always for IDDPG, most of the time for the others), so the server's state is what
:class:`~fl_swarm_aggregator.server_checkpoint.ServerCheckpointer` saves between rounds.

Layout, in ``<run_dir>/snapshot/``::

    latest.json                      {"format", "version", "snapshot": "step_0012345"}
    step_0012345/swarm.json          step, elapsed time, episodes so far, resumes, the world
    step_0012345/observation.safetensors   the observation the robots act on next
    step_0012345/robot_<i>/          the learner (fl_swarm_agent.checkpoint), controller.json
                                     and episode.json (fl_swarm_agent.robot)
    step_0012345/server/             the server strategy (fl_swarm_aggregator.server_checkpoint)

A snapshot is written into ``step_<N>.partial/``, renamed, then committed by replacing
``latest.json`` (:class:`fl_swarm_agent.durable.CommittedDirectories`, the server checkpoints'
writer too); the previous one is removed after the commit, so a kill at any moment leaves a
whole snapshot. Tensors are safetensors, the rest JSON: nothing is unpickled.

The robots' logs (``episodes.csv``, ``communication.csv``) are cut back to the snapshot on
resume, the rows after it moved to ``*.lost.csv`` as a node's resume does. TensorBoard event
files are not cut back: the episodes done again after the snapshot appear twice there.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Protocol

import numpy as np
import safetensors.numpy

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.durable import CommittedDirectories
from fl_swarm_agent.robot import (
    RobotController,
    load_controller,
    load_episode_state,
    save_controller,
    save_episode_state,
)
from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_aggregator.server_checkpoint import ServerCheckpointer
from fl_swarm_aggregator.strategies import ServerStrategy
from fl_swarm_sim.arena import Arena, Observation

FORMAT_NAME: Final = "fl_swarm_bringup.snapshot"
FORMAT_VERSION: Final = 1
SNAPSHOT_DIR: Final = "snapshot"
SWARM_FILE: Final = "swarm.json"
OBSERVATION_FILE: Final = "observation.safetensors"
SERVER_DIR: Final = "server"
_SNAPSHOT_PATTERN: Final = re.compile(r"step_\d{7,}")

_OBSERVATION_ARRAYS: Final = (
    "ranges",
    "poses",
    "velocities",
    "goals",
    "collided",
    "reached_goal",
    "timed_out",
    "episode_steps",
    "episode_ids",
)


class SnapshotError(ValueError):
    """A snapshot is missing, torn, of another format, or of another run's configuration."""


class _Finished(Protocol):
    @property
    def episodes(self) -> Sequence[EpisodeRecord]:
        """Every episode finished so far, in the order they ended."""
        ...


class Swarm(Protocol):
    """What a snapshot holds of an in-process run, the
    :class:`~fl_swarm_bringup.in_process.InProcessSwarm` that takes it (named here so this
    module needs nothing of the runner)."""

    @property
    def config(self) -> AgentConfig: ...

    @property
    def arena(self) -> Arena: ...

    @property
    def controllers(self) -> Sequence[RobotController]: ...

    @property
    def server(self) -> ServerStrategy | None: ...

    @property
    def result(self) -> _Finished: ...

    def elapsed(self) -> float:
        """Training wall time so far [s]."""
        ...


@dataclass(frozen=True)
class SnapshotSchedule:
    """When an in-process run saves a snapshot: every ``every_s`` seconds of wall time, or
    every ``every_steps`` world steps if that is set (whichever comes first), at the first step
    after that where the server is between rounds."""

    every_s: float = 120.0
    every_steps: int | None = None

    def __post_init__(self) -> None:
        if not self.every_s > 0:
            raise ValueError(f"every_s must be > 0, got {self.every_s}")
        if self.every_steps is not None and self.every_steps < 1:
            raise ValueError(f"every_steps must be >= 1, got {self.every_steps}")

    def due(self, *, seconds_since: float, steps_since: int) -> bool:
        if self.every_steps is not None and steps_since >= self.every_steps:
            return True
        return seconds_since >= self.every_s


@dataclass(frozen=True)
class Resume:
    """Where a run went on from a snapshot."""

    snapshot: str
    """The snapshot's name, e.g. ``step_0012345``."""
    step: int
    """World steps taken before the snapshot."""
    elapsed_s: float
    """Training wall time [s] before the snapshot (the work redone after it not counted)."""


@dataclass(frozen=True)
class Restored:
    """What :func:`load_snapshot` gives back besides the restored swarm."""

    resume: Resume
    observation: Observation
    episodes: tuple[EpisodeRecord, ...]
    """Every episode finished before the snapshot, in the order they ended."""
    earlier_resumes: tuple[Resume, ...] = field(default=())
    """The resumes before this one, oldest first."""


def snapshot_dir(run_dir: Path) -> Path:
    return run_dir / SNAPSHOT_DIR


def _snapshots(run_dir: Path) -> CommittedDirectories:
    return CommittedDirectories(
        snapshot_dir(run_dir),
        format_name=FORMAT_NAME,
        version=FORMAT_VERSION,
        key="snapshot",
        pattern=_SNAPSHOT_PATTERN,
        error=SnapshotError,
    )


def snapshot_name(step: int) -> str:
    return f"step_{step:07d}"


def latest_snapshot(run_dir: Path) -> Path | None:
    """The committed snapshot of ``run_dir``, or None if it has none."""
    name = _snapshots(run_dir).latest()
    if name is None:
        return None
    path = snapshot_dir(run_dir) / name
    if not path.is_dir():
        raise SnapshotError(f"{snapshot_dir(run_dir)}'s pointer names {name}, which is not there")
    return path


def discard_snapshots(run_dir: Path) -> None:
    """Remove the snapshots (a finished run has its final checkpoints instead)."""
    shutil.rmtree(snapshot_dir(run_dir), ignore_errors=True)


def can_snapshot(swarm: Swarm) -> bool:
    """Whether the swarm's server is between rounds (holds no uploads), as snapshots need."""
    return swarm.server is None or not swarm.server.collector.payloads


def save_snapshot(
    swarm: Swarm,
    run_dir: Path,
    *,
    step: int,
    observation: Observation,
    resumes: tuple[Resume, ...] = (),
) -> Path:
    """Snapshot ``swarm`` after ``step`` world steps, ``observation`` being what its robots see
    next, and commit it; returns the snapshot's directory. ``resumes``: the run's resumes so
    far, kept in the snapshot so the run's summary can name them all."""
    if not can_snapshot(swarm):
        raise SnapshotError("the server holds uploads of an open round: snapshot between rounds")
    name = snapshot_name(step)
    previous = latest_snapshot(run_dir)
    if previous is not None and previous.name == name:
        return previous

    def write(staging: Path) -> None:
        for controller in swarm.controllers:
            robot = staging / f"robot_{controller.robot_id}"
            save_controller(controller, robot)
            save_episode_state(controller, robot)
        if swarm.server is not None:
            ServerCheckpointer(staging / SERVER_DIR, keep=1).save(swarm.server)
        safetensors.numpy.save_file(  # type: ignore[no-untyped-call]
            {key: np.ascontiguousarray(getattr(observation, key)) for key in _OBSERVATION_ARRAYS},
            str(staging / OBSERVATION_FILE),
        )
        state: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "step": step,
            "elapsed_s": swarm.elapsed(),
            "num_robots": len(swarm.controllers),
            "strategy": swarm.config.federated.strategy,
            "seed": swarm.config.seed,
            "observation": {"step_index": observation.step_index, "time": observation.time},
            "arena": swarm.arena.state_dict(),
            "episodes": [dataclasses.asdict(record) for record in swarm.result.episodes],
            "resumes": [dataclasses.asdict(resume) for resume in resumes],
        }
        (staging / SWARM_FILE).write_text(json.dumps(state), encoding="utf-8")

    snapshots = _snapshots(run_dir)
    final = snapshots.commit(name, write)
    snapshots.prune(keep=1)
    return final


def load_snapshot(swarm: Swarm, path: Path) -> Restored:
    """Put a freshly built ``swarm`` (same configuration as the saved one) into the state of
    the snapshot ``path``; raises :class:`SnapshotError` if it does not fit."""
    try:
        state = json.loads((path / SWARM_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SnapshotError(f"{path / SWARM_FILE} is unreadable: {exc}") from exc
    if state.get("format") != FORMAT_NAME or state.get("version") != FORMAT_VERSION:
        raise SnapshotError(
            f"{path}: format {state.get('format')!r} v{state.get('version')}, expected "
            f"{FORMAT_NAME!r} v{FORMAT_VERSION}"
        )
    ours = {
        "num_robots": len(swarm.controllers),
        "strategy": swarm.config.federated.strategy,
        "seed": swarm.config.seed,
    }
    mismatches = [
        f"{key} {state[key]!r}, this run {value!r}"
        for key, value in ours.items()
        if state.get(key) != value
    ]
    if mismatches:
        raise SnapshotError(f"{path} is of another run: {'; '.join(mismatches)}")
    try:
        for controller in swarm.controllers:
            robot = path / f"robot_{controller.robot_id}"
            load_controller(controller, robot)
            load_episode_state(controller, robot)
        if swarm.server is not None:
            ServerCheckpointer(path / SERVER_DIR).load(swarm.server)
        swarm.arena.load_state_dict(state["arena"])
        arrays = safetensors.numpy.load_file(str(path / OBSERVATION_FILE))  # type: ignore[no-untyped-call]
        observation = Observation(
            **{key: arrays[key] for key in _OBSERVATION_ARRAYS},
            step_index=int(state["observation"]["step_index"]),
            time=float(state["observation"]["time"]),
        )
        episodes = tuple(EpisodeRecord(**record) for record in state["episodes"])
        earlier = tuple(Resume(**resume) for resume in state["resumes"])
    except SnapshotError:
        raise
    except (KeyError, TypeError, ValueError, OSError) as exc:
        raise SnapshotError(f"{path} does not restore: {exc!r}") from exc
    resume = Resume(snapshot=path.name, step=int(state["step"]), elapsed_s=state["elapsed_s"])
    return Restored(
        resume=resume, observation=observation, episodes=episodes, earlier_resumes=earlier
    )
