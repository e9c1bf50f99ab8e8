"""Robot side of the four training strategies: what to upload when, how to merge downloads.

Each class wraps one robot's :class:`~fl_swarm_agent.ddpg.DDPGAgent`. The caller (agent node or
in-process runner) calls :meth:`RobotStrategy.end_of_episode` after every episode and publishes
the wire messages it returns, and hands every message that comes down to
:meth:`RobotStrategy.receive`. The server side lives in ``fl_swarm_aggregator.strategies``.

- IDDPG: no communication.
- SNDDPG: upload the transitions gathered since the last sync; the server trains one network and
  sends it down (actor + critic); the robot acts with it and does not train, until the budget is
  exhausted, after which it trains locally from its own replay.
- SEDDPG: train locally; upload the transitions since the last sync; add the pooled experience
  that comes down to the local replay.
- FLDDPG: train locally; upload actor + critic every T_wa episodes; apply the soft weight update
  θ_i ← τθ_i + (1 - τ)θ_avg with the global model (targets per ``federated.target_merge``).

Round r is the r-th sync: it follows episode r × period. Before an upload, and again after each
download, the robot checks that its ledger can afford a whole cycle (upload + expected download,
:meth:`~fl_swarm_agent.budget.CommLedger.affords_cycle`, the rule the server applies too);
when it cannot, syncing stops for good and training continues locally. Every message is charged
to the robot's ledger.
Downloads that do not fit (wrong round, names or shapes) are rejected and counted, never raised.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping

import numpy as np

from fl_swarm_agent.budget import CommLedger, download_bytes, effective_sync_period
from fl_swarm_agent.config import AgentConfig, StrategyName
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_msgs_py.wire import (
    Encoding,
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    Message,
    ModelUpload,
    WireFormatError,
    decode,
)


def experience_message(
    robot_id: int, round_: int, arrays: Mapping[str, np.ndarray]
) -> ExperienceUpload:
    """An ExperienceUpload of replay arrays (done travels as bool)."""
    tensors: dict[str, np.ndarray] = {
        k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arrays.items()
    }
    tensors["done"] = np.asarray(arrays["done"]) > 0.5
    return ExperienceUpload(robot_id=robot_id, round=round_, tensors=tensors)


class RobotStrategy:
    """Common bookkeeping; subclasses say what an upload is and how a download merges."""

    name: StrategyName = "iddpg"

    def __init__(
        self,
        agent: DDPGAgent,
        *,
        period: int | None = None,
        ledger: CommLedger | None = None,
    ) -> None:
        """``period``: episodes between syncs (default: ``federated.sync_period``, or the
        budget-derived period when that is 0; 0 = never sync). ``ledger``: this robot's byte
        ledger (default: unlimited, kept but not enforced)."""
        self.agent = agent
        self.config: AgentConfig = agent.config
        fed = self.config.federated
        self.encoding = Encoding(fed.encoding)
        self.ledger = ledger or CommLedger(encoding=self.encoding)
        derived = (
            effective_sync_period(self.config, auth_key=self.ledger.auth_key)
            if period is None
            else period
        )
        self.period: int = derived or 0
        self.robot_id = agent.robot_id
        self.budget_exhausted = False
        self.last_sent_round = 0
        self.last_applied_round = 0
        self.rejected: Counter[str] = Counter()
        self._replay_marker = 0
        self._last_upload_bytes = 0

    @property
    def trains_locally(self) -> bool:
        """Whether the caller should call ``agent.update()`` on this robot."""
        return True

    def sync_due(self, episodes_done: int) -> bool:
        return (
            bool(self.period)
            and not self.budget_exhausted
            and episodes_done > 0
            and episodes_done % self.period == 0
        )

    def end_of_episode(
        self, episodes_done: int, metrics: Mapping[str, float] | None = None
    ) -> list[Message]:
        """Messages to publish after the robot's ``episodes_done``-th episode (often none)."""
        if not self.sync_due(episodes_done):
            return []
        round_ = episodes_done // self.period
        upload = self._make_upload(round_, metrics or {})
        if upload is None:
            return []
        if not self.ledger.affords_cycle(
            self.robot_id, upload, self.expected_download_bytes(), encoding=self.encoding
        ):
            self.budget_exhausted = True
            return []
        self._last_upload_bytes = self.ledger.charge(self.robot_id, "up", self.name, upload)
        self.last_sent_round = round_
        return [upload]

    def expected_download_bytes(self) -> int:
        return download_bytes(
            self.name,
            self.config,
            self.encoding,
            period=self.period or 1,
            auth_key=self.ledger.auth_key,
        )

    def _make_upload(self, round_: int, metrics: Mapping[str, float]) -> Message | None:
        return None

    def receive(self, message: Message) -> bool:
        """Merge a download; True if applied. Wrong kind/round/tensors are counted and ignored."""
        if not self._accepts(message):
            return False
        try:
            self._apply(message)
        except ValueError:
            self.rejected["bad_tensors"] += 1
            return False
        self.ledger.charge(self.robot_id, "down", self.name, message)
        self.last_applied_round = message.round
        if not self.ledger.can_afford(
            self.robot_id, self._last_upload_bytes + self.expected_download_bytes()
        ):
            # The acceptance rule for the next cycle, its upload sized as the last: known now
            # rather than at the next sync, from here on the robot learns alone.
            self.budget_exhausted = True
        return True

    def receive_bytes(self, payload: bytes) -> bool:
        """Decode wire bytes and :meth:`receive` them; a malformed payload is counted."""
        try:
            message = decode(payload)
        except WireFormatError as exc:
            self.rejected[f"wire_{exc.reason.value}"] += 1
            return False
        return self.receive(message)

    def _accepts(self, message: Message) -> bool:
        if not isinstance(message, self._download_type()):
            self.rejected["wrong_kind"] += 1
            return False
        if message.round <= self.last_applied_round or message.round > self.last_sent_round:
            # A round this robot has merged already, or one it has not reached.
            self.rejected["wrong_round"] += 1
            return False
        return True

    def _download_type(self) -> type:
        return type(None)

    def _apply(self, message: Message) -> None:
        raise NotImplementedError

    def _experience_since_last_sync(self, round_: int) -> ExperienceUpload | None:
        replay = self.agent.replay
        count = self.config.federated.experience_per_sync
        arrays = (
            replay.latest(min(count, replay.total_added - self._replay_marker))
            if count > 0
            else replay.added_since(self._replay_marker)
        )
        self._replay_marker = replay.total_added
        if arrays["reward"].shape[0] == 0:
            return None
        return experience_message(self.robot_id, round_, arrays)


class IDDPGRobot(RobotStrategy):
    """Independent learners: never communicates."""

    name: StrategyName = "iddpg"

    def sync_due(self, episodes_done: int) -> bool:
        return False


class FLDDPGRobot(RobotStrategy):
    """Federated: upload actor + critic, soft-merge the global model."""

    name: StrategyName = "flddpg"

    def _make_upload(self, round_: int, metrics: Mapping[str, float]) -> Message:
        return ModelUpload(
            robot_id=self.robot_id,
            round=round_,
            strategy=self.name,
            tensors=self.agent.get_weights(),
            num_samples=len(self.agent.replay),
            metrics=dict(metrics),
        )

    def _download_type(self) -> type:
        return GlobalModel

    def _apply(self, message: Message) -> None:
        assert isinstance(message, GlobalModel)
        fed = self.config.federated
        mine = self.agent.get_weights()
        if set(message.tensors) != set(mine) or any(
            message.tensors[k].shape != v.shape for k, v in mine.items()
        ):
            raise ValueError("global model does not match this robot's networks")
        self.agent.merge_weights(message.tensors, tau=fed.soft_update_tau, targets=fed.target_merge)


class SNDDPGRobot(RobotStrategy):
    """Shared network: upload experience, act with the server's network."""

    name: StrategyName = "snddpg"

    @property
    def trains_locally(self) -> bool:
        return self.budget_exhausted

    def _make_upload(self, round_: int, metrics: Mapping[str, float]) -> Message | None:
        return self._experience_since_last_sync(round_)

    def _download_type(self) -> type:
        return GlobalModel

    def _apply(self, message: Message) -> None:
        assert isinstance(message, GlobalModel)
        self.agent.set_weights(message.tensors, targets_too=True)


class SEDDPGRobot(RobotStrategy):
    """Shared experience: upload experience, add the pooled experience to the local replay."""

    name: StrategyName = "seddpg"

    def _make_upload(self, round_: int, metrics: Mapping[str, float]) -> Message | None:
        return self._experience_since_last_sync(round_)

    def _download_type(self) -> type:
        return ExperienceDownload

    def _apply(self, message: Message) -> None:
        arrays = {k: np.asarray(v, dtype=np.float32) for k, v in message.tensors.items()}
        self.agent.add_experience(arrays)


ROBOT_STRATEGIES: dict[str, type[RobotStrategy]] = {
    "iddpg": IDDPGRobot,
    "snddpg": SNDDPGRobot,
    "seddpg": SEDDPGRobot,
    "flddpg": FLDDPGRobot,
}


def make_robot_strategy(
    agent: DDPGAgent, *, period: int | None = None, ledger: CommLedger | None = None
) -> RobotStrategy:
    """The robot-side strategy ``agent.config.federated.strategy`` names."""
    cls = ROBOT_STRATEGIES[agent.config.federated.strategy]
    return cls(agent, period=period, ledger=ledger)
