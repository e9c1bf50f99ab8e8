"""One robot's learning loop, driven by its sensors: the same code in the node and the runner.

The agent node calls :meth:`RobotController.on_observation` for every (scan, pose, goal) it
receives and :meth:`RobotController.on_download` for every federated message; the in-process
runner calls the same two methods with the arena's arrays. Because both paths run this one
class, a lockstep ROS graph and the in-process runner take identical decisions for the same
seed.

Life of an episode (``train`` mode):

1. The first observation after a reset starts the episode; the robot acts (explores).
2. Every later observation closes the previous step: reward (the paper's r_g + r_p + r_c + r_a),
   a terminal flag for goal or collision (from the robot's own scan and pose, as on hardware), a
   truncation flag at the time limit T; the transition goes to the replay buffer and the learner
   trains when due.
3. When the step ended the episode, the robot stops (zero command), logs the episode, and the
   strategy may hand out uploads. If an upload expects a download (FLDDPG, SNDDPG, SEDDPG), the
   robot waits, answering with zero commands, until the download is merged or the round closes
   without it; then it asks for a new episode (``Decision.reset_requested``).
4. After ``training.episodes`` episodes the robot is finished and only answers zero commands.

``eval`` mode: the policy acts without exploration, nothing is learnt or uploaded.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.budget import CommLedger
from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.curriculum import GoalCurriculum
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.navigation import Outcome, check_policy_size, navigation_step, observe_task
from fl_swarm_agent.observation import ObservationStack, ScanGeometry
from fl_swarm_agent.replay_buffer import Transition
from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_agent.strategies import RobotStrategy, make_robot_strategy
from fl_swarm_msgs_py.wire import Message, RoundStatus

Mode = Literal["train", "eval"]
Actor = Callable[[NDArray[np.float32]], NDArray[np.floating]]
"""A policy from outside: an observation in, ``[v, ω]`` out (e.g. another library's agent)."""
ZERO_COMMAND: tuple[float, float] = (0.0, 0.0)


class Phase(StrEnum):
    """Where the robot is in its episode cycle."""

    STARTING = "starting"
    """Waiting for the first observation of a new episode."""
    RUNNING = "running"
    AWAITING_SYNC = "awaiting_sync"
    """Episode over, an upload is out, waiting for its download or the round's close."""
    AWAITING_RESET = "awaiting_reset"
    """Episode over, ready for the next one: the next decision asks for a reset."""
    FINISHED = "finished"
    """All episodes done."""


@dataclass(frozen=True)
class Decision:
    """What the robot does with one observation."""

    command: tuple[float, float]
    """(v [m/s], ω [rad/s]) to send; zero while the robot is stopped."""
    reset_requested: bool = False
    """Ask the arena for a new start and goal instead of sending ``command``."""
    episode: EpisodeRecord | None = None
    """The episode this observation ended, if any."""
    outgoing: list[Message] = field(default_factory=list)
    """Federated messages to publish now."""
    losses: dict[str, float] | None = None
    """The learner's losses if it trained on this step."""


@dataclass
class _Episode:
    index: int
    start_time_s: float
    steps: int = 0
    reward: float = 0.0
    goal_distance: float = math.inf
    observation: NDArray[np.float32] | None = None
    action: NDArray[np.float64] | None = None


class RobotController:
    """A robot's DDPG learner, its strategy and its episode bookkeeping.

    ``clock`` returns wall-clock seconds since the run started (for logs and the sync timeout
    only: no decision that shapes learning depends on it, except giving up on a lost round).
    """

    def __init__(
        self,
        robot_id: int,
        config: AgentConfig,
        *,
        mode: Mode = "train",
        clock: Callable[[], float],
        ledger: CommLedger | None = None,
        auth_key: bytes | None = None,
        actor: Actor | None = None,
    ) -> None:
        """``auth_key``: the swarm key federated messages travel with, so the default ledger
        charges their HMAC tag too (the caller encodes and decodes with the same key).
        ``actor``: in ``eval`` mode, act with this policy instead of the learner's actor (how a
        standard library's agent is evaluated on exactly our protocol)."""
        if actor is not None and mode != "eval":
            raise ValueError("an outside actor only acts in eval mode; training is the learner's")
        check_policy_size(config)
        self.robot_id = robot_id
        self.config = config
        self.mode: Mode = mode
        self._clock = clock
        self.agent = DDPGAgent(config, robot_id=robot_id)
        self.inputs = ObservationStack(config.observation, config.network.action_dim)
        """The policy's observation (scan history, previous command) from the task's."""
        self.curriculum = (
            GoalCurriculum(config.training)
            if config.training.curriculum and mode == "train"
            else None
        )
        """How far this robot's next training goal may be (``training.curriculum``), or None."""
        self.actor = actor
        self.ledger = ledger or CommLedger.for_run(config, auth_key=auth_key)
        self.strategy: RobotStrategy = make_robot_strategy(self.agent, ledger=self.ledger)
        self.phase = Phase.STARTING
        self.episodes_done = 0
        self._episode = _Episode(index=0, start_time_s=0.0)
        self._sync_started_wall_s = 0.0
        self._closed_round = 0
        """The newest round the server announced as aggregated."""
        self._closed_without_me = False
        self.sync_timeouts = 0
        """Rounds this robot gave up waiting for (their download never came)."""
        self.interrupted_transitions = 0
        """Transitions never built because the sensors failed in between (see interrupt())."""

    # -- sensors in, decisions out --------------------------------------------------------------

    def on_observation(
        self,
        ranges: NDArray[np.floating],
        geometry: ScanGeometry,
        pose: tuple[float, float, float],
        goal: tuple[float, float],
        time_s: float,
    ) -> Decision:
        """Decide for one observation at sensor time ``time_s`` [s]."""
        if self.phase is Phase.FINISHED:
            return Decision(ZERO_COMMAND)
        if self.phase is Phase.AWAITING_SYNC:
            self._give_up_sync_if_late()
        if self.phase in (Phase.AWAITING_SYNC, Phase.FINISHED):
            return Decision(ZERO_COMMAND)
        if self.phase is Phase.AWAITING_RESET:
            self.phase = Phase.STARTING
            return Decision(ZERO_COMMAND, reset_requested=True)

        config = self.config
        if self.phase is Phase.STARTING:
            task = observe_task(ranges, geometry, pose, goal, config)
            self._episode = _Episode(
                index=self.episodes_done, start_time_s=time_s, goal_distance=float(task[-2])
            )
            self.phase = Phase.RUNNING
            return self._act(self.inputs.start(task))

        episode = self._episode
        if episode.observation is None:
            # The sensors failed since the last action (interrupt()): no transition bridges
            # the gap; act afresh from here, progress measured from here.
            # The scan history restarts too: it would span the gap.
            task = observe_task(ranges, geometry, pose, goal, config)
            episode.goal_distance = float(task[-2])
            return self._act(self.inputs.start(task))
        step = navigation_step(
            ranges,
            geometry,
            pose,
            goal,
            previous_goal_distance=episode.goal_distance,
            steps_taken=episode.steps + 1,
            config=config,
        )
        assert episode.action is not None
        observation = self.inputs.push(step.observation, episode.action)
        outcome, truncated = step.outcome, step.truncated
        episode.steps += 1
        episode.reward += step.reward.total
        episode.goal_distance = step.goal_distance
        losses = None
        if self.mode == "train":
            assert episode.observation is not None and episode.action is not None
            self.agent.observe(
                Transition(
                    obs=episode.observation,
                    action=episode.action,
                    reward=step.reward.total,
                    next_obs=observation,
                    terminated=outcome.terminated,
                    truncated=truncated,
                )
            )
            if self.strategy.trains_locally:
                losses = self.agent.update()
        if step.ending is None:
            decision = self._act(observation)
            return Decision(decision.command, losses=losses)
        return self._end_episode(step.ending, time_s, losses)

    @property
    def goal_reach(self) -> float:
        """The farthest the next episode's goal may be from its start [m] (inf: anywhere)."""
        return math.inf if self.curriculum is None else self.curriculum.reach

    def on_download(self, message: Message) -> bool:
        """Merge a federated message; True if it was applied. Ends a sync wait when it can.

        A robot slower than the round timeout can hear that a round closed before it uploaded to
        it; it then does not wait for that round's download (it carries on with its own weights,
        partial participation) instead of waiting in vain until its patience runs out.
        """
        if isinstance(message, RoundStatus):
            if message.state == "aggregated" and message.round > self._closed_round:
                self._closed_round = message.round
                self._closed_without_me = self.robot_id not in message.received
            if (
                self.phase is Phase.AWAITING_SYNC
                and message.state == "aggregated"
                and message.round >= self.strategy.last_sent_round
                and self.robot_id not in message.received
            ):
                # The round closed without this robot's upload: no download will come.
                self._finish_sync()
            return False
        applied = self.strategy.receive(message)
        synced = self.strategy.last_applied_round >= self.strategy.last_sent_round
        if applied and self.phase is Phase.AWAITING_SYNC and synced:
            self._finish_sync()
        return applied

    def interrupt(self) -> None:
        """The sensors failed (no valid scan, an implausible pose): the caller stops the robot
        and does not call :meth:`on_observation` until they are valid again. The pending
        (observation, action) is dropped, so the learner never sees a transition across the
        fault; the episode goes on from the next valid observation."""
        if self.phase is Phase.RUNNING and self._episode.observation is not None:
            self._episode.observation = None
            self._episode.action = None
            self.interrupted_transitions += 1

    # -- internals ------------------------------------------------------------------------------

    def _act(self, observation: NDArray[np.float32]) -> Decision:
        if self.actor is not None:
            action = np.asarray(self.actor(observation), dtype=np.float64).reshape(-1)
        else:
            action = self.agent.act(observation, explore=self.mode == "train")
        self._episode.observation = observation
        self._episode.action = action
        return Decision((float(action[0]), float(action[1])))

    def _end_episode(
        self, outcome: Outcome, time_s: float, losses: dict[str, float] | None
    ) -> Decision:
        episode = self._episode
        self.episodes_done += 1
        if self.curriculum is not None:
            self.curriculum.record(outcome is Outcome.GOAL)
        outgoing: list[Message] = []
        if self.mode == "train":
            metrics = {"reward": episode.reward, "steps": float(episode.steps)}
            outgoing = self.strategy.end_of_episode(self.episodes_done, metrics)
        record = EpisodeRecord(
            robot_id=self.robot_id,
            episode=episode.index,
            reward=episode.reward,
            steps=episode.steps,
            outcome=outcome.value,
            sim_time_s=time_s - episode.start_time_s,
            wall_time_s=self._clock(),
            bytes_sent=self.ledger_bytes("up"),
            bytes_received=self.ledger_bytes("down"),
        )
        if outgoing:
            self.phase = Phase.AWAITING_SYNC
            self._sync_started_wall_s = self._clock()
            self._catch_up(self.strategy.last_sent_round)
        elif self.episodes_done >= self.config.training.episodes:
            self.phase = Phase.FINISHED
        else:
            self.phase = Phase.AWAITING_RESET
        return Decision(ZERO_COMMAND, episode=record, outgoing=outgoing, losses=losses)

    def _catch_up(self, round_: int) -> None:
        """This robot just uploaded to ``round_``: is that round already over?"""
        if self._closed_round >= round_ and (
            self._closed_round > round_ or self._closed_without_me
        ):
            # The swarm has closed this round (or a later one) without this upload.
            self._finish_sync()

    def _finish_sync(self) -> None:
        done = self.episodes_done >= self.config.training.episodes
        self.phase = Phase.FINISHED if done else Phase.AWAITING_RESET

    def _give_up_sync_if_late(self) -> None:
        # A lost round must not stall the robot forever: wait the server's round timeout plus
        # the same again for the download to travel, then learn on alone for this round.
        patience = 2.0 * self.config.federated.round_timeout_s
        if self._clock() - self._sync_started_wall_s > patience:
            self.sync_timeouts += 1
            self._finish_sync()

    def ledger_bytes(self, direction: str) -> int:
        """Bytes this robot has sent (``up``) or received (``down``) so far."""
        return sum(
            int(str(row["bytes"]))
            for row in self.ledger.rows()
            if row["robot_id"] == self.robot_id and row["direction"] == direction
        )


# -- checkpoints -------------------------------------------------------------------------------

CONTROLLER_STATE_FILE = "controller.json"
CONTROLLER_STATE_VERSION = 1


def save_controller(controller: RobotController, directory: Path) -> Path:
    """Save the learner (see :mod:`fl_swarm_agent.checkpoint`) and the episode/sync state.

    Saved between episodes only (after any sync), so a resumed robot starts a new episode.
    """
    directory.mkdir(parents=True, exist_ok=True)
    controller.agent.save(str(directory))
    strategy = controller.strategy
    state = {
        "version": CONTROLLER_STATE_VERSION,
        "robot_id": controller.robot_id,
        "episodes_done": controller.episodes_done,
        "sync_timeouts": controller.sync_timeouts,
        # What the swarm announced: a resumed robot behind the swarm must not wait for the
        # download of a round it heard closed without it (its latched status may be newer).
        "closed_round": controller._closed_round,
        "closed_without_me": controller._closed_without_me,
        "strategy": {
            "name": strategy.name,
            "budget_exhausted": strategy.budget_exhausted,
            "last_sent_round": strategy.last_sent_round,
            "last_applied_round": strategy.last_applied_round,
            "replay_marker": strategy._replay_marker,
            "last_upload_bytes": strategy._last_upload_bytes,
            "rejected": dict(strategy.rejected),
        },
        "ledger_rows": controller.ledger.rows(),
        "curriculum": None if controller.curriculum is None else controller.curriculum.state(),
    }
    _write_state(directory / CONTROLLER_STATE_FILE, state)
    return directory


def _write_state(path: Path, state: Mapping[str, object]) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(state, indent=1))
    os.replace(temporary, path)


def _read_state(path: Path, controller: RobotController) -> dict[str, Any]:
    """A state file's JSON, checked to be of this version and of ``controller``'s robot."""
    state: dict[str, Any] = json.loads(path.read_text())
    if state.get("version") != CONTROLLER_STATE_VERSION:
        raise ValueError(f"{path}: state version {state.get('version')!r}")
    if state["robot_id"] != controller.robot_id:
        raise ValueError(f"{path} is robot {state['robot_id']}'s, not {controller.robot_id}'s")
    return state


def load_controller(controller: RobotController, directory: Path) -> None:
    """Restore what :func:`save_controller` wrote into a controller built with the same config."""
    state = _read_state(directory / CONTROLLER_STATE_FILE, controller)
    saved = state["strategy"]
    strategy = controller.strategy
    if saved["name"] != strategy.name:
        raise ValueError(f"{directory} was trained with {saved['name']}, not {strategy.name}")
    controller.agent.load(str(directory))
    controller.episodes_done = int(state["episodes_done"])
    controller.sync_timeouts = int(state["sync_timeouts"])
    controller._closed_round = int(state.get("closed_round", 0))  # absent before it was saved
    controller._closed_without_me = bool(state.get("closed_without_me", False))
    strategy.budget_exhausted = bool(saved["budget_exhausted"])
    strategy.last_sent_round = int(saved["last_sent_round"])
    strategy.last_applied_round = int(saved["last_applied_round"])
    strategy._replay_marker = int(saved["replay_marker"])
    strategy._last_upload_bytes = int(saved["last_upload_bytes"])
    strategy.rejected.update(saved["rejected"])
    controller.ledger.restore(state["ledger_rows"])
    if controller.curriculum is not None and state.get("curriculum") is not None:
        controller.curriculum.restore(state["curriculum"])
    done = controller.episodes_done >= controller.config.training.episodes
    controller.phase = Phase.FINISHED if done else Phase.AWAITING_RESET


EPISODE_STATE_FILE = "episode.json"


def save_episode_state(controller: RobotController, directory: Path) -> None:
    """Save what :func:`save_controller` leaves out because it saves between episodes: the
    phase, the episode in progress (its counters and the pending observation and action) and
    the sync wait. Both together let a controller continue in the middle of an episode, as the
    in-process runner's snapshots need; the node resumes between episodes and needs only the
    first."""
    episode = controller._episode
    state = {
        "version": CONTROLLER_STATE_VERSION,
        "robot_id": controller.robot_id,
        "phase": controller.phase.value,
        "episode": {
            "index": episode.index,
            "start_time_s": episode.start_time_s,
            "steps": episode.steps,
            "reward": episode.reward,
            # inf before the first observation: JSON has no infinity, so None stands for it.
            "goal_distance": None if math.isinf(episode.goal_distance) else episode.goal_distance,
            "observation": None if episode.observation is None else episode.observation.tolist(),
            "action": None if episode.action is None else episode.action.tolist(),
        },
        "sync_started_wall_s": controller._sync_started_wall_s,
        "interrupted_transitions": controller.interrupted_transitions,
    }
    _write_state(directory / EPISODE_STATE_FILE, state)


def load_episode_state(controller: RobotController, directory: Path) -> None:
    """Restore what :func:`save_episode_state` wrote, after :func:`load_controller`."""
    state = _read_state(directory / EPISODE_STATE_FILE, controller)
    saved = state["episode"]
    controller.phase = Phase(state["phase"])
    controller._episode = _Episode(
        index=int(saved["index"]),
        start_time_s=float(saved["start_time_s"]),
        steps=int(saved["steps"]),
        reward=float(saved["reward"]),
        goal_distance=math.inf if saved["goal_distance"] is None else saved["goal_distance"],
        observation=None
        if saved["observation"] is None
        else np.asarray(saved["observation"], dtype=np.float32),
        action=None if saved["action"] is None else np.asarray(saved["action"], dtype=np.float64),
    )
    if controller._episode.observation is not None:
        controller.inputs.resume(controller._episode.observation)
    controller._sync_started_wall_s = float(state["sync_started_wall_s"])
    controller.interrupted_transitions = int(state["interrupted_transitions"])
