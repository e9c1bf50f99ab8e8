"""The swarm without ROS: the arena, N robot controllers and the server strategy in one process.

It runs exactly the components the ROS graph runs (:class:`~fl_swarm_agent.robot.RobotController`,
:mod:`fl_swarm_aggregator.strategies` with the aggregator's byte ledger and budget,
:class:`~fl_swarm_sim.arena.Arena`) and mirrors the sim node's lockstep protocol step for step,
so for the same seed it takes the same decisions:

- every observation ``k`` goes to every robot; a robot answers with a command or a reset;
- the world steps once with the commands (zero for a robot that asked for a reset), then the
  resets are applied, and observation ``k + 1`` is what everyone sees next;
- scans travel as float32 and poses as a quaternion, as in the messages; federated messages
  travel through the wire codec (``encode``/``decode``), so float16/int8 encodings lose exactly
  what they lose on the wire.

Used by ``fl-swarm train --in-process`` and by evaluation. A training run given a
:class:`~fl_swarm_bringup.snapshot.SnapshotSchedule` saves snapshots of the whole swarm as it goes,
and :meth:`InProcessSwarm.resume` continues from the latest one (:mod:`fl_swarm_bringup.snapshot`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.observation import ScanGeometry
from fl_swarm_agent.robot import Actor, Decision, Phase, RobotController
from fl_swarm_agent.run_artifacts import RobotRunFiles
from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_aggregator.server_checkpoint import ServerLedger
from fl_swarm_aggregator.strategies import ServerStrategy, make_server_strategy
from fl_swarm_bringup.snapshot import (
    Resume,
    SnapshotError,
    SnapshotSchedule,
    can_snapshot,
    latest_snapshot,
    load_snapshot,
    save_snapshot,
)
from fl_swarm_msgs_py.planar import transmitted_yaw
from fl_swarm_msgs_py.wire import Encoding, Message, decode, encode
from fl_swarm_sim.arena import Arena, ArenaConfig, Observation
from fl_swarm_sim.lidar import LidarConfig

EpisodeCallback = Callable[[EpisodeRecord], None]
ObservationCallback = Callable[[Observation], None]
CommandsCallback = Callable[[NDArray[np.float64], Observation], None]


def _as_float32(value: float) -> float:
    return float(np.float32(value))


def transmitted_scan_geometry(lidar: LidarConfig) -> ScanGeometry:
    """The scan geometry as an agent receives it: LaserScan's fields are float32."""
    return ScanGeometry(
        angle_min=_as_float32(lidar.angle_min),
        angle_increment=_as_float32(lidar.angle_increment),
        range_min=_as_float32(lidar.range_min),
        range_max=_as_float32(lidar.range_max),
    )


def transmitted_pose(x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """The pose as an agent receives it: yaw through the PoseStamped quaternion and back."""
    return float(x), float(y), transmitted_yaw(float(yaw))


@dataclass
class RunResult:
    """What an in-process run produced."""

    episodes: list[EpisodeRecord] = field(default_factory=list)
    steps: int = 0
    """World steps taken."""
    wall_time_s: float = 0.0
    controllers: list[RobotController] = field(default_factory=list)
    server: ServerStrategy | None = None
    resumes: list[Resume] = field(default_factory=list)
    """The snapshots this run went on from, oldest first (empty: never interrupted)."""
    snapshots_saved: int = 0


class InProcessSwarm:
    """N robots learning in one arena world, with the server strategy in the same process."""

    def __init__(
        self,
        config: AgentConfig,
        arena_config: ArenaConfig,
        *,
        mode: str = "train",
        run_dir: Path | None = None,
        on_episode: EpisodeCallback | None = None,
        tensorboard: bool = True,
        policies: Sequence[Path] | None = None,
        record_trajectories: bool = False,
        auth_key: bytes | None = None,
        on_observation: ObservationCallback | None = None,
        snapshots: SnapshotSchedule | None = None,
        actors: Sequence[Actor] | None = None,
        on_commands: CommandsCallback | None = None,
    ) -> None:
        """``policies``: one checkpoint per robot whose actor and critic it starts from (how
        evaluation runs a trained swarm; robot ``i`` may get any robot's checkpoint).
        ``record_trajectories``: keep every robot's (x, y) per step, per episode.
        ``auth_key``: the swarm key, as the nodes' ``swarm_key_file`` gives it: messages are
        tagged and verified with it and charged with their tag, so bytes match the graph's.
        ``on_observation``: called with every observation the robots get (after the reset, then
        after each step and its resets), e.g. to record an animation.
        ``snapshots``: save snapshots of the whole swarm into ``run_dir`` on this schedule
        (training only), so :meth:`resume` can continue after an interruption.
        ``actors``: one outside policy per robot to evaluate instead of checkpoints (``eval``
        mode only; see :class:`~fl_swarm_agent.robot.RobotController`).
        ``on_commands``: called with every step's (N, 2) commands and the observation they
        answer, before the world steps (e.g. to record them)."""
        if snapshots is not None and (run_dir is None or mode != "train"):
            raise ValueError("snapshots are taken of a training run with a run_dir")
        if actors is not None and len(actors) != arena_config.num_robots:
            raise ValueError(f"{len(actors)} actors for {arena_config.num_robots} robots")
        if arena_config.num_robots != config.training.num_robots:
            raise ValueError(
                f"arena has {arena_config.num_robots} robots, the learning config "
                f"{config.training.num_robots}"
            )
        self.config = config
        self.arena = Arena(arena_config)
        self._started = time.monotonic()
        clock = self.elapsed
        self.auth_key = auth_key
        self.controllers = [
            RobotController(
                i,
                config,
                mode="train" if mode == "train" else "eval",
                clock=clock,
                auth_key=auth_key,
                actor=None if actors is None else actors[i],
            )
            for i in range(arena_config.num_robots)
        ]
        # The server keeps the aggregator node's ledger, so it refuses the uploads it refuses.
        self.server: ServerStrategy | None = (
            make_server_strategy(config, ledger=ServerLedger.for_run(config, auth_key=auth_key))
            if mode == "train"
            else None
        )
        self.encoding = Encoding(config.federated.encoding)
        self.geometry = transmitted_scan_geometry(arena_config.lidar)
        self.period = arena_config.control_period
        self.on_episode = on_episode
        self.on_observation = on_observation
        self.on_commands = on_commands
        if policies is not None:
            if len(policies) != len(self.controllers):
                raise ValueError(f"{len(policies)} policies for {len(self.controllers)} robots")
            for controller, policy in zip(self.controllers, policies, strict=True):
                load_policy(controller, policy)
        self.result = RunResult(controllers=self.controllers, server=self.server)
        self.trajectories: list[list[list[tuple[float, float]]]] | None = (
            [[[]] for _ in self.controllers] if record_trajectories else None
        )
        # The goal of each recorded episode, in step with ``trajectories``.
        self.episode_goals: list[list[tuple[float, float]]] = [[] for _ in self.controllers]
        self.files = (
            [RobotRunFiles(run_dir, c.robot_id, tensorboard=tensorboard) for c in self.controllers]
            if run_dir is not None
            else None
        )
        self.run_dir = run_dir
        self.snapshots = snapshots
        self._restored: Observation | None = None
        self._first_step = 0

    def elapsed(self) -> float:
        """Wall-clock seconds this run has trained (before its snapshot too, if resumed)."""
        return time.monotonic() - self._started

    def resume(self) -> Resume:
        """Continue from the latest snapshot in ``run_dir``: the swarm, the world and the
        robots' logs go back to where the snapshot was taken (call before :meth:`run`).
        Raises :class:`~fl_swarm_bringup.snapshot.SnapshotError` if there is none or it does not
        fit this configuration."""
        if self.run_dir is None:
            raise SnapshotError("resuming needs the run_dir the snapshots are in")
        path = latest_snapshot(self.run_dir)
        if path is None:
            raise SnapshotError(f"{self.run_dir} holds no snapshot to resume from")
        restored = load_snapshot(self, path)
        for files, controller in zip(self.files or [], self.controllers, strict=True):
            files.cut_back_to(controller)
        self._started = time.monotonic() - restored.resume.elapsed_s
        self._restored = restored.observation
        self._first_step = restored.resume.step
        self.result.episodes = list(restored.episodes)
        self.result.resumes = [*restored.earlier_resumes, restored.resume]
        return restored.resume

    def run(self, max_steps: int | None = None) -> RunResult:
        """Step until every robot is finished (or ``max_steps`` world steps in all)."""
        if self._restored is not None:
            observation, self._restored = self._restored, None
        else:
            observation = self.arena.reset(
                goal_reach=self._goal_reach(range(len(self.controllers)))
            )
        if self.on_observation:
            self.on_observation(observation)
        step = self._first_step
        last_snapshot = (step, self.elapsed())
        try:
            while not all(c.phase is Phase.FINISHED for c in self.controllers):
                if max_steps is not None and step >= max_steps:
                    break
                step += 1
                time_s = step * self.period
                commands = np.zeros((self.arena.num_robots, 2))
                resets: list[int] = []
                for i, controller in enumerate(self.controllers):
                    pose = transmitted_pose(*observation.poses[i])
                    goal = (float(observation.goals[i, 0]), float(observation.goals[i, 1]))
                    decision = controller.on_observation(
                        observation.ranges[i], self.geometry, pose, goal, time_s
                    )
                    self._handle(controller, decision)
                    if self.trajectories is not None:
                        self._record_position(i, pose, goal, decision)
                    if decision.reset_requested:
                        resets.append(i)
                    else:
                        commands[i] = decision.command
                self._poll_server()
                if self.on_commands:
                    self.on_commands(commands, observation)
                observation = self.arena.step(commands)
                if resets:
                    observation = self.arena.reset_robots(
                        resets, goal_reach=self._goal_reach(resets)
                    )
                if self.on_observation:
                    self.on_observation(observation)
                if self._snapshot_due(step, last_snapshot):
                    self._save_snapshot(step, observation)
                    last_snapshot = (step, self.elapsed())
        finally:
            self.close()
        self.result.steps = step
        self.result.wall_time_s = self.elapsed()
        return self.result

    def _goal_reach(self, robots: Iterable[int]) -> dict[int, float]:
        """The curriculum's goal reach of each of ``robots`` that has one."""
        reach = {i: self.controllers[i].goal_reach for i in robots}
        return {i: r for i, r in reach.items() if math.isfinite(r)}

    def _snapshot_due(self, step: int, last: tuple[int, float]) -> bool:
        if self.snapshots is None or not can_snapshot(self):
            return False
        steps_since, seconds_since = step - last[0], self.elapsed() - last[1]
        return self.snapshots.due(seconds_since=seconds_since, steps_since=steps_since)

    def _save_snapshot(self, step: int, observation: Observation) -> None:
        assert self.run_dir is not None
        save_snapshot(
            self,
            self.run_dir,
            step=step,
            observation=observation,
            resumes=tuple(self.result.resumes),
        )
        self.result.snapshots_saved += 1

    def _record_position(
        self,
        robot: int,
        pose: tuple[float, float, float],
        goal: tuple[float, float],
        decision: Decision,
    ) -> None:
        assert self.trajectories is not None
        episodes = self.trajectories[robot]
        if self.controllers[robot].phase is Phase.RUNNING or decision.episode is not None:
            if not episodes[-1]:
                self.episode_goals[robot].append(goal)
            episodes[-1].append((pose[0], pose[1]))
        if decision.episode is not None:
            episodes.append([])

    def _handle(self, controller: RobotController, decision: Decision) -> None:
        if decision.episode is not None:
            self.result.episodes.append(decision.episode)
            if self.files:
                self.files[controller.robot_id].log_episode(decision.episode, decision.losses)
            if self.on_episode:
                self.on_episode(decision.episode)
        for message in decision.outgoing:
            self._deliver_up(message)
        self._log_transfers(controller)

    def _deliver_up(self, message: Message) -> None:
        if self.server is None:
            return
        received = self._transmit(message)
        self._broadcast(self.server.handle(received, self.elapsed()))

    def _poll_server(self) -> None:
        if self.server is not None:
            self._broadcast(self.server.poll(self.elapsed()))

    def _broadcast(self, downloads: Sequence[Message]) -> None:
        for download in downloads:
            received = self._transmit(download)
            for controller in self.controllers:
                controller.on_download(received)
                self._log_transfers(controller)

    def _transmit(self, message: Message) -> Message:
        """``message`` as a receiver decodes it off the wire (tagged and verified with the key)."""
        payload = encode(message, self.encoding, auth_key=self.auth_key)
        return decode(payload, auth_key=self.auth_key)

    def _log_transfers(self, controller: RobotController) -> None:
        if self.files:
            self.files[controller.robot_id].log_transfers(controller, self.elapsed())

    def close(self) -> None:
        for files in self.files or []:
            files.close()
        self.arena.close()


def load_policy(controller: RobotController, checkpoint: Path) -> None:
    """Start ``controller`` from the actor and critic of a saved robot (any robot's)."""
    from fl_swarm_agent.ddpg import DDPGAgent

    source = DDPGAgent(controller.config, robot_id=controller.robot_id)
    source.load(str(checkpoint), restore_global_rng=False)
    controller.agent.set_weights(source.get_weights(), targets_too=True)


def final_weights(controllers: Sequence[RobotController]) -> list[dict[str, NDArray[np.float32]]]:
    """Every robot's actor and critic weights, for comparisons between runs."""
    return [dict(c.agent.get_weights()) for c in controllers]
