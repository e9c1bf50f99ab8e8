"""Communication accounting and the byte budget that sets each strategy's sync period.

Every upload and download is charged its exact encoded size,
``fl_swarm_msgs_py.wire.encoded_size(message, encoding)``, in a :class:`CommLedger` (per robot,
per direction, per strategy, cumulative; :meth:`CommLedger.rows` / :meth:`CommLedger.write_csv`
export it). Robots and server each keep their own ledger of the same messages
(:meth:`CommLedger.for_run`).

The budget's acceptance rule is :meth:`CommLedger.affords_cycle`, one rule for both ends of a
link: a robot sends an upload, and the server takes it, only if the robot's remaining budget
covers the whole cycle, the upload at its encoded size plus the download it asks for
(:func:`download_bytes`). A robot that cannot afford a cycle stops syncing for good; the server
refuses (``over_budget``) an upload its own ledger cannot afford, e.g. under ``scope='total'``,
where only the server sees what every robot has spent.

Sync period, as the paper chooses it: the smallest period p (episodes between syncs) such that
``floor(M / p) * cycle_bytes(p) <= budget``, where a *cycle* is one robot's upload plus its
download. Cycles are sized from our own messages (:func:`cycle_bytes`), their headers at the
largest the run can make them (last round, every contributor, widest metrics), so a cycle never
costs more than planned:

- FLDDPG: ModelUpload(actor + critic) up, GlobalModel(actor + critic) down.
- SNDDPG: ExperienceUpload up, GlobalModel(actor + critic) down. The critic travels too, so a
  robot can go on training locally once the budget is exhausted (and it is the paper's 2.95 MB =
  2.4 MB experience + 0.55 MB model).
- SEDDPG: ExperienceUpload up, ExperienceDownload of as many transitions, sampled from the
  shared memory, down (the paper's symmetric 2.4 MB + 2.4 MB).
- IDDPG: nothing.

Experience per sync is what the robot gathered since its last sync, p × T transitions
(``federated.experience_per_sync = 0``), or a fixed count. With the former, experience volume over
a run is M × T transitions whatever p is, so only the model part of a cycle shrinks with p.

How the paper's 0.55 MB per transfer relates to ours: actor (277,506 parameters) + critic
(278,017) = 555,523 parameters (the action bounds are configuration and do not travel).
As float32 that is 2.22 MB (our FLOAT32 ModelUpload: at most 2,223,309 B), as float16 1.11 MB,
as int8 0.558 MB (our INT8 ModelUpload: at most 557,649 B incl. per-tensor scales and header).
The paper's 0.55 MB is therefore one byte per parameter: the parameter count in millions read
as megabytes (or an 8-bit transfer); a float32 transfer of these networks is 4x larger.
Consequences under 132 MB per robot: float32 FLDDPG syncs every 5 episodes (106.7 MB), not every
episode; even int8 needs 133.9 MB for 120 full cycles, 1.4 % over, so p = 2. SNDDPG's experience
upload of one episode (1024 transitions) is 0.227 MB as float32 (221 B per transition +
header); the paper's 2.4 MB per sync is ~10.7k float32 transitions or ~5.4k float64 ones, so its
exact meaning is not recoverable from the text.
"""

from __future__ import annotations

import csv
import functools
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal, Self

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import (
    AgentConfig,
    AlgorithmName,
    BudgetScope,
    NetworkConfig,
    StrategyName,
)
from fl_swarm_agent.ddpg import module_arrays
from fl_swarm_agent.networks import Actor, make_critic
from fl_swarm_msgs_py.wire import (
    Encoding,
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    Message,
    ModelUpload,
    encoded_size,
)

Direction = Literal["up", "down"]
STRATEGIES: tuple[StrategyName, ...] = ("iddpg", "snddpg", "seddpg", "flddpg")


@dataclass(frozen=True)
class LedgerRow:
    """One charged message."""

    seq: int
    robot_id: int
    direction: Direction
    strategy: str
    kind: str
    round: int
    encoding: str
    bytes: int
    robot_cumulative: int
    """Bytes charged to this robot so far, both directions, this one included."""
    total_cumulative: int
    """Bytes charged to everyone so far."""


class CommLedger:
    """Charges messages at their exact encoded size and enforces an optional byte budget.

    ``budget_bytes = 0`` is unlimited. ``scope='per_robot'``: each robot's link may carry the
    budget; ``'total'``: all robots together.
    """

    def __init__(
        self,
        *,
        budget_bytes: int = 0,
        scope: BudgetScope = "per_robot",
        encoding: Encoding = Encoding.FLOAT32,
        auth_key: bytes | None = None,
    ) -> None:
        """``auth_key``: the swarm key the messages travel with; their HMAC tag is charged too."""
        if budget_bytes < 0:
            raise ValueError(f"budget_bytes must be >= 0, got {budget_bytes}")
        self.budget_bytes = budget_bytes
        self.scope = scope
        self.encoding = encoding
        self.auth_key = auth_key
        self._rows: list[LedgerRow] = []
        self._per_robot: defaultdict[int, int] = defaultdict(int)
        self._total = 0

    @classmethod
    def for_run(cls, config: AgentConfig, *, auth_key: bytes | None = None) -> Self:
        """A ledger with ``config.federated``'s budget, scope and encoding: what a robot keeps
        of its own link and the server of every robot's (``auth_key``: the swarm key)."""
        fed = config.federated
        return cls(
            budget_bytes=fed.budget_bytes,
            scope=fed.budget_scope,
            encoding=Encoding(fed.encoding),
            auth_key=auth_key,
        )

    def charge(
        self,
        robot_id: int,
        direction: Direction,
        strategy: str,
        message: Message,
        *,
        encoding: Encoding | None = None,
    ) -> int:
        """Record ``message`` sent ``direction`` for ``robot_id``; returns its size in bytes."""
        enc = encoding or self.encoding
        size = encoded_size(message, enc, auth_key=self.auth_key)
        self._per_robot[robot_id] += size
        self._total += size
        self._rows.append(
            LedgerRow(
                seq=len(self._rows),
                robot_id=robot_id,
                direction=direction,
                strategy=strategy,
                kind=type(message).KIND.value,
                round=message.round,
                encoding=enc.value,
                bytes=size,
                robot_cumulative=self._per_robot[robot_id],
                total_cumulative=self._total,
            )
        )
        return size

    def restore(self, rows: Iterable[Mapping[str, object]]) -> None:
        """Replace the ledger with the rows of :meth:`rows` saved earlier (resuming a run)."""
        self._rows = [
            LedgerRow(**{name: row[name] for name in LedgerRow.__dataclass_fields__})  # type: ignore[arg-type]
            for row in rows
        ]
        self._per_robot = defaultdict(int)
        for row in self._rows:
            self._per_robot[row.robot_id] += row.bytes
        self._total = sum(row.bytes for row in self._rows)

    def spent(self, robot_id: int | None = None) -> int:
        """Bytes charged to ``robot_id`` (or to everyone)."""
        return self._total if robot_id is None else self._per_robot[robot_id]

    def remaining(self, robot_id: int) -> float:
        """Bytes left under the budget for ``robot_id`` (inf when unlimited)."""
        if self.budget_bytes == 0:
            return float("inf")
        used = self._per_robot[robot_id] if self.scope == "per_robot" else self._total
        return float(self.budget_bytes - used)

    def can_afford(self, robot_id: int, nbytes: int) -> bool:
        return nbytes <= self.remaining(robot_id)

    def cycle_cost(
        self, upload: Message, download: int, *, encoding: Encoding | None = None
    ) -> int:
        """Bytes a sync with ``upload`` costs its robot: the upload as it travels (``encoding``,
        default the ledger's, with the swarm key's tag) plus ``download`` bytes down."""
        enc = encoding or self.encoding
        return encoded_size(upload, enc, auth_key=self.auth_key) + download

    def affords_cycle(
        self, robot_id: int, upload: Message, download: int, *, encoding: Encoding | None = None
    ) -> bool:
        """The budget's acceptance rule (see the module docstring): whether ``robot_id``'s
        remaining budget covers :meth:`cycle_cost`; always true without a budget."""
        return self.budget_bytes == 0 or self.can_afford(
            robot_id, self.cycle_cost(upload, download, encoding=encoding)
        )

    def rows(self) -> list[dict[str, object]]:
        """Every charge as a dict (CSV rows)."""
        return [asdict(row) for row in self._rows]

    def totals(self) -> list[dict[str, object]]:
        """Bytes and message counts per (robot, direction, strategy)."""
        acc: defaultdict[tuple[int, str, str], list[int]] = defaultdict(lambda: [0, 0])
        for row in self._rows:
            entry = acc[(row.robot_id, row.direction, row.strategy)]
            entry[0] += row.bytes
            entry[1] += 1
        return [
            {"robot_id": r, "direction": d, "strategy": s, "bytes": b, "messages": n}
            for (r, d, s), (b, n) in sorted(acc.items())
        ]

    def write_csv(self, path: str | Path) -> None:
        """All rows to ``path`` as CSV with a header line."""
        fields = list(LedgerRow.__dataclass_fields__)
        with open(path, "w", newline="", encoding="utf-8") as stream:
            writer = csv.DictWriter(stream, fieldnames=fields)
            writer.writeheader()
            writer.writerows(self.rows())


# ---------------------------------------------------------------------------------------------
# Message sizes and sync periods.


def model_tensors(config: AgentConfig, *, critic: bool = True) -> dict[str, NDArray[np.float32]]:
    """Zero tensors named and shaped like the federated payload of ``config``'s networks (with
    TD3's twin critic when ``ddpg.algorithm`` is td3: a larger payload, so fewer syncs)."""
    net = config.network
    shapes = _model_shapes(
        net.obs_dim,
        net.action_dim,
        tuple(net.hidden_sizes),
        config.ddpg.algorithm if critic else None,
    )
    return {name: np.zeros(shape, np.float32) for name, shape in shapes}


@functools.lru_cache(maxsize=16)
def _model_shapes(
    obs_dim: int, action_dim: int, hidden: tuple[int, ...], critic: AlgorithmName | None
) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """Names and shapes of the payload (they depend on the sizes only, not on the bounds)."""
    actor = Actor(
        obs_dim=obs_dim,
        action_dim=action_dim,
        hidden_sizes=hidden,
        action_low=[-1.0] * action_dim,
        action_high=[1.0] * action_dim,
        head=["tanh"] * action_dim,
    )
    tensors = module_arrays("actor", actor)
    if critic is not None:
        sizes = NetworkConfig(
            obs_dim=obs_dim, action_dim=action_dim, hidden_sizes=(hidden[0], hidden[1])
        )
        tensors.update(module_arrays("critic", make_critic(sizes, critic)))
    return tuple((name, tuple(value.shape)) for name, value in tensors.items())


def experience_tensors(count: int, obs_dim: int, action_dim: int) -> dict[str, NDArray[np.generic]]:
    """Zero experience tensors as they travel (done as bool)."""
    return {
        "obs": np.zeros((count, obs_dim), np.float32),
        "action": np.zeros((count, action_dim), np.float32),
        "reward": np.zeros((count,), np.float32),
        "next_obs": np.zeros((count, obs_dim), np.float32),
        "done": np.zeros((count,), np.bool_),
    }


def experience_per_sync(config: AgentConfig, period: int) -> int:
    """Transitions one robot uploads per sync (all gathered since the last one by default)."""
    fixed = config.federated.experience_per_sync
    return fixed if fixed > 0 else period * config.training.steps_per_episode


@dataclass(frozen=True)
class CycleSize:
    """Bytes one robot sends up and receives down in one sync."""

    up: int
    down: int

    @property
    def total(self) -> int:
        return self.up + self.down


def cycle_bytes(
    strategy: StrategyName,
    period: int,
    config: AgentConfig,
    encoding: Encoding,
    *,
    auth_key: bytes | None = None,
) -> CycleSize:
    """Sizes of one robot's sync messages for ``strategy`` at sync ``period`` (``auth_key``:
    with the swarm key's HMAC tag): exact for the tensors, and for the header the largest it
    can be in the run (see :func:`largest_header_fields`), so a cycle never costs more."""
    size = functools.partial(encoded_size, encoding=encoding, auth_key=auth_key)
    if strategy == "iddpg":
        return CycleSize(0, 0)
    net = config.network
    fields = largest_header_fields(config, period)
    full_model = model_tensors(config)
    down_model = GlobalModel(
        round=fields.round,
        strategy=strategy,
        tensors=full_model,
        contributors=fields.contributors,
    )
    if strategy == "flddpg":
        up: Message = ModelUpload(
            robot_id=fields.robot_id,
            round=fields.round,
            strategy=strategy,
            tensors=full_model,
            num_samples=fields.num_samples,
            metrics=fields.metrics,
        )
        return CycleSize(size(up), size(down_model))
    count = experience_per_sync(config, period)
    experience = experience_tensors(count, net.obs_dim, net.action_dim)
    up = ExperienceUpload(robot_id=fields.robot_id, round=fields.round, tensors=experience)
    if strategy == "snddpg":
        return CycleSize(size(up), size(down_model))
    down = ExperienceDownload(round=fields.round, tensors=experience)
    return CycleSize(size(up), size(down))


UPLOAD_METRICS: tuple[str, ...] = ("reward", "steps")
"""The episode metrics a robot sends with each model upload
(:class:`~fl_swarm_agent.robot.RobotController`)."""
WIDEST_FLOAT = -2.2250738585072014e-308
"""A finite float with the longest JSON text, 24 characters."""


@dataclass(frozen=True)
class HeaderFields:
    """Header values that make a run's sync messages as large as they can be."""

    robot_id: int
    round: int
    contributors: tuple[int, ...]
    num_samples: int
    metrics: dict[str, float]


def largest_header_fields(config: AgentConfig, period: int) -> HeaderFields:
    """The widest header values of a run syncing every ``period`` episodes.

    Sizing a cycle with small ones (robot 0, round 1, one contributor) under-counts every real
    cycle by tens of bytes: under a budget of exactly the planned total the last planned round
    was then refused, and a robot could end a few bytes over its budget because its check
    counted the download short.
    """
    robots = config.training.num_robots
    return HeaderFields(
        robot_id=robots - 1,
        round=max(1, config.training.episodes // max(1, period)),
        contributors=tuple(range(robots)),
        num_samples=config.replay.capacity,  # an upload's num_samples is its replay's length
        metrics=dict.fromkeys(UPLOAD_METRICS, WIDEST_FLOAT),
    )


def sync_period(budget_bytes: int, episodes: int, cycle: Callable[[int], int]) -> int | None:
    """Smallest p in 1..episodes with floor(episodes / p) × cycle(p) ≤ budget; None if none.

    ``budget_bytes = 0`` means unlimited (p = 1).
    """
    for period in range(1, episodes + 1):
        if budget_bytes == 0 or (episodes // period) * cycle(period) <= budget_bytes:
            return period
    return None


@dataclass(frozen=True)
class SyncPlan:
    """A strategy's sync period under the budget and what it costs one robot."""

    strategy: str
    period: int | None
    syncs: int
    cycle: CycleSize
    total_bytes: int


def plan(
    strategy: StrategyName,
    config: AgentConfig,
    encoding: Encoding,
    *,
    auth_key: bytes | None = None,
) -> SyncPlan:
    """Sync period and volume of ``strategy`` under ``config.federated.budget_bytes``."""
    episodes = config.training.episodes
    if strategy == "iddpg":
        return SyncPlan(strategy, None, 0, CycleSize(0, 0), 0)
    period = sync_period(
        config.federated.budget_bytes,
        episodes,
        lambda p: cycle_bytes(strategy, p, config, encoding, auth_key=auth_key).total,
    )
    used = period or episodes
    cycle = cycle_bytes(strategy, used, config, encoding, auth_key=auth_key)
    syncs = episodes // used if period else 0
    return SyncPlan(strategy, period, syncs, cycle, syncs * cycle.total)


def effective_sync_period(
    config: AgentConfig, encoding: Encoding | None = None, *, auth_key: bytes | None = None
) -> int | None:
    """``federated.sync_period`` or, when it is 0, the budget-derived period of the strategy."""
    fed = config.federated
    if fed.sync_period > 0:
        return fed.sync_period
    return plan(fed.strategy, config, encoding or Encoding(fed.encoding), auth_key=auth_key).period


def download_bytes(
    strategy: StrategyName,
    config: AgentConfig,
    encoding: Encoding,
    *,
    period: int | None = None,
    auth_key: bytes | None = None,
) -> int:
    """The download one sync of ``strategy`` costs a robot, as robot and server both budget it
    (:meth:`CommLedger.affords_cycle`): the largest it can be in the run, at sync ``period``
    (default :func:`effective_sync_period`; no period counts as 1)."""
    if period is None:
        period = effective_sync_period(config, encoding, auth_key=auth_key)
    return cycle_bytes(strategy, period or 1, config, encoding, auth_key=auth_key).down
