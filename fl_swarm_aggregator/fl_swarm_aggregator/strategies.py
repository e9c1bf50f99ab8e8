"""Server side of the four training strategies: consume uploads, return downloads.

Every server strategy has the same two entry points, so the aggregator node and an in-process
runner share them:

- ``handle(message, now) -> list[Message]``: offer one decoded upload (or
  ``handle_bytes(payload, now)`` for raw wire bytes; malformed payloads are counted, not raised);
- ``poll(now) -> list[Message]``: close the current round if its timeout has passed.

Returned messages are downloads (GlobalModel / ExperienceDownload) and RoundStatus updates.
Rounds are collected by a :class:`~fl_swarm_aggregator.rounds.RoundCollector` (quorum
``federated.min_participants`` or timeout ``federated.round_timeout_s``; late, unknown, duplicate,
future and mis-shaped uploads are counted and dropped).

Budget: given a ledger (:meth:`~fl_swarm_agent.budget.CommLedger.for_run`), a strategy charges
each upload its round takes and each download to the round's contributors, and refuses
(``over_budget``, before the collector sees it) an upload of a robot whose remaining budget
cannot cover the cycle, by the rule the robots apply themselves
(:meth:`~fl_swarm_agent.budget.CommLedger.affords_cycle`). The download topics are broadcasts,
so the server cannot withhold one from a robot; refusing the upload keeps an exhausted robot out
of the contributors, so it is never charged, or sent, a download meant for it.

- IDDPG: accepts nothing (there is no communication).
- FLDDPG: average actor + critic of the contributors (:func:`fl_swarm_agent.fedavg.aggregate`,
  optionally weighted by ``num_samples``) into a GlobalModel; the robots apply the soft update.
- SNDDPG: add uploaded transitions to a shared memory (the replay of one server-side
  :class:`~fl_swarm_agent.ddpg.DDPGAgent`), train it on the same schedule as a local learner (one
  training step per ``ddpg.train_every`` received transitions, targets per ``ddpg``), send
  actor + critic down.
- SEDDPG: add uploaded transitions to a shared memory; send down a uniform sample (without
  replacement) from it, as many transitions as one contributor uploaded on average.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np

from fl_swarm_agent.budget import CommLedger, download_bytes, model_tensors
from fl_swarm_agent.config import AgentConfig, StrategyName
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.fedavg import aggregate
from fl_swarm_agent.replay_buffer import ReplayBuffer
from fl_swarm_aggregator.rounds import (
    ClosedRound,
    RoundCollector,
    Verdict,
    reference_shapes,
    tensor_problems,
)
from fl_swarm_msgs_py.wire import (
    Encoding,
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    Message,
    ModelUpload,
    RoundStatus,
    WireFormatError,
    decode,
)

SERVER_ROBOT_ID = 1000
"""Seed offset of the server-side learner of SNDDPG (seed + 1000), away from any robot's."""
OVER_BUDGET = "over_budget"
"""Rejection count of uploads refused because their robot cannot afford the cycle."""


class ServerStrategy:
    """Round bookkeeping shared by the server strategies."""

    name: StrategyName = "iddpg"
    upload_type: type = type(None)

    def __init__(
        self,
        config: AgentConfig,
        *,
        robot_ids: tuple[int, ...] | None = None,
        ledger: CommLedger | None = None,
    ) -> None:
        self.config = config
        fed = config.federated
        self.robot_ids = robot_ids or tuple(range(config.training.num_robots))
        self.encoding = Encoding(fed.encoding)
        self.ledger = ledger
        self.collector: RoundCollector[Any] = RoundCollector(
            expected=self.robot_ids,
            min_count=fed.min_participants,
            timeout_s=fed.round_timeout_s,
            check=self._check,
        )
        self.counts: Counter[str] = Counter()
        """Messages the collector never saw: wire errors, wrong kinds, over-budget uploads."""
        self.history: list[ClosedRound[Any]] = []
        self.last_refusal = ""
        """Why the last over-budget upload was refused, for logs."""

    @functools.cached_property
    def expected_download_bytes(self) -> int:
        """What an accepted upload's download costs its robot, as the robot budgets it."""
        return download_bytes(
            self.name,
            self.config,
            self.encoding,
            auth_key=self.ledger.auth_key if self.ledger is not None else None,
        )

    def over_budget(self, upload: ModelUpload | ExperienceUpload) -> bool:
        """Whether the ledger refuses ``upload`` by the budget's acceptance rule (an upload in
        the name of a robot this server does not serve is the collector's to reject)."""
        ledger = self.ledger
        return (
            ledger is not None
            and upload.robot_id in self.robot_ids
            and not ledger.affords_cycle(
                upload.robot_id, upload, self.expected_download_bytes, encoding=self.encoding
            )
        )

    def will_accept(self, message: Message) -> bool:
        """Whether :meth:`handle` would take ``message`` into the open round now (changes and
        counts nothing), e.g. to keep it on disk before it is offered."""
        return (
            isinstance(message, self.upload_type)
            and isinstance(message, ModelUpload | ExperienceUpload)
            and not self.over_budget(message)
            and self.collector.would_accept(message.robot_id, message.round, message)
        )

    def _check(self, payload: Any) -> list[str]:
        return []

    def handle_bytes(self, payload: bytes, now: float) -> list[Message]:
        """Decode wire bytes and :meth:`handle` them; a malformed payload is counted."""
        try:
            message = decode(payload)
        except WireFormatError as exc:
            self.counts[f"wire_{exc.reason.value}"] += 1
            return []
        return self.handle(message, now)

    def handle(self, message: Message, now: float) -> list[Message]:
        """Offer one upload; returns the downloads and status messages to publish."""
        if not isinstance(message, self.upload_type) or not isinstance(
            message, ModelUpload | ExperienceUpload
        ):
            self.counts["wrong_kind"] += 1
            return []
        robot_id = message.robot_id
        if self.over_budget(message):
            assert self.ledger is not None
            self.counts[OVER_BUDGET] += 1
            need = self.ledger.cycle_cost(
                message, self.expected_download_bytes, encoding=self.encoding
            )
            self.last_refusal = (
                f"robot {robot_id} round {message.round}: needs {need} B, "
                f"{self.ledger.remaining(robot_id):.0f} B left"
            )
            return []
        verdict = self.collector.offer(robot_id, message.round, message, now)
        out: list[Message] = []
        if verdict is Verdict.ACCEPTED:
            # Only what the round took is charged: a replayed, duplicate or mis-shaped upload
            # in a robot's name (anyone can publish one) must not spend that robot's budget.
            if self.ledger is not None:
                self.ledger.charge(robot_id, "up", self.name, message, encoding=self.encoding)
            out.append(self.collector.status())
        return out + self.poll(now)

    def poll(self, now: float) -> list[Message]:
        """Close the round if a quorum or the timeout says so; its downloads and status."""
        closed = self.collector.close_if_due(now)
        if closed is None:
            return []
        # Keep every round's bookkeeping but only the latest round's uploads: at the paper's
        # sizes each FLDDPG round holds 4 × 2.2 MB.
        if self.history:
            last = self.history[-1]
            self.history[-1] = dataclasses.replace(last, payloads={})
        self.history.append(closed)
        download = self._aggregate(closed)
        out: list[Message] = []
        if download is not None:
            if self.ledger is not None:
                for robot_id in closed.contributors:
                    self.ledger.charge(
                        robot_id, "down", self.name, download, encoding=self.encoding
                    )
            out.append(download)
        # The status names the round that closed and who is in it, so a robot that is not can
        # stop waiting, and one that is knows its download is on the way.
        out.append(
            RoundStatus(
                round=closed.round,
                state="aggregated",
                expected=self.collector.expected,
                received=closed.contributors,
                message=f"round {closed.round} closed by {closed.reason.value} with "
                f"{list(closed.contributors)}, missing {list(closed.missing)}",
            )
        )
        return out

    def _aggregate(self, closed: ClosedRound[Any]) -> Message | None:
        return None

    def rejected(self) -> dict[str, int]:
        """Every rejection count: the collector's verdicts plus wire errors and wrong kinds."""
        return {**self.collector.rejected(), **self.counts}


class IDDPGServer(ServerStrategy):
    """No communication: every message is a wrong kind."""

    name: StrategyName = "iddpg"


class FLDDPGServer(ServerStrategy):
    """Averages actor and critic weights of a round's contributors."""

    name: StrategyName = "flddpg"
    upload_type = ModelUpload

    def __init__(self, config: AgentConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        self.reference = reference_shapes(model_tensors(config))

    def _check(self, payload: Any) -> list[str]:
        problems = tensor_problems(payload.tensors, self.reference)
        if payload.strategy != self.name:
            problems.append(f"strategy {payload.strategy!r} != {self.name!r}")
        return problems

    def _aggregate(self, closed: ClosedRound[Any]) -> Message:
        results = [(up.tensors, up.num_samples) for _, up in sorted(closed.payloads.items())]
        average = aggregate(results, weighted=self.config.federated.weighted_by_samples)
        return GlobalModel(
            round=closed.round,
            strategy=self.name,
            tensors=average,
            contributors=closed.contributors,
        )


def _experience_problems(payload: Any, obs_dim: int, action_dim: int) -> list[str]:
    tensors: Mapping[str, np.ndarray] = payload.tensors
    n = tensors["reward"].shape[0]
    reference = {
        "obs": (n, obs_dim),
        "action": (n, action_dim),
        "reward": (n,),
        "next_obs": (n, obs_dim),
        "done": (n,),
    }
    return tensor_problems(tensors, reference)


class _SharedMemoryServer(ServerStrategy):
    upload_type = ExperienceUpload

    def __init__(self, config: AgentConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        net = config.network
        self.shared_memory = ReplayBuffer(
            capacity=config.federated.shared_memory_capacity,
            obs_dim=net.obs_dim,
            action_dim=net.action_dim,
        )

    def _check(self, payload: Any) -> list[str]:
        net = self.config.network
        return _experience_problems(payload, net.obs_dim, net.action_dim)

    def _store(self, closed: ClosedRound[Any]) -> int:
        stored = 0
        for _, upload in sorted(closed.payloads.items()):
            arrays = {k: np.asarray(v, dtype=np.float32) for k, v in upload.tensors.items()}
            stored += self.shared_memory.add_batch(arrays)
        return stored


class SNDDPGServer(_SharedMemoryServer):
    """Trains one network on the shared memory and sends it (actor + critic) down."""

    name: StrategyName = "snddpg"

    def __init__(self, config: AgentConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        self.learner = DDPGAgent(config, robot_id=SERVER_ROBOT_ID)
        # The learner samples from the shared memory.
        self.learner.replay = self.shared_memory

    def _aggregate(self, closed: ClosedRound[Any]) -> Message:
        received = self._store(closed)
        self.learner.advance(received)
        return GlobalModel(
            round=closed.round,
            strategy=self.name,
            tensors=self.learner.get_weights(),
            contributors=closed.contributors,
        )


class SEDDPGServer(_SharedMemoryServer):
    """Pools experience and sends a sample of the shared memory down."""

    name: StrategyName = "seddpg"

    def __init__(self, config: AgentConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        self.rng = np.random.default_rng(config.seed + SERVER_ROBOT_ID)

    def _aggregate(self, closed: ClosedRound[Any]) -> Message:
        received = self._store(closed)
        count = min(len(self.shared_memory), round(received / max(len(closed.contributors), 1)))
        idx = self.rng.choice(len(self.shared_memory), size=count, replace=False)
        batch = self.shared_memory.gather(idx)
        tensors = {
            "obs": batch.obs,
            "action": batch.action,
            "reward": batch.reward,
            "next_obs": batch.next_obs,
            "done": batch.done > 0.5,
        }
        return ExperienceDownload(round=closed.round, tensors=tensors)


SERVER_STRATEGIES: dict[str, type[ServerStrategy]] = {
    "iddpg": IDDPGServer,
    "snddpg": SNDDPGServer,
    "seddpg": SEDDPGServer,
    "flddpg": FLDDPGServer,
}


def make_server_strategy(
    config: AgentConfig,
    *,
    robot_ids: tuple[int, ...] | None = None,
    ledger: CommLedger | None = None,
) -> ServerStrategy:
    """The server-side strategy ``config.federated.strategy`` names."""
    cls = SERVER_STRATEGIES[config.federated.strategy]
    return cls(config, robot_ids=robot_ids, ledger=ledger)
