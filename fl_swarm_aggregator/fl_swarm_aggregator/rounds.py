"""Partial participation: one round of uploads at a time, closed on a quorum or a timeout.

The collector never reads a clock: every call that depends on time takes ``now`` (seconds, any
monotonic origin), so the ROS node passes its clock and tests pass numbers.

A round opens with its first accepted upload and closes as soon as every expected robot has
uploaded (reason ``quorum``), or, once ``timeout_s`` has passed since it opened, as soon as at
least ``min_count`` robots (capped at the number expected) have (reason ``timeout``); short of
``min_count`` at the timeout it stays open. Uploads are checked, and a bad one is counted under
a reason and dropped, never raised:

- ``unknown_robot``: the robot id is not in the expected set;
- ``late``: the upload is for a round already closed;
- ``future_round``: the upload is for a round after the one being collected;
- ``duplicate``: this robot already uploaded for this round (the first upload counts);
- ``bad_tensors``: tensor names or shapes differ from the reference (when one is given).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from fl_swarm_msgs_py.wire import RoundStatus

P = TypeVar("P")


class Verdict(StrEnum):
    ACCEPTED = "accepted"
    UNKNOWN_ROBOT = "unknown_robot"
    LATE = "late"
    FUTURE_ROUND = "future_round"
    DUPLICATE = "duplicate"
    BAD_TENSORS = "bad_tensors"


class CloseReason(StrEnum):
    QUORUM = "quorum"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class ClosedRound(Generic[P]):
    """What a round produced: the payloads by robot and who contributed."""

    round: int
    payloads: Mapping[int, P]
    contributors: tuple[int, ...]
    missing: tuple[int, ...]
    reason: CloseReason
    closed_at: float
    opened_at: float | None = None
    """When its first upload was accepted (None for a round closed without one)."""
    arrived_at: Mapping[int, float] = field(default_factory=dict)
    """robot id -> when its upload was accepted, on the clock the caller passed in."""


def tensor_problems(
    tensors: Mapping[str, NDArray[np.generic]], reference: Mapping[str, tuple[int, ...]]
) -> list[str]:
    """Differences in names and shapes between ``tensors`` and ``reference`` (empty if none)."""
    problems = []
    if missing := sorted(set(reference) - set(tensors)):
        problems.append(f"missing {missing[:3]}{'...' if len(missing) > 3 else ''}")
    if extra := sorted(set(tensors) - set(reference)):
        problems.append(f"unexpected {extra[:3]}{'...' if len(extra) > 3 else ''}")
    for name in sorted(set(reference) & set(tensors)):
        if tuple(np.shape(tensors[name])) != tuple(reference[name]):
            problems.append(f"{name} {np.shape(tensors[name])} != {tuple(reference[name])}")
    return problems


@dataclass
class RoundCollector(Generic[P]):
    """Collects one payload per robot for the current round (see the module docstring)."""

    expected: tuple[int, ...]
    """Robot ids that may upload."""
    min_count: int
    """After the timeout, close once at least this many robots have uploaded (capped at
    len(expected)); before it, only a round every expected robot uploaded to closes."""
    timeout_s: float
    """How long after its first upload a round waits for every expected robot."""
    check: Callable[[P], list[str]] | None = None
    """Returns the problems of a payload (e.g. :func:`tensor_problems`); empty means fine."""
    current_round: int = 1
    """The round being collected."""
    opened_at: float | None = None
    """When the first upload of the current round was accepted."""
    payloads: dict[int, P] = field(default_factory=dict)
    arrived_at: dict[int, float] = field(default_factory=dict)
    """robot id -> when its upload to the current round was accepted."""
    counts: Counter[str] = field(default_factory=Counter)
    """Uploads per :class:`Verdict` value since start."""
    last_problem: str = ""
    """Description of the last rejected upload, for logs."""

    def __post_init__(self) -> None:
        self.expected = tuple(sorted(set(self.expected)))
        if not self.expected:
            raise ValueError("expected must name at least one robot")
        if self.min_count < 1:
            raise ValueError(f"min_count must be >= 1, got {self.min_count}")

    @property
    def quorum(self) -> int:
        return min(self.min_count, len(self.expected))

    def offer(self, robot_id: int, round_: int, payload: P, now: float) -> Verdict:
        """Accept or reject one upload; the verdict is also counted in :attr:`counts`."""
        verdict, problem = self._judge(robot_id, round_, payload)
        self.counts[verdict.value] += 1
        if verdict is Verdict.ACCEPTED:
            self.payloads[robot_id] = payload
            self.arrived_at[robot_id] = now
            if self.opened_at is None:
                self.opened_at = now
        else:
            self.last_problem = problem
        return verdict

    def would_accept(self, robot_id: int, round_: int, payload: P) -> bool:
        """Whether :meth:`offer` would accept this upload now (changes and counts nothing)."""
        return self._judge(robot_id, round_, payload)[0] is Verdict.ACCEPTED

    def _judge(self, robot_id: int, round_: int, payload: P) -> tuple[Verdict, str]:
        if robot_id not in self.expected:
            return Verdict.UNKNOWN_ROBOT, f"robot {robot_id} not in {list(self.expected)}"
        if round_ < self.current_round:
            return Verdict.LATE, f"robot {robot_id}: round {round_} is closed"
        if round_ > self.current_round:
            return (
                Verdict.FUTURE_ROUND,
                f"robot {robot_id}: round {round_}, collecting {self.current_round}",
            )
        if robot_id in self.payloads:
            return Verdict.DUPLICATE, f"robot {robot_id}: second upload for round {round_}"
        if self.check is not None and (problems := self.check(payload)):
            return Verdict.BAD_TENSORS, f"robot {robot_id}: " + "; ".join(problems)
        return Verdict.ACCEPTED, ""

    def due(self, now: float) -> CloseReason | None:
        """Why the current round should close now, or None."""
        if len(self.payloads) == len(self.expected):
            return CloseReason.QUORUM
        timed_out = self.opened_at is not None and now - self.opened_at >= self.timeout_s
        if timed_out and len(self.payloads) >= self.quorum:
            return CloseReason.TIMEOUT
        return None

    def close_if_due(self, now: float) -> ClosedRound[P] | None:
        """Close and return the current round if it is due; the next round starts collecting."""
        reason = self.due(now)
        if reason is None:
            return None
        contributors = tuple(sorted(self.payloads))
        closed = ClosedRound(
            round=self.current_round,
            payloads=dict(self.payloads),
            contributors=contributors,
            missing=tuple(r for r in self.expected if r not in self.payloads),
            reason=reason,
            closed_at=now,
            opened_at=self.opened_at,
            arrived_at=dict(self.arrived_at),
        )
        self.current_round += 1
        self.payloads = {}
        self.arrived_at = {}
        self.opened_at = None
        return closed

    def status(self, state: str = "collecting", message: str = "") -> RoundStatus:
        """The wire status of the current round."""
        return RoundStatus(
            round=self.current_round,
            state=state,
            expected=self.expected,
            received=tuple(sorted(self.payloads)),
            message=message,
        )

    def rejected(self) -> dict[str, int]:
        """Counts of every non-accepted verdict."""
        return {k: v for k, v in self.counts.items() if k != Verdict.ACCEPTED.value}

    def state_dict(self) -> dict[str, object]:
        """JSON-able bookkeeping for a checkpoint: the round being collected and the counts.

        The payloads of an open round are not part of it (they are tensors; the aggregator
        keeps accepted uploads of the open round as separate files and offers them again).
        """
        return {
            "current_round": self.current_round,
            "counts": dict(self.counts),
            "last_problem": self.last_problem,
        }

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        """Restore :meth:`state_dict`; the current round starts empty and not yet open."""
        current = state["current_round"]
        counts = state["counts"]
        if isinstance(current, bool) or not isinstance(current, int) or current < 1:
            raise ValueError(f"current_round must be an int >= 1, got {current!r}")
        if not isinstance(counts, Mapping) or not all(
            isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
            for k, v in counts.items()
        ):
            raise ValueError(f"counts must map str to int, got {counts!r}")
        self.current_round = current
        self.counts = Counter(counts)
        self.last_problem = str(state.get("last_problem", ""))
        self.payloads = {}
        self.arrived_at = {}
        self.opened_at = None


def reference_shapes(tensors: Mapping[str, NDArray[np.generic]]) -> dict[str, tuple[int, ...]]:
    """name → shape of ``tensors`` (a reference for :func:`tensor_problems`)."""
    return {name: tuple(np.shape(value)) for name, value in tensors.items()}


def expected_ids(num_robots: int) -> Sequence[int]:
    """Robot ids 0 .. num_robots - 1."""
    return tuple(range(num_robots))
